# Copyright 2026 afm_ros contributors
#
# Licensed under the Apache License, Version 2.0 (the "License");
# you may not use this file except in compliance with the License.
# You may obtain a copy of the License at
#
#     http://www.apache.org/licenses/LICENSE-2.0
#
# Unless required by applicable law or agreed to in writing, software
# distributed under the License is distributed on an "AS IS" BASIS,
# WITHOUT WARRANTIES OR CONDITIONS OF ANY KIND, either express or implied.
# See the License for the specific language governing permissions and
# limitations under the License.

"""
The RADAU5-form integrator (``afm_ros.model.radau``) against independent references.

- Its tableau is Radau IIA's (simplifying assumptions B(5), C(3)); T turns A^-1 into the
  real/complex block form with Hairer & Wanner's eigenvalues (IV.8, eq. 8.15).
- The reduced real and complex Newton solves equal ``numpy.linalg.solve``; the Newton start
  reproduces a cubic collocation polynomial exactly.
- Fixed steps on the free cantilever converge at order 5 (DOP853 at rtol 1e-13 reference).
- Through the snap-in and the first slips it agrees with scipy's Radau at rtol 1e-13, and
  its error falls with its tolerance.
- Steps of 1e-13 s resolve at t ~ 1 s and 1e3 s (the same periods as at t ~ 20 us).
- Reusing J, factors and the Newton start across period boundaries gives the trajectory
  of a cold start at every boundary, with fewer Jacobians; a stage-velocity step, or a
  state set from outside, forces a cold start.
- ``advance(keep_log=False)`` gives empty logs and the same state and extremes.
- Event location at y_p_dot = 0: the crossing is the collocation cubic's first root; on
  the stuck stretches of a 1 um/s push (velocity ringing through zero) the located run
  matches a 1000x tighter one within its tolerance, more closely than error control
  alone, and each located kink costs about two attempts (deterministic counts).
"""
import dataclasses
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from afm_ros.config import load_config
from afm_ros.embedded import observation, run_embedded
from afm_ros.model import dynamics, kinks, linalg, newton, radau, tableau
from afm_ros.model.jacobian import jacobian
from afm_ros.model.plant import Plant, STATE_SCALE

PERIOD = 1e-6


def test_tableau_is_radau_iia_and_t_gives_the_block_form():
    c, a = tableau.C, tableau.A
    assert np.allclose(c, np.sort(np.roots([10, -18, 9, -1]).real))  # (10c^2 - 8c + 1)(c - 1)
    for k in range(1, 4):  # C(3): sum_j a_ij c_j^(k-1) = c_i^k / k
        assert np.allclose(a @ c ** (k - 1), c ** k / k, rtol=0, atol=1e-15)
    for k in range(1, 6):  # B(5) with b = last row (stiffly accurate)
        assert a[2] @ c ** (k - 1) == pytest.approx(1.0 / k, abs=1e-15)
    lam = tableau.TI @ np.linalg.inv(a) @ tableau.T
    gamma = 3.0 + 3.0 ** (2 / 3) - 3.0 ** (1 / 3)
    alpha = 3.0 + 0.5 * (3.0 ** (1 / 3) - 3.0 ** (2 / 3))
    beta = 0.5 * (3.0 ** (5 / 6) + 3.0 ** (7 / 6))
    expected = np.array([[gamma, 0, 0], [0, alpha, -beta], [0, beta, alpha]])
    np.testing.assert_allclose(lam, expected, rtol=0, atol=1e-12)
    assert (tableau.GAMMA, tableau.ALPHA, tableau.BETA) == pytest.approx((gamma, alpha, beta))


@pytest.mark.parametrize('dtype', [np.float64, np.complex128])
def test_reduced_newton_solve_is_the_dense_solve_of_s_i_minus_j(dtype):
    # The plant's position rows are their velocities (linalg's POS/VEL/REST say which).
    assert [dynamics.STATE_NAMES[i] for i in linalg.POS] == ['theta', 'y_p', 'z']
    assert [dynamics.STATE_NAMES[i] for i in linalg.VEL] == ['theta_dot', 'y_p_dot', 'z_dot']
    assert sorted(linalg.POS + linalg.REST) == list(range(dynamics.N_STATES))
    assert [linalg.REST[i] for i in linalg.VEL_IN_REST] == list(linalg.VEL)
    rng = np.random.default_rng(11)
    n = dynamics.N_STATES
    pivoted = 0
    # The last case has an entry below the first diagonal 1e3 times s: a row exchange.
    for h, spread, exchange in ((3e-12, 11, 0), (1e-7, 9, 0), (1e-6, 2, 0), (1e-6, 2, 1e3)):
        jac = rng.standard_normal((n, n)) * np.logspace(0, spread, n)[rng.permutation(n)]
        jac[list(linalg.POS)] = 0.0
        jac[list(linalg.POS), list(linalg.VEL)] = 1.0
        jac[linalg.REST[1], linalg.REST[0]] += exchange / h
        mats = np.zeros((2, n, n))
        lu_c = np.zeros((n, n), dtype=np.complex128)
        piv = np.zeros((2, n), dtype=np.int64)
        linalg._factor(jac, h, mats, lu_c, piv)
        if dtype is np.float64:
            s, m, pv = tableau.GAMMA / h, mats[1], piv[0]
            b = rng.standard_normal(n)
        else:
            s, m, pv = complex(tableau.ALPHA, tableau.BETA) / h, lu_c, piv[1]
            b = rng.standard_normal(n) + 1j * rng.standard_normal(n)
        pivoted += np.any(pv[:linalg.N_RED] != np.arange(linalg.N_RED))
        x = b.copy()
        linalg._solve(m, pv, x)
        dense = s * np.eye(n) - jac
        expected = np.linalg.solve(dense, b)
        # Backward-stable: the residual at the rounding of the dense system.
        resid = np.abs(dense @ x - b).max() / (np.abs(dense).max() * np.abs(x).max())
        assert resid < 1e-14
        np.testing.assert_allclose(x, expected, rtol=1e-9, atol=1e-9 * np.abs(expected).max())
    assert pivoted >= 1  # the row exchanges are exercised


def test_newton_start_reproduces_a_cubic_collocation_polynomial():
    rng = np.random.default_rng(5)
    coef = rng.standard_normal((4, 7))
    h_old, h = 2e-9, 3e-9

    def poly(tau):  # the solution, tau since the last step's start
        s = tau / h_old
        return coef[0] + coef[1] * s + coef[2] * s ** 2 + coef[3] * s ** 3

    z_prev = np.array([poly(ci * h_old) - poly(0.0) for ci in tableau.C])
    z = np.empty((3, 7))
    newton._extrapolate(z_prev, h_old, h, z)
    expected = np.array([poly(h_old + ci * h) - poly(h_old) for ci in tableau.C])
    np.testing.assert_allclose(z, expected, rtol=1e-12, atol=1e-12)


def test_crossing_is_the_first_root_of_the_collocation_cubic():
    # v(s) = 2e-8 (s - 0.3)(s - 0.7)(s + 2) (roots 0.3, 0.7 in the step), from its values.
    def v(s):
        return 2e-8 * (s - 0.3) * (s - 0.7) * (s + 2.0)

    zv = np.array([v(ci) - v(0.0) for ci in tableau.C])
    assert kinks._poly(v(0.0), zv, 0.55) == pytest.approx(v(0.55), rel=1e-12)
    assert kinks._crossing(v(0.0), zv, 1.0) == pytest.approx(0.3, abs=1e-12)
    assert kinks._crossing(-v(0.0), -zv, -1.0) == pytest.approx(0.3, abs=1e-12)
    assert kinks._crossing(v(0.0), zv, -1.0) > 0.0  # on the wrong side already: at ~0
    assert kinks._crossing(v(0.0), zv, -1.0) < 1e-12
    shifted = np.array([v(ci) + 1e-8 for ci in tableau.C]) - (v(0.0) + 1e-8)
    assert kinks._crossing(v(0.0) + 1e-8, shifted, 1.0) == -1.0  # stays positive
    # Landing: a cubic whose root is at s = 1 + d lands for |d| <= KINK_DELTA.
    for d, lands in ((0.5 * kinks.KINK_DELTA, True), (-0.5 * kinks.KINK_DELTA, True),
                     (3.0 * kinks.KINK_DELTA, False), (-3.0 * kinks.KINK_DELTA, False)):
        zv = np.array([(1.0 + d - ci) - (1.0 + d) for ci in tableau.C])  # v = 1 + d - s
        assert kinks._lands_on_crossing(1.0 + d, zv, 1.0) == lands, d


def _free_cantilever():
    plant = Plant(load_config().plant)
    # The stage 10 um back and the base 10 um up: no interaction to speak of; theta and z
    # swing (their coupling and the centripetal term keep it nonlinear).
    x0 = np.zeros(dynamics.N_STATES)
    x0[dynamics.THETA], x0[dynamics.THETA_DOT] = 2e-3, 1e3
    x0[dynamics.Z], x0[dynamics.Z_DOT] = 1e-5, 0.1
    return plant, x0, -1e-5  # stage 10 um back


def _fixed_steps(packed, x0, yc0, h, n):
    """Radau IIA with n steps h: fresh J and factors each step, Newton to 1e-13 (scaled)."""
    x = x0.copy()
    _, mats, lu_c, piv, _ = radau.new_workspace(h)
    sc = 1e-10 * STATE_SCALE
    scratch = np.empty((10, dynamics.N_STATES))
    scratch_c = np.empty(dynamics.N_STATES, dtype=np.complex128)
    for k in range(n):
        t = k * h
        mats[0] = jacobian(t, x, packed, 0.0, 0.0, yc0, 0.0, STATE_SCALE)
        linalg._factor(mats[0], h, mats, lu_c, piv)
        z = np.zeros((3, dynamics.N_STATES))
        outcome = newton._newton(t, x, h, packed, 0.0, 0.0, yc0, 0.0, z, mats, lu_c, piv,
                                 sc, 1e-3, 1.0, scratch, scratch_c)[0]
        assert outcome == newton.CONVERGED
        x = x + z[2]
    return x


def test_fixed_steps_converge_at_order_5():
    plant, x0, yc0 = _free_cantilever()
    span = 2e-6  # a third of the torsion period
    ref = solve_ivp(dynamics.rhs, (0.0, span), x0, method='DOP853', rtol=1e-13,
                    atol=1e-14 * STATE_SCALE, first_step=1e-9,
                    args=(plant.packed, 0.0, 0.0, yc0, 0.0)).y[:, -1]
    cantilever = [dynamics.THETA, dynamics.Z, dynamics.THETA_DOT, dynamics.Z_DOT]
    errors = []
    for n in (10, 20, 40):
        x = _fixed_steps(plant.packed, x0, yc0, span / n, n)
        errors.append(np.max(np.abs(x - ref)[cantilever] / np.abs(x0)[cantilever]))
    orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert np.all((4.5 < orders) & (orders < 5.5)), (errors, orders)


@pytest.fixture(scope='module')
def approach():
    """Run the default scenario's first 36 ticks (PID): snap-in at tick 20, then slips."""
    config = load_config()
    pid = config.create_controller('pid')
    return config, run_embedded(config, controller=pid, n_ticks=36)


def _start(config, rec, k, t_shift=0.0, rtol=None, length_tolerance=None):
    params = config.plant
    if rtol is not None:
        params = dataclasses.replace(params, integrator=dataclasses.replace(
            params.integrator, rtol=rtol, length_tolerance=length_tolerance))
    plant = Plant(params, t0=rec.t[k] + t_shift)
    plant.state = np.asarray(rec.state[k]).copy()
    plant.stage_position = rec.stage_position[k]
    plant.stage_velocity = rec.stage_velocity[k]
    return plant


def _scaled(plant, x, ref):
    return np.max(np.abs(x - ref) / (plant.atol + plant.rtol * np.abs(ref)))


def test_snap_in_and_slips_agree_with_scipy_radau_at_rtol_1e_13(approach):
    config, rec = approach
    k0, k1 = 19, 24  # the break-away, the snap (0.5 m/s, six slips) and the first slips
    ref_plant = _start(config, rec, k0)
    x, t, yc = ref_plant.state.copy(), ref_plant.t, ref_plant.stage_position
    reference = []
    # The reference must be well below the tighter run's error (~0.1 in default units at
    # the last period). Measured (default units, last period): scipy Radau at rtol 1e-13,
    # atol / 1e3 is within 0.005 of DOP853 at rtol 1e-14, atol / 1e4 and within 0.008 of
    # Radau at atol / 1e4; at rtol 1e-12, atol / 1e2 it was 0.12 off, as large as the
    # error it was to measure (the check below then failed on some machines).
    for k in range(k0, k1):
        u, vel = rec.force[k], rec.stage_velocity[k]
        sol = solve_ivp(dynamics.rhs, (t, t + PERIOD), x, method='Radau', rtol=1e-13,
                        atol=ref_plant.atol * 1e-3, args=(ref_plant.packed, u, vel, yc, t))
        assert sol.success, sol.message
        x, t, yc = sol.y[:, -1], t + PERIOD, yc + vel * PERIOD
        reference.append(x)
    errors = {}
    for rtol, lt in ((1e-7, 1e-15), (1e-9, 1e-16)):
        plant = _start(config, rec, k0, rtol=rtol, length_tolerance=lt)
        states = [plant.advance(PERIOD, rec.force[k], rec.stage_velocity[k]).state
                  for k in range(k0, k1)]
        # In units of each plant's own tolerance, and of the default one.
        errors[rtol] = (max(_scaled(plant, s, r) for s, r in zip(states, reference)),
                        max(_scaled(ref_plant, s, r) for s, r in zip(states, reference)))
    assert errors[1e-7][0] < 5.0, errors
    assert errors[1e-9][0] < 5.0, errors
    # The error falls with the tolerance (measured: by 3.5-4.4x for 10x on lengths, 100x
    # on rtol; the largest error of the first run is at the snap, of the second at the end).
    assert errors[1e-9][1] < errors[1e-7][1] / 3.0, errors


@pytest.mark.parametrize('t_shift', [1.0, 1e3])
def test_slips_resolve_at_large_t(approach, t_shift):
    config, rec = approach
    near, far = _start(config, rec, 19), _start(config, rec, 19, t_shift)
    for k in (19, 20):  # the snap: steps of ~1e-13 s; the old floor 1e-10 |t| stopped it
        a = near.advance(PERIOD, rec.force[k], rec.stage_velocity[k])
        b = far.advance(PERIOD, rec.force[k], rec.stage_velocity[k])
    assert a.extremes['particle_velocity_max'] > 0.1
    assert b.t == pytest.approx(t_shift + rec.t[21], rel=1e-15)
    assert _scaled(near, b.state, a.state) < 1.0


def _run(plant, rec, k0, k1, cold):
    states, n_jac = [], []
    for k in range(k0, k1):
        if cold:
            radau.invalidate(plant._work)
        before = plant.n_jacobians
        states.append(plant.advance(PERIOD, rec.force[k], rec.stage_velocity[k]).state)
        n_jac.append(plant.n_jacobians - before)
    return np.array(states), np.array(n_jac)


def test_reuse_across_periods_gives_the_cold_start_trajectory(approach):
    config, rec = approach
    warm, warm_jac = _run(_start(config, rec, 5), rec, 5, 36, cold=False)
    cold, cold_jac = _run(_start(config, rec, 5), rec, 5, 36, cold=True)
    plant = _start(config, rec, 5)
    # Different step sequences through slips: the global errors of two runs at rtol 1e-7.
    for w, c in zip(warm, cold):
        assert _scaled(plant, w, c) < 10.0
    assert np.all(cold_jac >= 1)
    # Quiet approach: J kept from period to period. (Through slips J is recomputed within
    # the periods anyway, and the two runs take different paths: no total to compare.)
    assert np.sum(warm_jac[:10] == 0) >= 8


def test_a_stage_velocity_step_or_a_set_state_forces_a_cold_start(approach):
    config, rec = approach
    plant = _start(config, rec, 5)
    for k in range(5, 8):
        plant.advance(PERIOD, rec.force[k], rec.stage_velocity[k])
    before = plant.n_jacobians
    plant.advance(PERIOD, rec.force[8], rec.stage_velocity[8])
    assert plant.n_jacobians == before  # quiet: reused
    for change in ('velocity', 'state'):
        reference = Plant(config.plant, t0=plant.t)
        reference.state, reference.stage_position = plant.state.copy(), plant.stage_position
        reference.stage_velocity = plant.stage_velocity
        velocity = rec.stage_velocity[9]
        if change == 'velocity':
            velocity = -velocity  # a reversal: an impulsive kick of theta_dot
        else:
            x = plant.state.copy()
            x[dynamics.Z] += 1e-12
            plant.state, reference.state = x, x.copy()
        before = plant.n_jacobians
        a = plant.advance(PERIOD, rec.force[9], velocity)
        assert plant.n_jacobians > before, change
        b = reference.advance(PERIOD, rec.force[9], velocity)
        assert _scaled(plant, a.state, b.state) < 3.0, change


def test_advance_without_log_keeps_extremes_and_state(approach):
    config, rec = approach
    a, b = _start(config, rec, 19), _start(config, rec, 19)
    for k in (19, 20):
        ra = a.advance(PERIOD, rec.force[k], rec.stage_velocity[k])
        rb = b.advance(PERIOD, rec.force[k], rec.stage_velocity[k], keep_log=False)
    assert ra.log_t.shape == (ra.n_steps + 1,) and ra.n_steps > 100
    assert rb.log_t.shape == (0,) and rb.log_x.shape == (0, dynamics.N_STATES)
    np.testing.assert_array_equal(ra.state, rb.state)
    assert ra.extremes == rb.extremes
    # The extremes cover every step: the snap's speed is far above the tick values.
    assert ra.extremes['particle_velocity_max'] == pytest.approx(
        np.abs(ra.log_x[:, dynamics.YP_DOT]).max(), rel=1e-15)
    assert ra.extremes['particle_velocity_max'] > 100 * abs(ra.state[dynamics.YP_DOT])
    assert math.isfinite(rb.extremes['normal_force_max'])


@pytest.fixture(scope='module')
def slow_push():
    """
    200 periods of the 1 um/s push after the snap-in: (config, commands, reference).

    The PID closed loop runs 3.5 ms (the snap-in is at ~3 ms) and records the next 200
    periods' force and stage velocity: six slips (one per ~33 periods), and between them
    the stuck particle's velocity rings through zero (torsion ringing, height control)
    about once per two periods. The reference replays them at rtol 1e-10 and lengths to
    1e-18 m (1000x tighter).
    """
    config = load_config(scenario='push_100nm_1um_s')
    sc = config.scenario
    pid = config.create_controller('pid')
    plant = Plant(config.plant)
    start, commands, last = None, [], 0.0
    for k in range(3700):
        velocity, height, _ = sc.command(k)
        if k == 3500:
            start = (plant.t, plant.state.copy(), plant.stage_position, plant.stage_velocity)
        u = pid.update(observation(k * sc.control_period, plant, height, last))
        if k >= 3500:
            commands.append((u, velocity))
        plant.advance(sc.control_period, u, velocity, keep_log=False)
        last = velocity
    _, ref = _replay(config, start, commands, rtol=1e-10, length_tolerance=1e-18)
    return config, commands, [start] + [(r.t, r.state, r.stage_position, vel)
                                        for r, (_, vel) in zip(ref, commands)], ref


def _replay(config, start, commands, locate=True, rtol=None, length_tolerance=None):
    params = config.plant
    if rtol is not None:
        params = dataclasses.replace(params, integrator=dataclasses.replace(
            params.integrator, rtol=rtol, length_tolerance=length_tolerance))
    plant = Plant(params, t0=start[0])
    plant.state, plant.stage_position, plant.stage_velocity = start[1].copy(), *start[2:]
    plant._work[0][radau.W_LOCATE] = float(locate)
    return plant, [plant.advance(PERIOD, u, vel) for u, vel in commands]


def _quiet_gaps(ref):
    """Return the runs [k0, k1) of 10+ stuck periods (max |y_p_dot| < 1 um/s) after slips."""
    stuck = np.array([r.extremes['particle_velocity_max'] < 1e-6 for r in ref] + [False])
    gaps, k0 = [], None
    for k, s in enumerate(stuck):
        if s and k0 is None and k > 0:
            k0 = k + 1
        if not s and k0 is not None:
            if k - k0 >= 10:
                gaps.append((k0, k))
            k0 = None
    return gaps


def _velocity_crossings(results):
    v = np.concatenate([r.log_x[1:, dynamics.YP_DOT] for r in results])
    return int(np.sum(np.diff(np.sign(v)) != 0))


def test_stuck_stretches_with_velocity_crossings_match_a_tight_reference(slow_push):
    config, commands, starts, ref = slow_push
    gaps = _quiet_gaps(ref)
    assert sum(k1 - k0 for k0, k1 in gaps) >= 120
    assert sum(_velocity_crossings(ref[k0:k1]) for k0, k1 in gaps) >= 50  # the kinks
    errors = {}
    for locate in (True, False):
        errors[locate] = 0.0
        for k0, k1 in gaps:  # each from the reference's state at its start
            plant, out = _replay(config, starts[k0], commands[k0:k1], locate=locate)
            errors[locate] = max(errors[locate], *(_scaled(plant, a.state, b.state)
                                                   for a, b in zip(out, ref[k0:k1])))
    # Every period end, in units of the plant's tolerance. Measured: 0.39 located, 0.88
    # crawling through the kinks on error control alone (up to 3.9 from other starts;
    # scipy's Radau at rtol 1e-11 restarted every period agrees with the reference).
    assert errors[True] < 1.0, errors
    assert errors[True] < errors[False], errors


def test_located_kinks_cost_about_one_step_each(slow_push):
    config, commands, starts, ref = slow_push
    totals = {}
    for locate in (True, False):
        n_kinks = crossings = attempts = n_jac = 0
        counts = []
        for k0, k1 in _quiet_gaps(ref):
            plant, out = _replay(config, starts[k0], commands[k0:k1], locate=locate)
            n_kinks += plant._work[0][radau.W_KINKS]
            crossings += _velocity_crossings(out)
            counts += [r.n_steps + r.n_rejected for r in out]
            n_jac += plant.n_jacobians
        totals[locate] = (n_kinks, crossings, np.array(counts), n_jac)
    n_kinks, crossings, attempts, n_jac = totals[True]
    assert totals[False][0] == 0
    assert 0.9 * crossings <= n_kinks <= crossings + 5  # (one at a period end is not logged)
    # Measured (deterministic): the median stuck period takes 8 attempts; each of the 81
    # located kinks adds 1.9; unlocated, the stretches take 2.5x the attempts (1599
    # against 4022) and 3x the Jacobians (221 against 677).
    assert (attempts.sum() - np.median(attempts) * len(attempts)) / n_kinks < 3.0
    assert attempts.sum() < 0.6 * totals[False][2].sum()
    assert n_jac < 0.6 * totals[False][3]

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
The redesign's numerics (linearization, regular form, fast CARE) against independent references.

- The linearization (the model's Jacobian entry point and the exact input vector) equals a
  tight central difference of the model at states along the default run (free, snap-in,
  contact, push).
- The regular-form kernel equals T1 T0 and T A T^-1 built here with numpy (matrix inverse).
- The reduced design's one-kernel path gives the general path's linearization, design
  model, K and P bit for bit on every redesign of a default SMC run.
- The certified Newton-Kleinman CARE equals scipy's ``solve_continuous_are`` on every
  design model a default run meets (SMC and LQR), cold and warm; warm equals cold.
- Where no stabilizing solution exists the fast path fails and the checked path names the
  mode; with a singular Q the closed loop is certified by its eigenvalues.
"""

import math

import numpy as np
import pytest
import scipy.linalg

from afm_ros.config import load_config
from afm_ros.control import care
from afm_ros.control import linearize as lz
from afm_ros.control.registry import create
from afm_ros.embedded import run_embedded
from afm_ros.model import dynamics
from afm_ros.model.plant import STATE_SCALE

TICKS = (0, 15, 21, 30, 45, 59)   # free, approaching, snap-in, contact, push, end


@pytest.fixture(scope='module')
def runs():
    """Run the SMC and the LQR on the default scenario; keep every linearization designed on."""
    config = load_config()
    out = {}
    for name in ('smc', 'lqr'):
        ctrl = create(config.controller, config.raw['plant'],
                      config.scenario.control_period, name)
        seen = []
        linearize, fused = lz.linearize, lz.reduced_design

        def spy(*args, _seen=seen, _linearize=linearize):
            lin = _linearize(*args)
            _seen.append(lin)
            return lin

        def spy_fused(*args, _seen=seen, _fused=fused):
            found = _fused(*args)
            if found is not None:   # else the general path linearizes (spy)
                _seen.append(found[0])
            return found
        lz.linearize, lz.reduced_design = spy, spy_fused
        try:
            rec = run_embedded(config, ctrl)
        finally:
            lz.linearize, lz.reduced_design = linearize, fused
        out[name] = ctrl, rec, seen
    return config, out


def central_difference(packed, x0, u0, yc, rel_step=1e-5):
    """Return df/dx by central differences, steps rel_step * STATE_SCALE."""
    a = np.empty((dynamics.N_STATES, dynamics.N_STATES))
    for j in range(dynamics.N_STATES):
        step = rel_step * STATE_SCALE[j]
        xp, xm = x0.copy(), x0.copy()
        xp[j] += step
        xm[j] -= step
        a[:, j] = (dynamics.rhs(0.0, xp, packed, u0, 0.0, yc, 0.0)
                   - dynamics.rhs(0.0, xm, packed, u0, 0.0, yc, 0.0)) / (2 * step)
    return a


@pytest.mark.parametrize('k', TICKS)
def test_linearization_matches_a_tight_central_difference(runs, k):
    config, out = runs
    ctrl, rec, _ = out['smc']
    x0, yc, u0 = np.asarray(rec.state[k]), rec.stage_position[k], rec.force[k]
    lin = lz.linearize(ctrl.packed, rec.t[k], x0, u0, yc)
    ref = central_difference(ctrl.packed, x0, u0, yc)
    # The reference's own error (steps 1e-5 vs 1e-4 of STATE_SCALE) is ~1e-9 of the row
    # scale on this block; the forward-difference placeholder of the Jacobian is within
    # 3.3e-8, an analytic one far closer. A wrong term is off by O(1).
    kept = list(lz.KEPT['reduced'])
    block = np.ix_(kept, kept)
    row = np.abs(ref[block]).max(axis=1, keepdims=True)
    assert np.all(np.abs(lin.a[block] - ref[block]) <= 1e-6 * row)
    # B is exact: f(x, 1) - f(x, 0) equals the first column of the inverse mass matrix.
    d = ctrl.derived
    m12 = config.plant.cantilever.tip_mass * d.tip_lever / 2 * math.sin(x0[dynamics.THETA])
    det = d.inertia_theta * d.mass_z - m12 ** 2
    assert lin.b[dynamics.Z_DOT] == pytest.approx(d.inertia_theta / det, rel=1e-9)
    assert lin.b[dynamics.THETA_DOT] == pytest.approx(-m12 / det, rel=1e-6)
    np.testing.assert_allclose(lin.f0, dynamics.rhs(0.0, x0, ctrl.packed, u0, 0.0, yc, 0.0),
                               rtol=1e-12, atol=1e-300)


@pytest.mark.parametrize('kind', ['reduced', 'full'])
def test_regular_form_kernel_equals_the_numpy_construction(runs, kind):
    config, out = runs
    ctrl, _, seen = out['smc']
    d = ctrl.derived
    for lin in seen:
        dm = lz.design_model(lin, ctrl.model, d, kind)
        kept = list(lz.KEPT[kind])
        names = lz.COORDINATES[kind]
        n = len(kept)
        t0 = np.eye(n)
        t0[names.index('e_z'), kept.index(dynamics.THETA)] = \
            d.tip_lever * math.sin(lin.x0[dynamics.THETA])
        b_t0 = t0 @ lin.b[kept]
        t1 = np.eye(n)
        t1[:-1, -1] = -b_t0[:-1] / b_t0[-1]
        t = t1 @ t0
        a = t @ lin.a[np.ix_(kept, kept)] @ np.linalg.inv(t)
        np.testing.assert_allclose(dm.transform, t, rtol=1e-14, atol=0)
        scale = np.abs(a).max(axis=1, keepdims=True)
        assert np.all(np.abs(dm.a - a) <= 1e-12 * scale)
        assert np.all(dm.b[:-1] == 0.0) and dm.b[-1] == pytest.approx((t @ lin.b[kept])[-1])


def design_problems(runs):
    """Every (A, B, Q, R) the default runs' redesigns solved (SMC's A11, A12; the LQR's)."""
    config, out = runs
    ctrl, _, seen = out['smc']
    g = ctrl.gains
    problems = []
    for lin in seen:
        a11, a12 = lz.design_model(lin, ctrl.model, ctrl.derived).partition()
        problems.append((a11, a12, np.diag(g.q1), np.array([[g.r1]])))
    ctrl, _, seen = out['lqr']
    for lin in seen:
        a, b = lz.design_model(lin, ctrl.model, ctrl.derived).scaled()
        problems.append((a, b[:, None] * ctrl.force_scale, np.diag(ctrl.gains.q),
                         np.array([[ctrl.gains.r]])))
    assert len(problems) == 12   # 6 redesigns each
    return problems


def test_fast_care_equals_scipy_on_the_design_models_of_a_run(runs):
    previous = {}
    warm_starts = 0
    for a, b, q, r in design_problems(runs):
        ref = scipy.linalg.solve_continuous_are(a, b, q, r)
        n = a.shape[0]
        cold = care.solve(a, b, q, r)
        warm = care.solve(a, b, q, r, previous.get(n))
        for sol in (cold, warm):
            assert sol.ok, care.STATUS[sol.status]
            np.testing.assert_allclose(sol.p, ref, rtol=1e-9, atol=1e-12 * np.abs(ref).max())
            np.testing.assert_allclose(sol.k, np.linalg.solve(r, b.T @ ref), rtol=1e-9)
        # Warm start equals cold start. Where the previous gain stabilizes the new model
        # Newton converges in a few steps; where it does not (the SMC's redesign after
        # snap-in) the warm attempt finds a non-stabilizing solution (rejected: P is
        # indefinite) and Bass's start takes over. (Measured: they agree to 5e-12; the
        # lightly damped torsion makes these CAREs ill-conditioned at ~1e4.)
        np.testing.assert_allclose(warm.p, cold.p, rtol=1e-10, atol=1e-13 * np.abs(ref).max())
        if n in previous:
            k0 = np.linalg.solve(r, b.T @ previous[n])
            if np.linalg.eigvals(a - b @ k0).real.max() < 0.0:
                assert warm.steps <= 8 < 20 < cold.steps   # measured: 3-7 and 23-31
                warm_starts += 1
            else:
                assert warm.steps > cold.steps
        previous[n] = cold.p
    assert warm_starts >= 8   # of the 10 redesigns after the first of each run


def test_the_one_kernel_reduced_design_equals_the_general_path_bit_for_bit(runs):
    config, out = runs
    ctrl = out['smc'][0]
    sigma_all, omega = lz.scales(ctrl.model, ctrl.derived)
    q, r = np.diag(ctrl.gains.q1), np.array([[ctrl.gains.r1]])
    p0 = None
    found = 0
    for lin in out['smc'][2]:
        dm = lz.design_model(lin, ctrl.model, ctrl.derived, 'reduced')
        a11, a12 = dm.partition()
        general = care.solve(a11, a12, q, r, p0, lz.RESIDUAL_TOLERANCE)
        fused = lz.reduced_design(ctrl.packed, lin.t, lin.x0, lin.u0, lin.stage_position,
                                  ctrl.derived, sigma_all, omega, ctrl.period, q, r, p0)
        if fused is None:   # only where A11 is near Nyquist or the kernel did not certify
            status = care.care_newton(a11, a12, q, r, np.zeros((3, 3)) if p0 is None else p0,
                                      p0 is not None,
                                      care.kernel_tolerance(lz.RESIDUAL_TOLERANCE, 3))[2]
            assert (omega * np.linalg.norm(a11) > math.pi / ctrl.period
                    or status != care.OK)
            p0 = general.p
            continue
        lin_f, dm_f, k, p = fused
        for name in ('x0', 'f0', 'a', 'b'):
            assert np.array_equal(getattr(lin_f, name), getattr(lin, name)), name
        for name in ('transform', 'a', 'b', 'sigma'):
            assert np.array_equal(getattr(dm_f, name), getattr(dm, name)), name
        assert (dm_f.kind, dm_f.names, dm_f.kept, dm_f.omega, dm_f.b1_residue) == (
            dm.kind, dm.names, dm.kept, dm.omega, dm.b1_residue)
        assert general.ok
        assert np.array_equal(p, general.p) and np.array_equal(k, general.k)
        p0 = p
        found += 1
    assert found == 6, found   # every redesign of the run
    # Where the bound omega ||A11~||_F exceeds the Nyquist rate, the eigenvalues decide:
    # the one-kernel path declines (the general path then reports the fast modes).
    lin = out['smc'][2][-1]
    a11 = lz.design_model(lin, ctrl.model, ctrl.derived, 'reduced').partition()[0]
    slow = 2.0 * math.pi / (omega * np.linalg.norm(a11))   # a period with pi/T below it
    assert lz.reduced_design(ctrl.packed, lin.t, lin.x0, lin.u0, lin.stage_position,
                             ctrl.derived, sigma_all, omega, slow, q, r, None) is None


def test_lq_gain_fast_and_checked_paths_agree(runs):
    for a, b, q, r in design_problems(runs)[:3]:
        names = tuple(f'x{i}' for i in range(a.shape[0]))
        k_fast, p_fast, problems_fast = lz.lq_gain(a, b, q, r, names)
        k_slow, p_slow, problems_slow = lz.lq_gain(a, b, q, r, names, fast=False)
        assert problems_fast == problems_slow == []
        np.testing.assert_allclose(k_fast, k_slow, rtol=1e-9)
        np.testing.assert_allclose(p_fast, p_slow, rtol=1e-9, atol=1e-12 * np.abs(p_slow).max())


def test_unstabilizable_model_fails_fast_and_the_checked_path_names_the_mode():
    # x1' = x1 (unstable), untouched by u; x2' = -x2 + u.
    a = np.array([[1.0, 0.0], [0.0, -1.0]])
    b = np.array([[0.0], [1.0]])
    q, r = np.eye(2), np.array([[1.0]])
    sol = care.solve(a, b, q, r)
    assert not sol.ok
    warm = care.solve(a, b, q, r, np.eye(2))   # a warm start does not rescue it
    assert not warm.ok
    k, p, problems = lz.lq_gain(a, b, q, r, ('x1', 'x2'))
    assert k is None and p is None
    assert len(problems) == 1 and 'lambda = 1+0j' in problems[0]
    assert 'not stabilizable' in problems[0] and 'x1' in problems[0]


def test_a_warm_start_that_is_not_stabilizing_restarts_cold():
    # Double integrator x1' = x2, x2' = u: P0 = -I gives K0 = -B'P0 = [0, 1] (anti-damping).
    a = np.array([[0.0, 1.0], [0.0, 0.0]])
    b = np.array([[0.0], [1.0]])
    q, r = np.eye(2), np.array([[1.0]])
    ref = scipy.linalg.solve_continuous_are(a, b, q, r)
    sol = care.solve(a, b, q, r, -np.eye(2))
    assert sol.ok
    np.testing.assert_allclose(sol.p, ref, rtol=1e-10)
    # Textbook: P = [[sqrt 3, 1], [1, sqrt 3]] for this problem.
    np.testing.assert_allclose(sol.p, [[math.sqrt(3), 1.0], [1.0, math.sqrt(3)]], rtol=1e-10)


def test_singular_q_is_certified_by_the_closed_loop_eigenvalues(runs):
    # Only e_z weighted: Q + K'RK is singular, the Lyapunov inequality not strict.
    a, b, _, r = design_problems(runs)[3]
    q = np.diag([0.0, 1.0, 0.0])
    ref = scipy.linalg.solve_continuous_are(a, b, q, r)
    sol = care.solve(a, b, q, r)
    assert sol.ok
    np.testing.assert_allclose(sol.p, ref, rtol=1e-8, atol=1e-10 * np.abs(ref).max())
    assert np.linalg.eigvals(a - b @ sol.k).real.max() < 0.0


def test_surface_gradient_is_k_one_times_the_transform(runs):
    config, out = runs
    ctrl = out['smc'][0]
    for lin in out['smc'][2]:
        dm = lz.design_model(lin, ctrl.model, ctrl.derived, 'reduced')
        a11, a12 = dm.partition()
        k_scaled = care.solve(a11, a12, np.diag(ctrl.gains.q1),
                              np.array([[ctrl.gains.r1]])).k.ravel()
        k_si, gradient = lz.surface_gradient(k_scaled, dm.sigma, dm.transform,
                                             lz.INDEX['reduced'], dynamics.N_STATES)
        # K = sigma_x2 K~ / sigma_x1 (s~ = s / sigma_x2), and g = [K, 1] T in numpy.
        np.testing.assert_allclose(k_si, dm.sigma[-1] * k_scaled / dm.sigma[:-1], rtol=1e-15)
        expected = np.zeros(dynamics.N_STATES)
        expected[list(lz.KEPT['reduced'])] = np.append(k_si, 1.0) @ dm.transform
        np.testing.assert_allclose(gradient, expected, rtol=1e-13,
                                   atol=1e-15 * np.abs(expected).max())
        assert gradient[dynamics.YP] == gradient[dynamics.YP_DOT] == gradient[dynamics.BP] == 0

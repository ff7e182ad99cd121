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
Equations of motion and the plant integrator against independent references.

- Linearized modes at rest (numerical Jacobian of ``dynamics.rhs``, eigenvalues) equal
  sqrt(k_z / (m_t + m_c)), sqrt(k_theta / (I_t + I_c)) and the LuGre bristle mode.
- The Lagrangian coupling terms conserve the cantilever's energy at large amplitude.
- The contact geometry (items 2, 4) matches a direct computation.
- ``Plant.advance`` over one and two control periods equals scipy's Radau at rtol 1e-10
  on the same right-hand side, with the input switching exactly at the period boundary.
"""
import copy
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from afm_ros.config import default_config_path, from_parameters, load_config, read_parameters_file
from afm_ros.embedded import run_embedded
from afm_ros.model import dynamics
from afm_ros.model.contact import dmt_force
from afm_ros.model.derived import derive
from afm_ros.model.friction import bristle_rate, lugre_force
from afm_ros.model.plant import IntegrationError, Plant, STATE_SCALE

PERIOD = 1e-6


def _params(gap=None, **cantilever):
    raw = copy.deepcopy(read_parameters_file(default_config_path()))
    if gap is not None:
        raw['plant']['geometry']['initial_gap'] = gap
    raw['plant']['cantilever'].update(cantilever)
    return from_parameters(raw).plant


def _jacobian(packed, x):
    jac = np.empty((dynamics.N_STATES, dynamics.N_STATES))
    for j in range(dynamics.N_STATES):
        step = np.zeros(dynamics.N_STATES)
        step[j] = 1e-6 * STATE_SCALE[j]
        up = dynamics.rhs(0.0, x + step, packed, 0.0, 0.0, 0.0, 0.0)
        down = dynamics.rhs(0.0, x - step, packed, 0.0, 0.0, 0.0, 0.0)
        jac[:, j] = (up - down) / (2.0 * step[j])
    return jac


def _closest(eigenvalues, target):
    return eigenvalues[np.argmin(np.abs(eigenvalues - target))]


@pytest.mark.parametrize('zeta_z, zeta_theta', [(0.0, 0.0), (0.05, 0.1)])
def test_linearized_modes_at_rest(zeta_z, zeta_theta):
    # Tip 10 um from the particle: no interaction force or stiffness to speak of.
    p = _params(gap=10e-6, damping_ratio_z=zeta_z, damping_ratio_theta=zeta_theta)
    d = derive(p)
    eig = np.linalg.eigvals(_jacobian(dynamics.pack(p, d), np.zeros(dynamics.N_STATES)))
    w_z = math.sqrt(d.k_z / (p.cantilever.tip_mass + d.m_c))
    w_th = math.sqrt(d.k_theta / (p.cantilever.tip_inertia + d.i_c))
    assert w_z == pytest.approx(2.4117e4, rel=1e-4)   # docs/MODEL.md, Parameters
    assert w_th == pytest.approx(1.0491e6, rel=1e-4)
    fr = p.friction
    w_b = math.sqrt(fr.bristle_stiffness / d.m_p)
    zeta_b = fr.bristle_damping / (2.0 * math.sqrt(fr.bristle_stiffness * d.m_p))
    for w, zeta in ((w_z, zeta_z), (w_th, zeta_theta), (w_b, zeta_b)):
        expected = complex(-zeta * w, w * math.sqrt(1.0 - zeta ** 2))
        lam = _closest(eig, expected)
        assert abs(lam - expected) < 1e-6 * w, (lam, expected)
        assert abs(_closest(eig, expected.conjugate()) - expected.conjugate()) < 1e-6 * w
    # The seventh: the particle's position, free to be anywhere (eigenvalue 0).
    assert abs(_closest(eig, 0.0)) < 1e-6 * w_z


def test_cantilever_energy_is_conserved_at_large_amplitude():
    # No damping, stage at rest, particle far away: the Lagrangian of the lumped
    # cantilever, with its m_t (H'/2) sin(theta) z' theta' coupling and the centripetal
    # term, conserves T + V. At theta = 0.2 rad a wrong or missing term breaks this.
    p = _params(gap=50e-6)
    d = derive(p)
    packed = dynamics.pack(p, d)
    m_t, lever = p.cantilever.tip_mass, d.tip_lever
    idx = [dynamics.THETA, dynamics.Z, dynamics.THETA_DOT, dynamics.Z_DOT]

    def cantilever_rhs(t, q):
        # The particle states stay at rest (no force reaches them from 50 um away).
        x = np.zeros(dynamics.N_STATES)
        x[idx] = q
        return dynamics.rhs(t, x, packed, 0.0, 0.0, 0.0, 0.0)[idx]

    sol = solve_ivp(cantilever_rhs, (0.0, 3e-5), [0.2, 0.0, 0.0, 1e-2], method='DOP853',
                    rtol=1e-12, atol=[1e-16, 1e-20, 1e-10, 1e-14])
    assert sol.success
    th, z, thd, zd = sol.y
    torsion = 0.5 * d.inertia_theta * thd ** 2 + 0.5 * d.k_theta * th ** 2
    vertical = 0.5 * d.mass_z * zd ** 2 + 0.5 * d.k_z * z ** 2
    total = torsion + vertical + m_t * 0.5 * lever * np.sin(th) * zd * thd
    assert np.ptp(total) < 1e-10 * total[0]
    # The coupling is exercised: the modes exchange percents of the energy.
    assert np.ptp(vertical) > 1e-2 * total[0]
    assert np.ptp(torsion + vertical) > 1e-2 * total[0]


def test_contact_geometry_and_forces_match_a_direct_computation():
    p = _params()
    d = derive(p)
    packed = dynamics.pack(p, d)
    x = np.zeros(dynamics.N_STATES)
    x[dynamics.THETA], x[dynamics.Z], x[dynamics.YP] = -3e-6, -2e-10, 0.5e-9
    yc = 3e-9
    lever = p.cantilever.tip_height + p.cantilever.thickness / 2.0
    y_a = yc - lever * math.sin(x[dynamics.THETA])
    z_a = p.geometry.set_height + x[dynamics.Z] + lever * (1.0 - math.cos(x[dynamics.THETA]))
    dy, dz = d.d_set + x[dynamics.YP] - y_a, p.particle.radius - z_a
    dist = math.hypot(dy, dz)
    h = dist - p.tip.radius - p.particle.radius
    it = p.interaction
    f = dmt_force(h, it.hamaker_tp, d.r_tp, d.e_tp, it.interatomic_distance)
    out = dynamics.interaction(x, yc, packed)
    assert h < 0.0 < f  # pressed in: repulsive
    assert out[dynamics.O_H] == pytest.approx(h, rel=1e-9)
    assert out[dynamics.O_ZA] == pytest.approx(z_a, rel=1e-12)
    assert out[dynamics.O_YA] == pytest.approx(y_a, rel=1e-12)
    assert out[dynamics.O_F] == pytest.approx(f, rel=1e-6)
    assert out[dynamics.O_FY] == pytest.approx(f * dy / dist, rel=1e-6)
    assert out[dynamics.O_FPS] == pytest.approx(d.adhesion_ps - f * dz / dist, rel=1e-9)
    # At rest with a relaxed bristle the friction force is zero: m_p y_p'' = F n_y.
    acc = dynamics.rhs(0.0, x, packed, 0.0, 0.0, yc, 0.0)
    assert acc[dynamics.YP_DOT] == pytest.approx(f * dy / dist / d.m_p, rel=1e-6)


def test_sincos_is_the_bits_of_libm():
    # dynamics.sincos sums the Taylor series below SINCOS_SMALL: the same bits as math.sin
    # and math.cos there (uniform and log-uniform angles, both signs, up to the switch).
    rng = np.random.default_rng(11)
    small = dynamics.SINCOS_SMALL
    th = np.concatenate([rng.uniform(-small, small, 50000),
                         rng.choice([-1.0, 1.0], 50000) * 10 ** rng.uniform(-14, -3, 50000),
                         [0.0, -0.0, 5e-324, np.nextafter(small, 0.0), -small, 0.3, -2.0]])
    for t in th:
        s, c = dynamics.sincos(float(t))
        assert (s, c) == (math.sin(t), math.cos(t)), t


@pytest.mark.parametrize('friction_sign', ['lugre', 'paper'])
def test_rhs_into_is_rhs_and_its_friction_is_lugre_force(friction_sign):
    # The integrator's in-place right-hand side: the same bits as rhs (which wraps it),
    # and its inlined LuGre sum the bits of friction.lugre_force (Eq. 19), in every regime.
    raw = copy.deepcopy(read_parameters_file(default_config_path()))
    raw['plant']['options']['friction_sign'] = friction_sign
    p = from_parameters(raw).plant
    packed = dynamics.pack(p, derive(p))
    fr = p.friction
    rng = np.random.default_rng(7)
    out = np.full(dynamics.N_STATES, np.nan)
    for v in (0.0, -0.0, 3e-9, -4e-8, 2e-5, -1e-3):      # stuck, creeping, slipping
        for _ in range(5):
            x = rng.normal(size=dynamics.N_STATES) * STATE_SCALE * 0.3
            x[dynamics.YP_DOT] = v
            args = (2e-7, x, packed, 1e-9, 5e-5, 1e-9, 1e-7)
            dynamics.rhs_into(out, *args)
            ref = dynamics.rhs(*args)
            assert np.array_equal(out, ref)
            b = x[dynamics.BP]
            lugre = lugre_force(v, b, fr.bristle_stiffness, fr.bristle_damping,
                                fr.damping_velocity, fr.viscous_damping, fr.coulomb_force,
                                fr.static_force, fr.stribeck_velocity)
            if friction_sign == 'paper':
                lugre *= np.sign(v)
            h, f, ny, nz, *_ = dynamics._contact(x, 1e-9 + 5e-5 * (2e-7 - 1e-7), packed)
            assert out[dynamics.YP_DOT] == (f * ny - lugre) / packed[dynamics.P_MP]
            assert out[dynamics.BP] == bristle_rate(v, b, fr.bristle_stiffness,
                                                    fr.coulomb_force, fr.static_force,
                                                    fr.stribeck_velocity)


def test_repulsive_contact_pushes_the_particle_forward_and_the_tip_back_and_down():
    # Item 4: with the apex below the particle centre (h_set < R_p) the paper's psi
    # branch pushes the particle backwards; the unit vector n does not. Springs relaxed
    # (x = 0), the stage 2.6 nm on: pressed in, so only the contact force acts.
    p = _params()
    packed = dynamics.pack(p, derive(p))
    x = np.zeros(dynamics.N_STATES)
    out = dynamics.interaction(x, 2.6e-9, packed)
    assert out[dynamics.O_H] < 0.0 < out[dynamics.O_F]
    acc = dynamics.rhs(0.0, x, packed, 0.0, 0.0, 2.6e-9, 0.0)
    assert acc[dynamics.YP_DOT] > 0.0    # particle forward
    assert acc[dynamics.THETA_DOT] > 0.0  # apex y_c - H' sin(theta) pushed back
    assert acc[dynamics.Z_DOT] < 0.0      # and down (the particle centre is higher)


# ---------------------------------------------------------------------------------------
# Plant.advance against scipy Radau at rtol 1e-10


@pytest.fixture(scope='module')
def approach():
    """Run the default scenario's first 20 ticks: the state just before the snap-in."""
    config = load_config()
    pid = config.create_controller('pid')
    return config, run_embedded(config, controller=pid, n_ticks=20)


def _reference(packed, x0, t0, yc0, inputs, atol):
    """Independent solve, restarted at each boundary with that period's inputs."""
    x, t, yc, states = np.array(x0, float), t0, yc0, []
    last = None
    for u, vel in inputs:
        if last is not None and vel != last:
            x = _momentum_jump(packed, x, last, vel)
        last = vel
        sol = solve_ivp(dynamics.rhs, (t, t + PERIOD), x, method='Radau', rtol=1e-10,
                        atol=atol, args=(packed, u, vel, yc, t))
        assert sol.success, sol.message
        x, t, yc = sol.y[:, -1], t + PERIOD, yc + vel * PERIOD
        states.append(x)
    return states


def _momentum_jump(packed, x, v_old, v_new):
    """Independent impulse: solve p(x_after, v_new) = p(x_before, v_old) with fsolve."""
    from scipy.optimize import fsolve
    target = np.array(dynamics.generalized_momenta(x, packed, v_old))

    def residual(rates):
        trial = x.copy()
        trial[dynamics.THETA_DOT], trial[dynamics.Z_DOT] = rates
        return (np.array(dynamics.generalized_momenta(trial, packed, v_new)) - target) / \
            np.abs(target).max()

    rates = fsolve(residual, [x[dynamics.THETA_DOT], x[dynamics.Z_DOT]], xtol=1e-14)
    out = x.copy()
    out[dynamics.THETA_DOT], out[dynamics.Z_DOT] = rates
    return out


def test_stage_velocity_step_conserves_the_generalized_momenta(approach):
    config, rec = approach
    plant = Plant(config.plant)
    x = rec.state[-1].copy()   # near contact, theta != 0
    dv = -1e-4
    after = dynamics.stage_velocity_step(x, plant.packed, dv)
    before_p = dynamics.generalized_momenta(x, plant.packed, 5e-5)
    after_p = dynamics.generalized_momenta(after, plant.packed, 5e-5 + dv)
    assert after_p == pytest.approx(before_p, rel=1e-12, abs=1e-30)
    # Positions do not jump; the torsion rate does, by m_t (H'/2) dv / I to first order.
    assert np.array_equal(after[[0, 1, 2, 5]], x[[0, 1, 2, 5]])
    d = plant.derived
    kick = config.plant.cantilever.tip_mass * d.tip_lever / 2 * dv / d.inertia_theta
    assert after[dynamics.THETA_DOT] - x[dynamics.THETA_DOT] == pytest.approx(kick, rel=1e-6)


def test_restart_is_the_three_setters_and_in_place_keeps_the_warm_start(approach):
    config, rec = approach
    k = 19
    plants = [Plant(config.plant) for _ in range(4)]
    for plant in plants:  # the same warm history for all
        plant.advance(PERIOD, rec.force[0], 5e-5)
    jump, setters, in_place, untouched = plants
    jump.restart(rec.t[k], rec.state[k].copy(), rec.stage_position[k])
    setters.t, setters.state = rec.t[k], rec.state[k].copy()
    setters.stage_position = rec.stage_position[k]
    in_place.restart(in_place.t, in_place.state.copy(), in_place.stage_position)
    results = [plant.advance(PERIOD, rec.force[k], 5e-5) for plant in plants]
    np.testing.assert_array_equal(results[0].log_x, results[1].log_x)
    assert results[0].n_rhs == results[1].n_rhs
    np.testing.assert_array_equal(results[2].log_x, results[3].log_x)
    assert in_place.n_jacobians == untouched.n_jacobians


def _scaled_error(plant, x, ref):
    return np.abs(x - ref) / (plant.atol + plant.rtol * np.abs(ref))


@pytest.mark.parametrize('case', ['snap_in_contact', 'stage_reversal'])
def test_two_periods_match_a_tight_reference_and_the_input_switch_does_not_leak(
        approach, case):
    config, rec = approach
    plant = Plant(config.plant)
    if case == 'snap_in_contact':
        # Ticks 19 and 20: the particle breaks away, snaps onto the tip and sticks.
        k = 19
        plant.state, plant.t = rec.state[k].copy(), rec.t[k]
        plant.stage_position = rec.stage_position[k]
        inputs = [(rec.force[k], 5e-5), (rec.force[k] + 3e-10, 5e-5)]
    else:
        # From rest: a force step and a stage reversal at the boundary.
        inputs = [(0.0, 5e-5), (1e-9, -5e-5)]
    x0, t0, yc0 = plant.state.copy(), plant.t, plant.stage_position
    atol = plant.atol * 1e-3
    ref = _reference(plant.packed, x0, t0, yc0, inputs, atol)

    first = plant.advance(PERIOD, *inputs[0])
    assert first.t == t0 + PERIOD and first.log_t[-1] == first.t
    assert first.stage_position == pytest.approx(yc0 + inputs[0][1] * PERIOD, rel=1e-15)
    np.testing.assert_array_equal(first.log_x[-1], first.state)
    assert np.all(_scaled_error(plant, first.state, ref[0]) < 3.0)

    second = plant.advance(PERIOD, *inputs[1])
    assert second.log_t[0] == first.t and second.t == first.t + PERIOD
    assert np.all(_scaled_error(plant, second.state, ref[1]) < 3.0)
    if case == 'snap_in_contact':
        a0 = config.plant.interaction.interatomic_distance
        assert first.extremes['separation_min'] > a0   # still approaching
        assert second.extremes['separation_min'] < a0  # contact within the period
        assert second.extremes['particle_velocity_max'] > 0.1  # m/s: the snap

    # No leak: the second input held from the start gives a distinguishably different
    # state at the first boundary, far outside the agreement above.
    leaked = _reference(plant.packed, x0, t0, yc0, inputs[1:], atol)[0]
    assert np.max(_scaled_error(plant, first.state, leaked)) > 100.0


def test_failed_integration_names_the_time_and_the_state():
    raw = copy.deepcopy(read_parameters_file(default_config_path()))
    raw['plant']['integrator']['max_steps'] = 3
    plant = Plant(from_parameters(raw).plant)
    with pytest.raises(IntegrationError, match=r'failed at t=.* s .*more than 3 steps.*'
                                               r'theta=.*y_p=.*z_dot='):
        plant.advance(PERIOD, 0.0, 5e-5)


@pytest.mark.parametrize('bad', [(PERIOD, math.nan, 0.0), (PERIOD, 0.0, math.inf),
                                 (0.0, 0.0, 0.0), (-PERIOD, 0.0, 0.0)])
def test_advance_rejects_bad_inputs(bad):
    plant = Plant(_params())
    with pytest.raises(ValueError):
        plant.advance(*bad)
    assert plant.t == 0.0 and not np.any(plant.state)

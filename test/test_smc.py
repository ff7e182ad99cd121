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
The optimal sliding-mode controller (paper Sec. 3) against independent references.

- The linearization equals the model's own (numba) Jacobian; the regular form has B1 = 0
  and its e_z coordinate is the apex height error to first order.
- K_LQ equals a Riccati solution computed here by the Hamiltonian eigenvector method
  (numpy only, not scipy's solver) for the same linearization, regular form and scaling,
  built here from the formulas of docs/CONTROL.md.
- u_eq zeroes s_dot of the model (Eq. 28, checked by differentiating s along the model's
  flow) and the switching term makes s s_dot < 0 (Eq. 30, docs/CONTROL.md 1.1, item 16).
- The reaching condition holds after the reaching phase of a run that starts off the
  surface; a too small switching gain violates it (the check can fail).
- The paper's full-state design is reported as ill-posed and replaced, not crashed on.
"""

import copy
import logging
import math

import numpy as np
import pytest

from afm_ros.config import default_config_path, from_parameters, read_parameters_file
from afm_ros.control import linearize as lz
from afm_ros.control.base import Observation, observe
from afm_ros.control.registry import create
from afm_ros.control.surface import HISTORY_DESIGNS
from afm_ros.embedded import run_embedded
from afm_ros.metrics import summary_metrics
from afm_ros.model import dynamics
from afm_ros.model.plant import STATE_SCALE

H_SET = 7.68e-8


def config_with(smc=None, scenario=None):
    raw = read_parameters_file(default_config_path())
    raw = copy.deepcopy(raw)
    raw['controller']['smc'].update(smc or {})
    raw['scenario'].update(scenario or {})
    return from_parameters(raw)


def smc_controller(config):
    return create(config.controller, config.raw['plant'], config.scenario.control_period,
                  'smc')


@pytest.fixture(scope='module')
def in_contact():
    """Return an SMC that ran 31 ticks: its last redesign (t = 30 us) is in contact."""
    config = config_with()
    ctrl = smc_controller(config)
    rec = run_embedded(config, ctrl, n_ticks=31)
    assert rec.outputs[-1][dynamics.O_H] < config.plant.interaction.interatomic_distance
    assert ctrl.surface.lin.t == pytest.approx(30e-6)
    return config, ctrl, rec


def care_hamiltonian(a, b, q, r):
    """Stabilizing CARE solution from the stable invariant subspace of the Hamiltonian."""
    n = a.shape[0]
    ham = np.block([[a, -b @ np.linalg.solve(r, b.T)], [-q, -a.T]])
    eig, vec = np.linalg.eig(ham)
    stable = vec[:, eig.real < 0]
    assert stable.shape[1] == n
    p = np.real(stable[n:] @ np.linalg.inv(stable[:n]))
    return 0.5 * (p + p.T)


def test_linearization_matches_the_model_jacobian(in_contact):
    config, ctrl, rec = in_contact
    lin = ctrl.surface.lin
    ref = dynamics.jacobian(0.0, lin.x0, ctrl.packed, lin.u0, 0.0, lin.stage_position, 0.0,
                            STATE_SCALE)
    slow = list(lz.KEPT['reduced'])
    a, b = lin.a[np.ix_(slow, slow)], ref[np.ix_(slow, slow)]
    # Forward differences (the integrator's Jacobian) are first order: compare entries
    # that matter, relative to the row scale.
    row = np.abs(b).max(axis=1, keepdims=True)
    assert np.abs(a - b).max() / row.max() < 1e-4
    assert np.all(np.abs(a - b) <= 1e-4 * row + 1e-30)
    # B is the exact input column: the base mass matrix inverse.
    d = ctrl.derived
    m12 = config.plant.cantilever.tip_mass * d.tip_lever / 2 * math.sin(lin.x0[0])
    det = d.inertia_theta * d.mass_z - m12 ** 2
    assert lin.b[dynamics.Z_DOT] == pytest.approx(d.inertia_theta / det, rel=1e-9)
    assert lin.b[dynamics.THETA_DOT] == pytest.approx(-m12 / det, rel=1e-6)


def test_regular_form_and_height_coordinate(in_contact):
    config, ctrl, rec = in_contact
    dm = ctrl.surface.design
    assert dm.names == ('theta', 'e_z', 'theta_dot', 'z_dot')
    assert np.all(dm.b[:-1] == 0.0) and dm.b1_residue < 1e-12
    assert dm.b[-1] == pytest.approx(ctrl.surface.lin.b[dynamics.Z_DOT], rel=1e-12)
    # e_z row of T applied to a small deviation = change of the model's apex height.
    x0 = ctrl.surface.lin.x0
    dx = np.zeros(7)
    dx[dynamics.THETA], dx[dynamics.Z] = 2e-8, 3e-12
    yc = ctrl.surface.lin.stage_position
    za = [dynamics.interaction(x, yc, ctrl.packed)[dynamics.O_ZA] for x in (x0, x0 + dx)]
    coord = dm.transform @ dx[list(dm.kept)]
    assert coord[1] == pytest.approx(za[1] - za[0], rel=1e-6)


def test_k_lq_equals_an_independent_riccati_solution(in_contact):
    config, ctrl, rec = in_contact
    lin, gains = ctrl.surface.lin, ctrl.gains
    d = ctrl.derived
    # Regular form built here: coordinates [theta, e_z, theta_dot', z_dot].
    slow = [dynamics.THETA, dynamics.Z, dynamics.THETA_DOT, dynamics.Z_DOT]
    a, b = lin.a[np.ix_(slow, slow)], lin.b[slow]
    t = np.eye(4)
    t[1, 0] = d.tip_lever * math.sin(lin.x0[dynamics.THETA])
    t[2, 3] = -b[2] / b[3]
    a_rf = t @ a @ np.linalg.inv(t)
    # Scaling of docs/CONTROL.md: lengths a0, angle a0/H', rates omega x, time omega t.
    a0 = config.plant.interaction.interatomic_distance
    omega = math.sqrt(d.k_theta / d.inertia_theta)
    sigma = np.array([a0 / d.tip_lever, a0, omega * a0 / d.tip_lever, omega * a0])
    a_sc = np.diag(1 / sigma) @ a_rf @ np.diag(sigma) / omega
    a11, a12 = a_sc[:3, :3], a_sc[:3, 3:]
    q, r = np.diag(gains.q1), np.array([[gains.r1]])
    p = care_hamiltonian(a11, a12, q, r)
    k_scaled = (np.linalg.solve(r, a12.T @ p)).ravel()
    k_si = sigma[3] * k_scaled / sigma[:3]
    np.testing.assert_allclose(ctrl.surface.k_scaled, k_scaled, rtol=1e-7)
    np.testing.assert_allclose(ctrl.surface.k, k_si, rtol=1e-7)
    diag = rec.diagnostics[-1]
    np.testing.assert_allclose([diag[f'K_LQ_{i}'] for i in (1, 2, 3)], k_si, rtol=1e-7)
    # The design is the stabilizing one: the sliding motion (Eq. 24, x2 = -K x1) is stable.
    assert np.linalg.eigvals(a11 - a12 @ k_scaled[None, :]).real.max() < 0


def _s_dot(ctrl, obs, u):
    """Return d s/dt of the model under force u by a central difference along its flow."""
    sf = ctrl.surface
    ref = lz.reference(sf.lin, 'reduced', ctrl.derived, ctrl.model.geometry.set_height,
                       obs.set_height)
    f = dynamics.rhs(0.0, obs.state, ctrl.packed, u, 0.0, obs.stage_position, 0.0)
    dt = 1e-12
    return (sf.value(obs.state + dt * f, ref) - sf.value(obs.state - dt * f, ref)) / (2 * dt)


def test_equivalent_control_zeroes_s_dot_and_switching_makes_s_s_dot_negative(in_contact):
    config, ctrl, rec = in_contact
    rng = np.random.default_rng(4)
    signs = []
    for k in (22, 26, 30):
        for _ in range(5):
            x = np.asarray(rec.state[k]) + rng.normal(0, 1, 7) * np.array(
                [1e-7, 0, 2e-12, 0.5, 0, 0, 5e-6])
            obs = Observation(t=30.5e-6, state=x, stage_position=rec.stage_position[k],
                              stage_velocity=5e-5, set_height=H_SET)
            fresh = copy.deepcopy(ctrl)   # same surface (no redesign before t = 40 us)
            u = fresh.update(obs)
            diag = fresh.diagnostics()
            scale = abs(_s_dot(fresh, obs, diag['u_eq'] + 1e-10)
                        - _s_dot(fresh, obs, diag['u_eq']))
            assert abs(_s_dot(fresh, obs, diag['u_eq'])) < 1e-6 * scale
            assert diag['u'] == u == pytest.approx(diag['u_eq'] + diag['switching'])
            signs.append(diag['s'] * _s_dot(fresh, obs, u))
    assert all(value < 0 for value in signs)


def test_default_run_holds_the_height_within_a_few_picometres():
    config = config_with()
    ctrl = smc_controller(config)
    rec = run_embedded(config, ctrl)
    m = summary_metrics(rec, config)
    # Measured: RMS 0.82 pm, max 2.0 pm (docs/CONTROL.md).
    assert m['height_error_rms'] < 2e-12 and m['height_error_max'] < 5e-12
    assert m['success']
    diag = rec.diagnostics[-1]
    assert diag['reaching_violations'] == 0 and diag['design_fallbacks'] == 0
    assert diag['relinearizations'] == 6      # every 10 us over 60 us
    assert len(ctrl.history) == 6
    # The history is bounded: a long run keeps the last HISTORY_DESIGNS designs.
    obs = observe(float(np.asarray(rec.t)[-1]) + 1e-6, np.asarray(rec.state)[-1].copy(),
                  float(np.asarray(rec.stage_position)[-1]), 0.0,
                  float(np.asarray(rec.set_height)[-1]))
    for _ in range(HISTORY_DESIGNS):
        ctrl.redesign(obs)
    assert len(ctrl.history) == HISTORY_DESIGNS and ctrl.history[-1][0] == obs.t
    assert ctrl.relinearizations == 6 + HISTORY_DESIGNS
    # s stays inside the boundary layer through snap-in and stick-slip.
    s = np.array([d['s'] for d in rec.diagnostics])
    assert np.abs(s).max() < ctrl.gains.boundary_layer


def _offset_run(switching_gain, heights):
    config = config_with({'switching_gain': switching_gain},
                         {'segment_set_heights': heights})
    ctrl = smc_controller(config)
    rec = run_embedded(config, ctrl)
    return ctrl, rec


def test_reaching_condition_holds_after_the_reaching_phase():
    # Set height 0.3 nm above the rest position: s(0) = K e_z is about 6 phi off.
    ctrl, rec = _offset_run(2e-9, [H_SET + 3e-10, H_SET + 3e-10])
    s = np.array([d['s'] for d in rec.diagnostics])
    phi = ctrl.gains.boundary_layer
    assert abs(s[0]) > 5 * phi
    reached = np.array([d['reached'] for d in rec.diagnostics]) > 0
    first = int(np.argmax(reached))
    assert 0 < first <= 10
    # Reaching phase: |s| decreases at every tick (s s_dot < 0).
    assert np.all(np.abs(s[1:first + 1]) < np.abs(s[:first]))
    assert rec.diagnostics[-1]['reaching_violations'] == 0
    assert np.abs(s[first:]).max() <= phi


def test_reaching_violations_are_counted_when_the_switching_gain_is_too_small():
    # A set-height step down at contact; M = 1e-11 N cannot hold the surface.
    ctrl, rec = _offset_run(1e-11, [H_SET, H_SET - 3e-10])
    assert rec.diagnostics[-1]['reaching_violations'] > 0
    assert ctrl.violations == rec.diagnostics[-1]['reaching_violations']


def test_full_design_is_reported_ill_posed_and_replaced(caplog):
    config = config_with({'design': 'full', 'q1': [1e-4, 1e-4, 1.0, 1e-4, 1e-4, 1e-4]})
    ctrl = smc_controller(config)
    with caplog.at_level(logging.WARNING, logger='afm_ros.control.surface'):
        rec = run_embedded(config, ctrl)
    diag = rec.diagnostics[-1]
    assert diag['design_fallbacks'] == diag['relinearizations'] == 6
    report = ctrl.design_report
    assert 'ill-posed' in report and 'Nyquist' in report
    assert 'not stabilizable' in report and 'Falling back to the reduced design' in report
    # Logged once, not at every redesign.
    warnings = [r for r in caplog.records if 'full-state design' in r.getMessage()]
    assert len(warnings) == 1
    # K_LQ keeps the full design's six slots; the particle/bristle ones are zero.
    assert [diag[f'K_LQ_{i}'] for i in (2, 5, 6)] == [0.0, 0.0, 0.0]
    assert diag['K_LQ_3'] > 0
    # The fallback is the reduced design: the same run as the default.
    m = summary_metrics(rec, config)
    assert m['success'] and m['height_error_max'] < 5e-12

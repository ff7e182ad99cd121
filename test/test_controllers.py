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
Every registered controller through the same invariants, bad gains, metrics, compare.

Contract (default scenario, embedded): finite commands within the saturation limit, never
saturated, finite float diagnostics, the apex within HEIGHT_BOUND of its set height at
every tick, and a successful manipulation (contact made and kept on every integrator
step, no jump over the particle, the particle pushed at the stage velocity).
"""

import copy
import dataclasses
import math

import numpy as np
import pytest
import yaml

from afm_ros import compare
from afm_ros.config import default_config_path, from_parameters, load_config, read_parameters_file
from afm_ros.control import registry
from afm_ros.control.base import ControllerError, Observation, observe
from afm_ros.control.common import boundary_layer_switch, redesign_due, saturate
from afm_ros.control.registry import available, controller_config, create
from afm_ros.embedded import run_embedded, RunRecord
from afm_ros.metrics import chattering, summary_metrics
from afm_ros.model import dynamics
from afm_ros.params import ParameterError

#: Height error bound every controller must meet on the default scenario [m]. Measured
#: maxima: PID 38 pm, LQR 7.9 pm, the sliding-mode family 1.5-3 pm (docs/CONTROL.md).
HEIGHT_BOUND = 50e-12
#: Every built-in controller; a built-in one missing here, or one listed that is not built
#: in, is a test failure (test_registry_holds_exactly_the_builtin_controllers).
BUILTIN = ('classical_smc', 'discrete_smc', 'lqr', 'pid', 'smc', 'super_twisting')


@pytest.fixture(scope='module')
def config():
    return load_config()


@pytest.fixture(scope='module')
def runs(config):
    cache = {}

    def get(name):
        if name not in cache:
            ctrl = create(config.controller, config.raw['plant'],
                          config.scenario.control_period, name)
            rec = run_embedded(config, ctrl)
            cache[name] = ctrl, rec, summary_metrics(rec, config)
        return cache[name]
    return get


def test_registry_holds_exactly_the_builtin_controllers(monkeypatch):
    assert sorted(registry.BUILTIN) == list(BUILTIN)
    # With no plug-in installed (none is, in this tree), available() is the built-ins.
    monkeypatch.setattr(registry, '_pending', None)
    real = registry.importlib.metadata.entry_points
    monkeypatch.setattr(registry.importlib.metadata, 'entry_points', lambda **kw: (
        [] if kw.get('group') == registry.ENTRY_POINT_GROUP else real(**kw)))
    assert available() == list(BUILTIN)
    for name in BUILTIN:
        entry = registry.lookup(name)
        assert entry.factory.name == name and entry.schema is entry.factory.Params


@pytest.mark.parametrize('name', available())
def test_controller_contract_on_the_default_scenario(name, config, runs):
    ctrl, rec, m = runs(name)
    force = np.asarray(rec.force[:-1])
    assert len(force) == config.scenario.n_ticks
    assert np.all(np.isfinite(force))
    assert np.all(np.abs(force) <= config.controller.saturation)
    assert ctrl.n_saturated == 0 and ctrl.n_updates == len(force)
    for diag in rec.diagnostics:
        assert all(isinstance(v, float) and math.isfinite(v) for v in diag.values())
    assert len({tuple(d) for d in rec.diagnostics[1:]}) == 1   # the same channels per tick
    out = np.asarray(rec.outputs)
    err = out[:, dynamics.O_ZA] - np.asarray(rec.set_height)
    assert np.abs(err).max() < HEIGHT_BOUND
    assert m['height_error_max'] == pytest.approx(np.abs(err).max())
    assert m['success'] and not m['lost_contact'] and not m['jumped_over']
    assert 19e-6 < m['contact_time'] < 22e-6
    assert m['mean_velocity_ratio'] == pytest.approx(1.0, abs=0.1)


def _raw():
    return copy.deepcopy(read_parameters_file(default_config_path()))


@pytest.mark.parametrize('name, key, value, message', [
    ('smc', 'switching_gain', -1e-9, 'controller.smc.switching_gain: must be >= 0'),
    ('smc', 'boundary_layer', 0.0, 'controller.smc.boundary_layer: must be > 0'),
    ('smc', 'boundary_layer', -1e-5, 'controller.smc.boundary_layer: must be > 0'),
    ('smc', 'q1', [1.0, 1.0], "controller.smc.q1: has 2 entries; design 'reduced' needs 3"),
    ('smc', 'q1', [1.0, -1.0, 1.0], r'controller.smc.q1\[1\]: must be >= 0'),
    ('smc', 'q1', [1.0, 0.0, 1.0], 'controller.smc.q1: the e_z weight must be > 0'),
    ('smc', 'r1', 0.0, 'controller.smc.r1: must be > 0'),
    ('smc', 'relinearization_period', 0.0, 'controller.smc.relinearization_period'),
    ('smc', 'design', 'paper', "controller.smc.design: 'paper' is not one of reduced, full"),
    ('smc', 'equivalent_control', 'guess', 'controller.smc.equivalent_control'),
    ('smc', 'switching_gain', 'big', 'controller.smc.switching_gain: expected a number'),
    ('lqr', 'q', [1.0, 1.0, 1.0], 'controller.lqr.q: has 3 entries; needs 4'),
    ('lqr', 'r', -1.0, 'controller.lqr.r: must be > 0'),
    ('classical_smc', 'slope', 0.0, 'controller.classical_smc.slope: must be > 0'),
    ('classical_smc', 'switching_gain', -1.0, 'controller.classical_smc.switching_gain'),
    ('super_twisting', 'k1', -1e-7, 'controller.super_twisting.k1: must be > 0'),
    ('super_twisting', 'k2', 0.0, 'controller.super_twisting.k2: must be > 0'),
])
def test_bad_gains_are_rejected_naming_the_key(name, key, value, message):
    raw = _raw()
    raw['controller'][name][key] = value
    with pytest.raises(ParameterError, match=message):
        controller_config(raw['controller'])


def test_full_design_needs_six_weights():
    raw = _raw()
    raw['controller']['smc']['design'] = 'full'
    with pytest.raises(ParameterError, match="design 'full' needs 6, one per x1 = "
                       r'\[theta, y_p, e_z, theta_dot, y_p_dot, b_p\]'):
        controller_config(raw['controller'])


def test_unknown_gain_is_rejected():
    raw = _raw()
    raw['controller']['smc']['gain_M'] = 1.0
    with pytest.raises(ParameterError, match='unknown parameter controller.smc.gain_M'):
        controller_config(raw['controller'])


def test_chattering_counts_sign_changes_of_the_command_slope():
    period = 1e-6
    # 10 commands, 9 slopes alternating up/down: 8 sign changes in 10 us = 800 per ms.
    assert chattering([0, 1] * 5, period) == pytest.approx(800.0)
    assert chattering(np.linspace(0, 1, 10), period) == 0.0
    # Flat stretches are not a change of sign: up, flat, up.
    assert chattering([0, 1, 1, 2], period) == 0.0


def _synthetic_record(config, heights, separations, particle):
    """Return a RunRecord with the given apex heights, separations and y_p per tick."""
    rec = RunRecord()
    n = len(heights)
    for k in range(n):
        out = np.zeros(len(dynamics.OUTPUT_NAMES))
        out[dynamics.O_ZA], out[dynamics.O_H] = heights[k], separations[k]
        state = np.zeros(dynamics.N_STATES)
        state[dynamics.YP] = particle[k]
        rec.t.append(k * 1e-6)
        rec.state.append(state)
        rec.stage_position.append(k * 1e-6 * 5e-5)
        rec.outputs.append(out)
        rec.set_height.append(7.68e-8)
        rec.force.append(1e-10 * (-1) ** k if k < n - 1 else math.nan)
        rec.stage_velocity.append(5e-5 if k < n - 1 else math.nan)
    return rec


@pytest.mark.parametrize('n', [0, 1])
def test_summary_metrics_of_a_run_without_a_period_names_the_problem(config, n):
    # A run that stopped before its first period (a peer never answered) has 0 or 1 ticks.
    rec = _synthetic_record(config, [7.68e-8] * n, [1e-9] * n, [0.0] * n)
    with pytest.raises(ValueError, match=f'the run has {n} complete ticks'):
        summary_metrics(rec, config)


def test_summary_metrics_of_a_synthetic_record(config):
    n = 21
    err = np.zeros(n)
    err[3], err[4] = -4e-12, 3e-12
    seps = np.where(np.arange(n) >= 5, -1e-10, 1e-9)
    # The particle follows the stage at half its speed from contact on.
    particle = np.where(np.arange(n) >= 5, (np.arange(n) - 5) * 1e-6 * 2.5e-5, 0.0)
    rec = _synthetic_record(config, 7.68e-8 + err, seps, particle)
    m = summary_metrics(rec, config)
    assert m['height_error_rms'] == pytest.approx(math.sqrt(25e-24 / n))
    assert m['height_error_max'] == pytest.approx(4e-12)
    assert m['height_undershoot_max'] == pytest.approx(4e-12)
    assert m['force_peak'] == pytest.approx(1e-10) and m['force_rms'] == pytest.approx(1e-10)
    assert m['contact_time'] == pytest.approx(5e-6)
    assert m['mean_velocity_ratio'] == pytest.approx(0.5)
    assert m['particle_travel'] == pytest.approx(particle[-1])
    assert m['success'] and not m['lost_contact']
    # Contact lost for one tick after it was made.
    seps[12] = 5e-10
    m = summary_metrics(_synthetic_record(config, 7.68e-8 + err, seps, particle), config)
    assert m['lost_contact'] and not m['success']


def test_compare_prints_one_row_per_controller(capsys):
    assert compare.main(['--controllers', 'pid,smc']) == 0
    out = capsys.readouterr().out
    lines = out.strip().splitlines()
    assert lines[1].split()[:3] == ['controller', 'e_rms[pm]', 'e_max[pm]']
    rows = {line.split()[0]: line.split() for line in lines[2:]}
    assert set(rows) == {'pid', 'smc'}
    assert rows['smc'][-1] == 'yes' and rows['pid'][-1] == 'yes'
    assert float(rows['smc'][1]) < float(rows['pid'][1])   # SMC beats PID on RMS error


def test_compare_rejects_an_unknown_controller(capsys):
    assert compare.main(['--controllers', 'pid,bang_bang']) == 1
    err = capsys.readouterr().err
    assert err.startswith("error: unknown controller 'bang_bang'; available: ")
    assert 'Traceback' not in err


def test_compare_reports_a_missing_gain_group(tmp_path, capsys):
    raw = _raw()
    del raw['controller']['lqr']
    path = tmp_path / 'params.yaml'
    path.write_text(yaml.safe_dump({'/**': {'ros__parameters': raw}}))
    before = path.read_text()
    assert compare.main(['--config', str(path)]) == 1
    assert 'error: no gain group controller.lqr' in capsys.readouterr().err
    assert path.read_text() == before
    assert from_parameters(raw).controller.name == raw['controller']['name']  # still valid


def test_model_mismatch_gives_the_controller_its_own_model(config):
    """controller.model overrides reach the controller's model only, and change the run."""
    raw = _raw()
    raw['controller']['model'] = {'cantilever': {'tip_mass': 3.6e-10},
                                  'interaction': {'hamaker_tp': 2.688e-19}}
    mismatched = from_parameters(raw)
    assert mismatched.plant == config.plant  # the plant is untouched
    ctrl = create(mismatched.controller, mismatched.raw['plant'],
                  mismatched.scenario.control_period)
    assert ctrl.model.cantilever.tip_mass == 3.6e-10
    assert ctrl.model.interaction.hamaker_tp == 2.688e-19
    assert ctrl.derived.mass_z == pytest.approx(3.6e-10 + ctrl.derived.m_c)
    rec = run_embedded(mismatched, ctrl)
    matched = run_embedded(config)
    assert not np.array_equal(np.asarray(rec.force[:-1]), np.asarray(matched.force[:-1]))
    m = summary_metrics(rec, mismatched)
    assert m['success'] and m['height_error_max'] < HEIGHT_BOUND


@pytest.mark.parametrize('override, message', [
    ({'cantilever': {'tip_mas': 1e-10}}, 'unknown parameter controller.model.cantilever.tip_mas'),
    ({'tip': {'radius': -1e-9}}, 'controller.model.tip.radius: must be > 0'),
])
def test_bad_model_override_is_rejected(override, message):
    raw = _raw()
    raw['controller']['model'] = override
    with pytest.raises(ParameterError, match=message.replace('.', r'\.')):
        from_parameters(raw)


@pytest.mark.parametrize('field, value', [
    ('state', np.array([0.0, 0.0, math.nan, 0.0, 0.0, 0.0, 0.0])),
    ('state', np.array([0.0, 0.0, 0.0, -math.inf, 0.0, 0.0, 0.0])),
    ('state', np.zeros(6)),
    ('state', np.zeros((7, 1))),
    ('t', math.nan),
    ('stage_position', math.inf),
    ('stage_velocity', -math.inf),
    ('set_height', math.nan),
])
def test_update_rejects_a_non_finite_or_malformed_observation(config, field, value):
    good = {'t': 1e-6, 'state': np.zeros(dynamics.N_STATES), 'stage_position': 0.0,
            'stage_velocity': 0.0, 'set_height': 7.68e-8}
    for name in BUILTIN:
        ctrl = create(config.controller, config.raw['plant'], config.scenario.control_period,
                      name)
        with pytest.raises(ControllerError, match='non-finite or malformed observation'):
            ctrl.update(Observation(**dict(good, **{field: value})))
        assert ctrl.n_updates == 0 and ctrl.last_t is None


def test_observe_builds_the_observation_the_dataclass_builds():
    state = np.arange(float(dynamics.N_STATES))
    fast = observe(1e-6, state, 2e-9, 3e-6, 7.68e-8)
    slow = Observation(t=1e-6, state=state, stage_position=2e-9, stage_velocity=3e-6,
                       set_height=7.68e-8)
    assert type(fast) is Observation and fast.state is state
    assert list(vars(fast)) == list(vars(slow))
    assert all(vars(fast)[k] == vars(slow)[k] for k in vars(slow) if k != 'state')
    with pytest.raises(dataclasses.FrozenInstanceError):
        fast.t = 2e-6


def test_update_accepts_a_finite_observation_once_per_tick(config):
    obs = Observation(t=1e-6, state=np.zeros(dynamics.N_STATES), stage_position=0.0,
                      stage_velocity=0.0, set_height=7.68e-8)
    for name in BUILTIN:
        ctrl = create(config.controller, config.raw['plant'], config.scenario.control_period,
                      name)
        assert math.isfinite(ctrl.update(obs)) and ctrl.n_updates == 1
        with pytest.raises(ControllerError, match='does not advance'):
            ctrl.update(obs)


@pytest.mark.parametrize('name', ['pid', 'smc'])
def test_summary_effort_is_the_total_variation_of_the_commands(name, config, runs):
    ctrl, rec, m = runs(name)
    u = np.asarray(rec.force[:-1], dtype=float)
    t = np.asarray(rec.t[:-1], dtype=float)
    period = config.scenario.control_period
    du = np.diff(u, prepend=u[:1])   # du_0 = 0: the run starts from its first command
    assert m['u_tv_per_ms'] == pytest.approx(np.abs(du).sum() / (len(u) * period * 1e3))
    assert m['du_rms'] == pytest.approx(np.sqrt(np.mean(du ** 2)))
    after = t >= m['contact_time']
    assert 0 < after.sum() < len(u)
    assert m['u_tv_per_ms_contact'] == pytest.approx(
        np.abs(du[after]).sum() / (after.sum() * period * 1e3))
    assert m['u_tv_per_ms_approach'] == pytest.approx(
        np.abs(du[~after]).sum() / ((~after).sum() * period * 1e3))


def test_saturate_clips_to_the_limit_keeping_the_sign():
    assert saturate(0.5e-7, 1e-7) == 0.5e-7 and saturate(-1e-7, 1e-7) == -1e-7
    assert saturate(3e-7, 1e-7) == 1e-7 and saturate(-3e-7, 1e-7) == -1e-7
    assert math.copysign(1.0, saturate(-0.0, 1e-7)) == -1.0


@pytest.mark.parametrize('b_s', [2.5, -2.5])
def test_the_boundary_layer_switch_is_linear_inside_and_a_relay_outside(b_s):
    phi, m = 1e-5, 2e-9
    sign_b = math.copysign(1.0, b_s)
    for s in np.linspace(-phi, phi, 11):
        assert boundary_layer_switch(s, phi, m, b_s) == pytest.approx(-m * s / phi * sign_b)
    for s in (1.5 * phi, 1e3 * phi, -2 * phi):
        assert boundary_layer_switch(s, phi, m, b_s) == -m * math.copysign(1.0, s) * sign_b
    # s s_dot < 0 outside the layer: the term opposes s through b_s.
    assert boundary_layer_switch(2 * phi, phi, m, b_s) * b_s < 0


def test_a_redesign_falls_due_every_period_on_nanosecond_tick_times():
    """t_k = k T from integer ns (what the nodes stamp): every 10th tick, none slipping."""
    period, every = 1e-6, 10
    times = [k * 1000 * 1e-9 for k in range(2000)]
    # Differences of such times fall short of 10 T by an ulp: the slack is needed.
    assert any(times[k + every] - times[k] < every * period for k in range(len(times) - every))
    last, due = None, []
    for k, t in enumerate(times):
        if redesign_due(t, last, every * period):
            last = t
            due.append(k)
    assert due == list(range(0, len(times), every))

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
Shipped scenarios and the sub-step policy of the ``workcell`` group.

Each overlay in ``config/scenarios/`` merges over the default, validates, and pushes the
stated length at the stated speed after an approach across the snap-in; the policy
(``substeps``, ``substep_auto_ticks``, ``substep_windows``) keeps exactly the periods it
says, and bad windows are rejected naming the key.
"""
import copy
import dataclasses
import math

import pytest

from afm_ros.config import (
    available_scenarios,
    default_config_path,
    from_parameters,
    load_config,
    read_parameters_file,
    scenario_path,
)
from afm_ros.params import ParameterError

#: name: (push length [m], push velocity [m/s])
SHIPPED = {'paper_0p5um_s': (20e-9, 0.5e-6), 'push_100nm_1um_s': (100e-9, 1e-6),
           'push_1um_10um_s': (1e-6, 10e-6)}


def test_the_shipped_scenarios_are_listed():
    assert available_scenarios() == sorted(SHIPPED)
    with pytest.raises(ParameterError, match=r"unknown scenario 'nope' \(available: "
                                             r'paper_0p5um_s, push_100nm_1um_s'):
        scenario_path('nope')


@pytest.mark.parametrize('name', sorted(SHIPPED))
def test_each_scenario_pushes_the_stated_length_at_the_stated_speed(name):
    config = load_config(scenario=name)
    sc = config.scenario
    length, velocity = SHIPPED[name]
    assert sc.segment_names == ('approach', 'push')
    assert sc.segment_velocities == (velocity, velocity)
    assert sc.segment_durations[1] * velocity == pytest.approx(length, rel=1e-12)
    assert sc.ticks_per_segment[1] == round(length / velocity / sc.control_period)
    # From the 2 nm gap across the snap-in (near h ~ 1 nm): 2-3 nm of approach.
    approach = sc.segment_durations[0] * velocity
    assert config.plant.geometry.initial_gap == 2e-9
    assert 2e-9 <= approach <= 3e-9 + 1e-21
    # Long: steps kept in windows only, the whole approach (snap-in) and the end.
    assert sc.n_ticks > config.workcell.substep_auto_ticks
    n_approach = sc.ticks_per_segment[0]
    kept = [k for k in range(sc.n_ticks) if config.workcell.keeps_substeps(k, sc)]
    assert kept[:n_approach] == list(range(n_approach))
    assert kept[-1] == sc.n_ticks - 1 and len(kept) < sc.n_ticks / 5
    # The overlay is what a second --params-file gives: only scenario and workcell keys.
    overlay = read_parameters_file(scenario_path(name))
    assert set(overlay) == {'scenario', 'workcell'}
    assert config.plant == load_config().plant


def test_installed_scenarios_are_found_on_the_ament_prefix(tmp_path, monkeypatch):
    folder = tmp_path / 'share' / 'afm_ros' / 'config' / 'scenarios'
    folder.mkdir(parents=True)
    (folder / 'only_installed.yaml').write_text('/**:\n  ros__parameters: {}\n')
    monkeypatch.setenv('AMENT_PREFIX_PATH', str(tmp_path))
    assert scenario_path('only_installed') == folder / 'only_installed.yaml'
    assert load_config(scenario='only_installed').scenario == load_config().scenario


def _workcell(**changes):
    raw = read_parameters_file(default_config_path())
    raw = copy.deepcopy(raw)
    raw['workcell'].update(changes)
    return from_parameters(raw)


def _kept(config):
    sc = config.scenario
    return [k for k in range(sc.n_ticks) if config.workcell.keeps_substeps(k, sc)]


def test_policy_modes():
    default = load_config()
    assert default.workcell.substeps == 'auto' and default.scenario.n_ticks == 60
    assert _kept(default) == list(range(60))              # auto, short: all
    # auto, long: the default window [0, 100 us] covers the whole 60 us run.
    assert _kept(_workcell(substep_auto_ticks=59)) == list(range(60))
    assert _kept(_workcell(substep_auto_ticks=59, substep_windows=[0.0, 10.0e-6])) == \
        list(range(10))
    assert _kept(_workcell(substeps='none')) == []
    assert _kept(_workcell(substeps='all', substep_windows=[0.0, 1.0e-6])) == list(range(60))
    # Windows: periods [k T, (k + 1) T] that overlap a window; negative from the end.
    w = _workcell(substeps='windows', substep_windows=[2.5e-6, 4.0e-6, -3.0e-6, 0.0])
    assert _kept(w) == [2, 3, 57, 58, 59]
    assert w.workcell.windows(w.scenario) == [(2.5e-6, 4.0e-6),
                                              (pytest.approx(57e-6), w.scenario.duration)]
    # An end <= 0 counts from the end too: the last 10 us but the final 5.
    assert _kept(_workcell(substeps='windows', substep_windows=[-10.0e-6, -5.0e-6])) == \
        list(range(50, 55))


@pytest.mark.parametrize('windows, match', [
    ([0.0, 1.0e-6, 2.0e-6], r': needs an even number of entries'),
    ([5.0e-6, 1.0e-6], r'\[0:2\]: start 5e-06 s must be before end 1e-06 s'),
    ([-1.0e-6, -2.0e-6], r'\[0:2\]: start -1e-06 s must be before end -2e-06 s'),
    ([0.0, 1.0e-6, 70.0e-6, 80.0e-6], r'\[2:4\]: \[7e-05, 8e-05\] s is empty on a 6e-05 s'),
    ([-70.0e-6, -65.0e-6], r'\[0:2\]: .* is empty'),
])
def test_bad_windows_are_rejected_naming_the_key(windows, match):
    with pytest.raises(ParameterError, match=r'^workcell\.substep_windows' + match):
        _workcell(substeps='windows', substep_windows=windows)


def test_bad_policy_values_are_rejected_naming_the_key():
    with pytest.raises(ParameterError, match=r'^workcell\.substeps: .*not one of all, '
                                             r'windows, none, auto'):
        _workcell(substeps='some')
    with pytest.raises(ParameterError, match=r'^workcell\.substep_auto_ticks: must be > 0'):
        _workcell(substep_auto_ticks=0)
    with pytest.raises(ParameterError, match=r'^workcell\.substep_windows: expected a '
                                             r'non-empty list'):
        _workcell(substep_windows=[])


def test_keeps_substeps_is_cheap_and_pure():
    config = load_config(scenario='push_100nm_1um_s')
    wc, sc = config.workcell, config.scenario
    assert dataclasses.is_dataclass(wc) and hash(wc) == hash(copy.deepcopy(wc))
    # Resolved once per scenario (cached); a call is a few range tests.
    assert wc._kept_periods(sc) is wc._kept_periods(sc)
    assert [wc.keeps_substeps(k, sc) for k in (0, 2999, 3000, 102799, 102800, 102999)] == \
        [True, True, False, False, True, True]
    assert not math.isnan(sc.duration)

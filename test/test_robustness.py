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
The robustness command (afm_ros.robustness) and the effort metrics (afm_ros.effort).

- Effort: the total variation and RMS of du of a sampled sinusoid against their analytic
  values (4 A f per unit time; A omega T / sqrt(2)), a hand-made step sequence split at a
  contact time.
- Cases: seeded (same seed, same plants; another seed, other plants), inside +-error, the
  one-at-a-time errors in the controller's model with the plant nominal, the Monte Carlo
  errors in the plant with the controller's model pinned to nominal.
- The command writes a CSV and a figure, and a second run gives the same CSV.
"""

import copy
import math

import numpy as np
import pytest

from afm_ros import robustness
from afm_ros.config import default_config_path, read_parameters_file
from afm_ros.effort import effort_from_chunks, effort_metrics, total_variation_per_ms


def test_effort_of_a_sampled_sinusoid_matches_the_analytic_values():
    amplitude, freq, period = 3e-9, 5e3, 1e-7     # 2000 samples per cycle, 10 cycles
    t = np.arange(20000) * period
    u = amplitude * np.sin(2 * math.pi * freq * t)
    m = effort_metrics(t, u, period)
    assert m['u_tv_per_ms'] == pytest.approx(4 * amplitude * freq / 1e3, rel=1e-4)
    step_rms = amplitude * 2 * math.pi * freq * period / math.sqrt(2)
    assert m['du_rms'] == pytest.approx(step_rms, rel=1e-3)
    assert m['u_tv_per_ms_contact'] == 0.0 and m['u_tv_per_ms_approach'] == m['u_tv_per_ms']


def test_effort_split_at_the_contact_time():
    period = 1e-6
    t = np.arange(6) * period
    u = np.array([0.0, 1.0, 0.0, 0.0, 2.0, -2.0]) * 1e-9     # du: 0, 1, -1, 0, 2, -4
    m = effort_metrics(t, u, period, contact_time=2.5e-6)
    assert m['u_tv_per_ms_approach'] == pytest.approx(2e-9 / 3e-3)    # ticks 0-2
    assert m['u_tv_per_ms_contact'] == pytest.approx(6e-9 / 3e-3)     # ticks 3-5
    assert m['du_rms_contact'] == pytest.approx(math.sqrt(20 / 3) * 1e-9)
    assert m['u_tv_per_ms'] == pytest.approx(8e-9 / 6e-3)
    assert total_variation_per_ms(np.zeros(0), period) == 0.0
    with pytest.raises(ValueError):
        effort_metrics(t[:-1], u, period)


def test_effort_read_by_chunks_equals_the_whole_run():
    rng = np.random.default_rng(2)
    period = 1e-6
    t = np.arange(1000) * period
    u = rng.normal(size=1000) * 1e-9
    whole = effort_metrics(t, u, period, contact_time=400.5e-6)
    cuts = [0, 1, 7, 400, 401, 999, 1000]
    chunks = [(t[a:z], u[a:z]) for a, z in zip(cuts[:-1], cuts[1:])]
    parts = effort_from_chunks(chunks, period, contact_time=400.5e-6)
    assert parts.keys() == whole.keys()
    for key, value in whole.items():
        assert parts[key] == pytest.approx(value, rel=1e-12), key
    assert whole['u_tv_per_ms_approach'] != whole['u_tv_per_ms_contact']


def test_cases_are_seeded_and_bounded():
    a = robustness.cases(30, 13, 0.2)
    assert len(a) == 1 + 2 * len(robustness.UNCERTAIN) + 30
    assert a == robustness.cases(30, 13, 0.2)
    assert a[11:] != robustness.cases(30, 14, 0.2)[11:]
    mc = np.array([list(f.values()) for _, where, f in a if where == 'plant'])
    assert mc.shape == (30, 5) and mc.min() >= 0.8 and mc.max() <= 1.2
    assert mc.min() < 0.85 and mc.max() > 1.15       # the draws span the interval


def test_case_config_puts_the_error_where_asked():
    base = read_parameters_file(default_config_path())
    nominal = base['plant']['interaction']['hamaker_tp']
    model_err = robustness.case_config(base, 'lqr', 'model', {'H_tp': 1.2})
    assert model_err.plant.interaction.hamaker_tp == nominal
    believed = model_err.controller.model(model_err.raw['plant'])
    assert believed.interaction.hamaker_tp == pytest.approx(1.2 * nominal)
    plant_err = robustness.case_config(base, 'lqr', 'plant', {'H_tp': 0.9, 'F_c': 1.1})
    assert plant_err.plant.interaction.hamaker_tp == pytest.approx(0.9 * nominal)
    believed = plant_err.controller.model(plant_err.raw['plant'])
    assert believed.interaction.hamaker_tp == nominal
    assert believed.friction.coulomb_force == base['plant']['friction']['coulomb_force']
    assert plant_err.controller.name == 'lqr'
    assert base == read_parameters_file(default_config_path())    # not modified


def test_command_writes_a_reproducible_table_and_figure(tmp_path, capsys):
    args = ['--controllers', 'lqr', '--samples', '2', '--seed', '5']
    assert robustness.main(args + ['--out', str(tmp_path / 'a')]) == 0
    printed = capsys.readouterr().out
    assert '| lqr |' in printed and '100% (2)' in printed
    assert robustness.main(args + ['--out', str(tmp_path / 'b')]) == 0
    first = (tmp_path / 'a' / 'robustness.csv').read_text()
    assert first == (tmp_path / 'b' / 'robustness.csv').read_text()
    assert len(first.splitlines()) == 1 + 1 + 10 + 2
    assert (tmp_path / 'a' / 'robustness.png').stat().st_size > 10000


def test_model_error_moves_the_lqr_as_measured():
    # The LQR has no disturbance estimate: H_tp +20 % in its model costs it ~2x in e RMS
    # (2.75 -> 5.68 pm measured); the study must see a difference, not the nominal twice.
    base = copy.deepcopy(read_parameters_file(default_config_path()))
    nominal = robustness.run_case(robustness.case_config(base, 'lqr', 'model', {}))
    wrong = robustness.run_case(robustness.case_config(base, 'lqr', 'model', {'H_tp': 1.2}))
    assert wrong['height_error_rms'] > 1.5 * nominal['height_error_rms']


@pytest.mark.parametrize('names, message', [('pid,pidd', "unknown controller 'pidd'"),
                                            (',', 'no controller named')])
def test_bad_controller_names_are_refused_before_any_run(names, message, tmp_path, capsys,
                                                         monkeypatch):
    ran = []
    monkeypatch.setattr(robustness, 'study', lambda *a, **k: ran.append(a) or [])
    assert robustness.main(['--controllers', names, '--out', str(tmp_path)]) == 2
    assert message in capsys.readouterr().err
    assert ran == [] and not (tmp_path / 'robustness.csv').exists()

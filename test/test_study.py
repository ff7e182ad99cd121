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
Batch studies (afm_ros.study): study file, sampling, Dask engine, resume, results.

A tiny study (the default scenario cut to 5 us, PID and SMC, a sweep point x three
samples) run in this process is the reference: a LocalCluster of two workers gives the
same table bit for bit, also when one of its workers is killed mid-study; a study
interrupted on the cluster and resumed runs only what was missing and gives the same
table. Every test that starts a cluster checks that no worker process outlives it.
"""

import math
import os
from pathlib import Path
import re
import signal
import textwrap

import numpy as np
import psutil
import pytest
from scipy.stats import binomtest

from afm_ros.study import __main__ as cli
from afm_ros.study.engine import code_fingerprint, execute_run, failure_row, run_study
from afm_ros.study.paths import get_path, run_key
from afm_ros.study.results import read_table, table_rows, TIMING_COLUMNS, wilson_interval
from afm_ros.study.spec import load_study, StudyError

TINY = """\
name: tiny
base:
  overrides:
    scenario.segment_durations: [3.0e-6, 2.0e-6]
controllers: [pid, smc]
seed: 3
samples: 3
sweep:
  - path: scenario.segment_velocities[1]
    values: [1.0e-5, 5.0e-5]
uncertainty:
  plant:
    cantilever.tip_mass: {distribution: normal, sigma: 0.1}
  controller_model:
    interaction.hamaker_tp: {distribution: uniform, low: -0.2, high: 0.2}
"""


def write(folder: Path, text: str, name: str = 'study.yaml') -> Path:
    path = folder / name
    path.write_text(textwrap.dedent(text))
    return path


def same(a, b) -> bool:
    """Bit-for-bit equality of two cells (nan equals nan)."""
    if isinstance(a, float) and isinstance(b, float):
        return a == b or (math.isnan(a) and math.isnan(b))
    return a == b and type(a) is type(b)


def assert_same_table(a: list, b: list) -> None:
    assert len(a) == len(b)
    for ra, rb in zip(a, b):
        assert list(ra) == list(rb)
        diff = {k: (ra[k], rb[k]) for k in ra if k not in TIMING_COLUMNS and
                not same(ra[k], rb[k])}
        assert not diff, f'run {ra["run"]}: {diff}'


def table_of(study, outcome) -> list:
    return table_rows(study, outcome.rows)


def worker_processes() -> list:
    """
    Return the live child processes of this test process but the resource tracker.

    LocalCluster workers are spawned children; multiprocessing's resource tracker is a
    helper started with the first of them that lives as long as this process.
    """
    me = psutil.Process()
    return [p for p in me.children(recursive=True) if p.is_running() and
            p.status() != psutil.STATUS_ZOMBIE and
            'multiprocessing.resource_tracker' not in ' '.join(p.cmdline())]


@pytest.fixture(scope='module')
def tiny(tmp_path_factory):
    """Return (study, in-process table) of the tiny study."""
    folder = tmp_path_factory.mktemp('tiny')
    study = load_study(write(folder, TINY))
    outcome = run_study(study, folder / 'out', workers=0, progress=False)
    assert outcome.n_run == len(study.runs) == 12 and outcome.n_failed == 0
    return study, table_of(study, outcome)


def test_wilson_interval_matches_scipy():
    for k, n in ((0, 30), (1, 30), (15, 30), (29, 30), (30, 30), (3, 7), (1, 1)):
        ci = binomtest(k, n).proportion_ci(confidence_level=0.95, method='wilson')
        assert wilson_interval(k, n) == pytest.approx((ci.low, ci.high), abs=1e-12)
    assert wilson_interval(0, 30)[0] == 0.0 and wilson_interval(30, 30)[1] == 1.0


def test_samples_drawn_from_the_seed_and_shared_across_runs(tiny):
    study, _ = tiny
    nominal = study.base
    m0 = get_path(nominal, 'plant.cantilever.tip_mass')
    a0 = get_path(nominal, 'plant.interaction.hamaker_tp')
    for run in study.runs:
        # Entries in file order from default_rng([seed, sample]): plant, then the model.
        rng = np.random.default_rng([3, run.sample])
        mass = m0 * (1.0 + 0.1 * rng.standard_normal())
        hamaker = a0 * (1.0 + rng.uniform(-0.2, 0.2))
        assert get_path(run.raw, 'plant.cantilever.tip_mass') == mass
        # The controller keeps the nominal plant; its own model entry deviates from it.
        assert run.raw['controller']['model'] == {'cantilever': {'tip_mass': m0},
                                                  'interaction': {'hamaker_tp': hamaker}}
        assert get_path(run.raw, 'plant.interaction.hamaker_tp') == a0
        assert run.raw['controller']['name'] == run.controller
        velocities = run.raw['scenario']['segment_velocities']
        assert velocities == [5.0e-5, run.swept['scenario.segment_velocities[1]']]
        assert run.key == run_key(run.raw, run.controller)
    assert len({r.key for r in study.runs}) == len(study.runs)
    assert [r.index for r in study.runs] == list(range(12))


def test_swept_and_uncertain_parameter_keeps_both_columns(tmp_path):
    path = write(tmp_path, """\
        controllers: [pid]
        samples: 2
        sweep: [{path: plant.cantilever.tip_mass, values: [2.0e-10, 4.0e-10]}]
        uncertainty:
          plant: {cantilever.tip_mass: {distribution: uniform, low: -1.0e-11, high: 1.0e-11,
                                        relative: false}}
        """)
    study = load_study(path)
    rows = table_rows(study, [failure_row(None)] * len(study.runs))
    for run, row in zip(study.runs, rows):
        nominal = row['plant.cantilever.tip_mass (nominal)']
        assert nominal == [2.0e-10, 4.0e-10][run.point]
        d = np.random.default_rng([0, run.sample]).uniform(-1.0e-11, 1.0e-11)
        assert row['plant.cantilever.tip_mass'] == nominal + d
        assert run.raw['controller']['model'] == {'cantilever': {'tip_mass': nominal}}


@pytest.mark.parametrize('body, message', [
    ('sweep: [{path: plant.friction.static_farce, values: [1.0e-9]}]',
     "sweep[0]: unknown parameter path 'plant.friction.static_farce'"),
    ('uncertainty: {plant: {tip.radious: {distribution: normal, sigma: 0.1}}}',
     'uncertainty.plant.tip.radious: unknown parameter path'),
    ('uncertainty: {plant: {tip.radius: {distribution: gauss, sigma: 0.1}}}',
     "uncertainty.plant.tip.radius: unknown distribution 'gauss'"),
    ('uncertainty: {controller_model: {tip.radius: {distribution: uniform, low: 0.1, '
     'high: -0.1}}}', 'uncertainty.controller_model.tip.radius: low 0.1 must be below'),
    ('uncertainty: {plant: {tip.radius: {distribution: normal, low: 0.1}}}',
     'uncertainty.plant.tip.radius: normal takes sigma'),
    # N(0, 1) relative deviations: some of 20 samples give a negative tip mass.
    ('samples: 20\nuncertainty: {plant: {cantilever.tip_mass: {distribution: normal, '
     'sigma: 1.0}}}', 'entry plant.cantilever.tip_mass: run '),
    ('controllers: [pid, pidd]', "controllers: unknown controller 'pidd'"),
    ('sweep: [{path: plant.tip.radius, start: 1.0e-8, stop: 3.0e-8}]',
     'sweep[0] (plant.tip.radius): give "values", or "start", "stop", "num"'),
    ('sweeps: []', "unknown key 'sweeps'"),
])
def test_bad_study_file_names_the_entry_and_starts_nothing(tmp_path, monkeypatch, capsys,
                                                           body, message):
    path = write(tmp_path, f'name: bad\ncontrollers: [pid]\n{body}\n')
    with pytest.raises(StudyError, match=re.escape(message)):
        load_study(path)

    def never(*args, **kwargs):
        raise AssertionError('a run started')

    monkeypatch.setattr(cli, 'run_study', never)
    assert cli.main([str(path), '--out', str(tmp_path / 'out'), '--workers', '0']) == 2
    assert message.split(':')[0] in capsys.readouterr().err
    assert not (tmp_path / 'out').exists()


def test_failed_run_is_a_row_and_the_command_writes_everything(tmp_path, capsys):
    # One integrator step per period cannot cross a period: an IntegrationError row.
    path = write(tmp_path, """\
        name: fails
        base: {overrides: {scenario.segment_durations: [2.0e-6, 1.0e-6]}}
        controllers: [pid]
        sweep: [{path: plant.integrator.max_steps, values: [1, 200000]}]
        """)
    out = tmp_path / 'out'
    assert cli.main([str(path), '--out', str(out), '--workers', '0', '--quiet']) == 1
    rows = read_table(out / 'fails' / 'table.parquet')
    assert [r['plant.integrator.max_steps'] for r in rows] == [1, 200000]
    assert rows[0]['error'].startswith('IntegrationError: ')
    assert rows[0]['height_error_rms'] is None and rows[1]['error'] == ''
    direct = execute_run(load_study(path).runs[1].raw, 'pid')
    assert rows[1]['height_error_rms'] == direct['height_error_rms']
    summary = read_table(out / 'fails' / 'summary_controller.parquet')
    assert (summary[0]['n'], summary[0]['failed']) == (2, 1)
    for name in ('table.csv', 'summary_point.csv', 'figures/sweep_plant.integrator.'
                 'max_steps.png'):
        assert (out / 'fails' / name).stat().st_size > 0
    assert 'study fails: 2 runs (2 run now, 0 reused), 1 failed' in capsys.readouterr().out
    assert {r['code'] for r in rows} == {code_fingerprint()}
    # A stored run computed by other code is reused, and said so.
    stored = out / 'fails' / 'runs' / f'{rows[1]["key"]}.json'
    stored.write_text(stored.read_text().replace(code_fingerprint(), 'other'))
    assert cli.main([str(path), '--out', str(out), '--workers', '0', '--quiet']) == 1
    captured = capsys.readouterr()
    assert '1 reused runs were computed by other afm_ros code' in captured.err
    assert '(0 run now, 2 reused)' in captured.out


@pytest.mark.slow
def test_local_cluster_equals_in_process(tiny, tmp_path):
    study, reference = tiny
    workers = set()

    def note(client):
        workers.update(client.run(os.getpid).values())

    outcome = run_study(study, tmp_path, workers=2, progress=False, on_client=note)
    assert len(workers) == 2
    assert_same_table(table_of(study, outcome), reference)
    assert not worker_processes()


@pytest.mark.slow
def test_killed_worker_still_yields_every_row(tmp_path):
    # Runs of 20 periods (~50 ms), so the killed worker is in the middle of one.
    path = write(tmp_path, TINY.replace('[3.0e-6, 2.0e-6]', '[10.0e-6, 10.0e-6]'))
    study = load_study(path)
    reference = table_of(study, run_study(study, tmp_path / 'ref', workers=0,
                                          progress=False))
    state: dict = {}

    def note(client):
        state.update(client=client, pids=client.run(os.getpid))

    def kill_one(run, row):
        if 'killed' in state:
            return
        busy = {addr: keys for addr, keys in state['client'].processing().items() if keys}
        assert busy, 'no worker is running a task: nothing to kill mid-study'
        addr, keys = sorted(busy.items())[0]
        os.kill(state['pids'][addr], signal.SIGKILL)
        state.update(killed=state['pids'][addr], lost=set(keys))

    outcome = run_study(study, tmp_path / 'dask', workers=2, progress=False, on_client=note,
                        on_result=kill_one)
    assert state['lost'] <= {f'afm-run-{r.key}' for r in study.runs}
    assert not psutil.pid_exists(state['killed']) or \
        psutil.Process(state['killed']).status() == psutil.STATUS_ZOMBIE
    # Every run, the killed worker's too, finished elsewhere: the same table.
    assert outcome.n_failed == 0 and outcome.n_run == 12
    assert_same_table(table_of(study, outcome), reference)
    assert not worker_processes()


@pytest.mark.slow
def test_interrupted_then_resumed_runs_only_what_was_missing(tiny, tmp_path):
    study, reference = tiny
    seen = []

    def interrupt(run, row):
        seen.append(run.index)
        if len(seen) == 5:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        run_study(study, tmp_path, workers=2, progress=False, on_result=interrupt)
    assert not worker_processes()
    stored = {p.stem for p in (tmp_path / 'runs').glob('*.json')}
    assert stored == {study.runs[i].key for i in seen}

    ran = []

    def counted(raw, controller):
        ran.append(run_key(raw, controller))
        return execute_run(raw, controller)

    outcome = run_study(study, tmp_path, workers=0, progress=False, task=counted)
    assert sorted(ran) == sorted(r.key for r in study.runs if r.key not in stored)
    assert (outcome.n_reused, outcome.n_run) == (5, 7)
    assert_same_table(table_of(study, outcome), reference)
    ran.clear()
    again = run_study(study, tmp_path, workers=0, progress=False, task=counted)
    assert ran == [] and again.n_reused == 12
    fresh = run_study(study, tmp_path, workers=0, progress=False, task=counted, fresh=True)
    assert len(ran) == 12 and fresh.n_run == 12
    assert_same_table(table_of(study, fresh), reference)

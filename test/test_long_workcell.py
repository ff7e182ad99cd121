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
The workcell at a realistic length: every tick recorded, sub-period detail by policy, flat memory.

Two launcher runs (real processes, recording) of one slow push with the PID controller,
one a quarter of the other's length. The bag must hold every tick's lockstep messages,
``/plant/substeps`` exactly for the periods ``workcell.keeps_substeps`` keeps (each table
ending on the state published for that tick), and the plant's and the recorder's peak
resident memory during the run (VmHWM, reset when the node is ready and printed at exit)
must not grow with the run's length.
"""
from pathlib import Path
import re
import subprocess

import numpy as np
import pytest
from rosutil import executable, REPO_ROOT, ros_test_env, running
import yaml

from afm_ros.config import from_parameters, read_parameters_file, WorkcellConfig
from afm_ros.statuslines import status_lines

pytestmark = [pytest.mark.ros, pytest.mark.slow, pytest.mark.timeout(600)]

#: Periods (1 us each) of the long run; the short run has a quarter of them. The stream
#: topics' KEEP_LAST histories (afm_ros.topics.QOS: 1000 messages) are full in both runs,
#: so that what they hold is the same at both lengths.
N_LONG = 12000
N_SHORT = N_LONG // 4
#: Approach at the paper's 50 um/s into contact (20 us), then a slow push (0.5 um/s):
#: few slips, so the run costs mostly the lockstep, not the integrator.
APPROACH = (20.0e-6, 5.0e-5)
PUSH_VELOCITY = 5.0e-7
#: Sub-period windows [s]: the start of contact, one window in the push, the last 50 us.
WINDOWS = [0.0, 30.0e-6, 1.0e-3, 1.05e-3, -50.0e-6, 0.0]
#: Allowed growth of a process's peak resident memory (VmHWM) from the short run to the
#: long one, which has 9000 more periods. What legitimately varies is bounded, not
#: per-period: the DDS histories (KEEP_LAST, up to 1000 samples per topic, fuller when a
#: starved recorder lags) and allocator noise. Measured with this config, 3000 vs 12000
#: periods (2 pairs): plant +0.13/+0.22 MB, recorder +0.12/+0.21 MB; before the peak was
#: reset at ready, the recorder's varied by up to 2.6 MB (1500 vs 6000). A plant keeping
#: each period's PeriodResult (~1.1 kB) grew 4.9 MB over 4500 periods. 4 MB flags anything
#: that keeps >= ~0.45 kB per period; smaller leaks are below this test's resolution.
MAX_GROWTH_KB = 4 * 1024


def _config(n_ticks: int) -> dict:
    raw = read_parameters_file(REPO_ROOT / 'config' / 'default.yaml')
    raw['controller']['name'] = 'pid'
    push = n_ticks * 1.0e-6 - APPROACH[0]
    raw['scenario'].update(segment_names=['approach', 'push'],
                           segment_durations=[APPROACH[0], push],
                           segment_velocities=[APPROACH[1], PUSH_VELOCITY],
                           segment_set_heights=[7.68e-8, 7.68e-8])
    raw['workcell'].update(substeps='windows', substep_windows=WINDOWS)
    return raw


def _launch(out: Path, domain: int, n_ticks: int) -> tuple[Path, str, WorkcellConfig]:
    """Run the workcell on the test config; return the bag, the launcher's output, config."""
    raw = _config(n_ticks)
    config = from_parameters(raw)
    assert config.scenario.n_ticks == n_ticks
    name = f'run{n_ticks}'
    params = out / f'{name}.yaml'
    params.write_text(yaml.safe_dump({'/**': {'ros__parameters': raw}}))
    with open(out / f'{name}.out', 'w+') as log:
        # running(): the launcher gets SIGINT on any failure and stops its nodes itself.
        with running([executable('workcell'), '--params', params, '--bag-dir', out,
                      '--name', name, '--quiet', '--no-report'], ros_test_env(domain),
                     cwd=REPO_ROOT, stdout=log, stderr=subprocess.STDOUT,
                     stop_timeout=60.0) as proc:
            rc = proc.wait(timeout=400)
        log.seek(0)
        text = log.read()
    assert rc == 0, text
    return out / name, text, config


@pytest.fixture(scope='module')
def runs(tmp_path_factory):
    out = tmp_path_factory.mktemp('long')
    return {n: _launch(out, domain, n) for n, domain in ((N_SHORT, 91), (N_LONG, 92))}


def _stamps(bag: Path) -> dict[str, list[int]]:
    from afm_ros.bag.decode import decode
    from afm_ros.messages import stamp_ns
    stamps: dict[str, list[int]] = {}
    for topic, msg, _ in decode(bag, tuple(t for t in _LOCKSTEP + _STREAMS)):
        stamps.setdefault(topic, []).append(stamp_ns(msg.header.stamp))
    return stamps


_LOCKSTEP = ('/tip_state', '/particle_state', '/piezo_force', '/stage_velocity',
             '/height_setpoint')
_STREAMS = ('/interaction', '/particle_pose')


def _memory(log: Path) -> tuple[int, int]:
    """(VmHWM at exit, VmRSS when ready) in kB, from a node's log."""
    text = log.read_text()
    exit_hwm = re.findall(r'exit memory VmHWM=(\d+)', text)
    ready_rss = re.findall(r'ready memory VmHWM=\d+ VmRSS=(\d+)', text)
    assert len(exit_hwm) == 1 and len(ready_rss) == 1, text[-2000:]
    return int(exit_hwm[0]), int(ready_rss[0])


@pytest.mark.parametrize('n', [N_SHORT, N_LONG])
def test_every_tick_in_the_bag(runs, n):
    bag, _, config = runs[n]
    sc = config.scenario
    ticks = [sc.tick_time_ns(k) for k in range(n + 1)]
    stamps = _stamps(bag)
    # The plant's ticks and stream topics: t_0 .. t_N, each once.
    for topic in ('/tip_state', '/particle_state') + _STREAMS:
        assert sorted(stamps[topic]) == ticks, topic
    # The peers answer every tick they see; the answer to t_N may come after the plant
    # stopped waiting (the launcher stops the run once the plant is done).
    for topic in ('/piezo_force', '/stage_velocity', '/height_setpoint'):
        got = sorted(stamps[topic])
        assert got[:n] == ticks[:n] and len(got) in (n, n + 1), (topic, len(got))


@pytest.mark.parametrize('n', [N_SHORT, N_LONG])
def test_substeps_only_for_the_kept_periods(runs, n):
    from afm_ros.bag.decode import decode
    from afm_ros.messages import stamp_ns, state_from_msgs, substeps_rows
    bag, _, config = runs[n]
    sc = config.scenario
    kept = [k for k in range(n) if config.workcell.keeps_substeps(k, sc)]
    # The policy keeps the windows' periods and nothing else: a few dozen, not all.
    assert 0 < len(kept) < n // 10, len(kept)
    by_tick: dict[str, dict[int, object]] = {'/tip_state': {}, '/particle_state': {}}
    tables: dict[int, np.ndarray] = {}
    for topic, msg, _ in decode(bag, ('/plant/substeps', '/tip_state', '/particle_state')):
        t_ns = stamp_ns(msg.header.stamp)
        if topic == '/plant/substeps':
            assert t_ns not in tables, t_ns
            tables[t_ns] = substeps_rows(msg)
        else:
            by_tick[topic][t_ns] = msg
    assert sorted(tables) == [sc.tick_time_ns(k + 1) for k in kept]
    for k in kept:
        t0, t1 = sc.tick_time_ns(k), sc.tick_time_ns(k + 1)
        rows = tables[t1]
        assert len(rows) >= 1
        # Every step of [t_k, t_k+1] in order, the last one at t_k+1 (the plant's time is
        # a float sum of k + 1 periods: half an ulp of rounding per addition) ...
        tol = (k + 1) * np.spacing(t1 * 1e-9)
        assert np.all(np.diff(rows[:, 0]) > 0) and rows[0, 0] > t0 * 1e-9 - tol
        assert abs(rows[-1, 0] - t1 * 1e-9) <= tol, (k, rows[-1, 0], t1)
        # ... where the state is the one published for that tick.
        x, _, _ = state_from_msgs(by_tick['/tip_state'][t1], by_tick['/particle_state'][t1])
        np.testing.assert_array_equal(rows[-1, 1:], x)


def test_the_recorders_long_bag_reads_the_same_by_columns(runs):
    """The column reader takes the recorder's 12 000-tick bag and equals the message reader."""
    from bagcheck import same_both_ways
    bag, _, config = runs[N_LONG]
    rec = same_both_ways(bag)
    assert len(rec.t) == N_LONG + 1
    assert rec.substeps.n_kept == sum(config.workcell.keeps_substeps(k, config.scenario)
                                      for k in range(N_LONG))


def test_memory_does_not_grow_with_run_length(runs):
    grown = {}
    for node in ('plant_node', 'recorder_node'):
        (short_hwm, short_ready), (long_hwm, long_ready) = (
            _memory(runs[n][0].parent / f'run{n}.logs' / f'{node}.log')
            for n in (N_SHORT, N_LONG))
        grown[node] = long_hwm - short_hwm
        print(f'{node}: VmHWM {short_hwm} kB ({N_SHORT} periods), {long_hwm} kB '
              f'({N_LONG}); VmRSS when ready {short_ready} / {long_ready} kB')
    assert all(g < MAX_GROWTH_KB for g in grown.values()), grown


def test_plant_counts_match_the_policy(runs):
    bag, _, config = runs[N_LONG]
    log = (bag.parent / f'run{N_LONG}.logs' / 'plant_node.log').read_text()
    published = dict(item.split('=') for item in
                     status_lines(log, 'published ', 'plant_node')[0].split()[1:])
    kept = sum(config.workcell.keeps_substeps(k, config.scenario) for k in range(N_LONG))
    assert int(published['/plant/substeps']) == kept
    assert int(published['/interaction']) == int(published['/tip_state']) == N_LONG + 1

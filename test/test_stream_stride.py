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
``workcell.stream_stride``: /particle_pose and /interaction every n-th tick (issue 12.2).

Real launcher runs, separate processes and ``--compose``, of a 305-period push at stride
10, checked against the embedded run of the same configuration: the stream topics hold
exactly ticks 0, 10, ..., 300 and the last, with the embedded run's values there and, on
/interaction, the extremes over every embedded period since the previous published tick
(computed here with numpy from the embedded record); the lockstep topics hold every tick.
The bag reader computes the outputs of the ticks between (afm_ros.bag.record): the record
of the strided bag has the /interaction outputs of a stride-1 run of the same scenario at
every tick, bit for bit, and its summary and report are that run's.
"""
import json
from pathlib import Path
import subprocess

import numpy as np
import pytest
from rosutil import executable, REPO_ROOT, ros_test_env
import yaml

from afm_ros.bag.decode import decode, header_stamp_ns
from afm_ros.bag.reader import bag_info, read_messages
from afm_ros.bag.record import load_run
from afm_ros.config import from_parameters, read_parameters_file
from afm_ros.embedded import run_embedded
from afm_ros.messages import named, stamp_ns
from afm_ros.metrics import summary_metrics
from afm_ros.model import dynamics
from afm_ros.model.derived import derive
from afm_ros.nodes.plant_node import merge_extremes, streams_tick
from afm_ros.runrecord import EXTREME_INDEX, EXTREME_KEYS
from afm_ros.statuslines import status_lines

STRIDE = 10
#: 20 us approach + 285 us push: 305 periods, so the last tick (305) is not a multiple.
DURATIONS = [20.0e-6, 285.0e-6]


def _raw(stride: int) -> dict:
    raw = read_parameters_file(REPO_ROOT / 'config' / 'default.yaml')
    raw['scenario']['segment_durations'] = list(DURATIONS)
    raw['workcell']['stream_stride'] = stride
    return raw


def _launch(out: Path, domain: int, name: str, *extra: str,
            stride: int = STRIDE) -> subprocess.CompletedProcess:
    params = out / f'{name}.yaml'
    params.write_text(yaml.safe_dump({'/**': {'ros__parameters': _raw(stride)}}))
    return subprocess.run([str(executable('workcell')), '--params', str(params), '--bag-dir',
                           str(out), '--name', name, '--quiet', '--no-report', *extra],
                          env=ros_test_env(domain), cwd=REPO_ROOT, capture_output=True,
                          text=True, timeout=400)


def _by_stamp(bag: Path, topic: str) -> dict[int, object]:
    got: dict[int, object] = {}
    for _, msg, _ in decode(bag, (topic,)):
        t_ns = stamp_ns(msg.header.stamp)
        assert t_ns not in got, (topic, t_ns)
        got[t_ns] = msg
    return got


@pytest.fixture(scope='module')
def runs(tmp_path_factory):
    """Run the strided scenario as separate processes and composed, at stride 1, embedded."""
    out = tmp_path_factory.mktemp('stride')
    procs = {'processes': _launch(out, 107, 'processes'),
             'composed': _launch(out, 108, 'composed', '--compose'),
             'stride1': _launch(out, 113, 'stride1', stride=1)}
    config = from_parameters(_raw(STRIDE))
    return out, procs, config, run_embedded(config)


def test_the_default_is_every_tick_also_for_a_file_without_the_key():
    assert from_parameters(read_parameters_file(REPO_ROOT / 'config' / 'default.yaml')
                           ).workcell.stream_stride == 1
    raw = _raw(1)
    del raw['workcell']['stream_stride']  # a bag stored before the key existed
    assert from_parameters(raw).workcell.stream_stride == 1
    assert from_parameters(_raw(STRIDE)).workcell.stream_stride == STRIDE


def test_streamed_ticks_and_merged_extremes():
    # The rule of the plant's loop: k % stride == 0, and the last tick.
    assert [k for k in range(26) if streams_tick(k, 10, 25)] == [0, 10, 20, 25]
    assert all(streams_tick(k, 1, 25) for k in range(26))
    one = {'separation_min': 2.0, 'separation_max': 3.0, 'particle_velocity_max': 1.0,
           'normal_force_max': -1.0}
    assert merge_extremes(None, one) is one  # stride 1: the period's own, as published
    two = {'separation_min': 1.0, 'separation_max': 2.5, 'particle_velocity_max': 4.0,
           'normal_force_max': -2.0}
    assert merge_extremes(one, two) == {'separation_min': 1.0, 'separation_max': 3.0,
                                        'particle_velocity_max': 4.0, 'normal_force_max': -1.0}


@pytest.mark.ros
@pytest.mark.timeout(900)
@pytest.mark.parametrize('mode', ['processes', 'composed'])
def test_strided_bag_holds_the_embedded_runs_values_at_the_expected_ticks(runs, mode):
    out, procs, config, embedded = runs
    proc = procs[mode]
    assert proc.returncode == 0, proc.stdout + proc.stderr
    bag = out / mode
    sc = config.scenario
    n = sc.n_ticks
    assert n == 305
    every = [sc.tick_time_ns(k) for k in range(n + 1)]
    ticks = [k for k in range(n + 1) if k % STRIDE == 0 or k == n]
    assert ticks[-2:] == [300, 305] and len(ticks) == 32
    # The lockstep topics and /clock: every tick; the substeps: every period (auto: all).
    for topic in ('/tip_state', '/particle_state', '/clock'):
        if topic == '/clock':
            stamps = sorted(stamp_ns(m.clock) for _, m, _ in decode(bag, (topic,)))
        else:
            stamps = sorted(_by_stamp(bag, topic))
        assert stamps == every, topic
    assert sorted(_by_stamp(bag, '/plant/substeps')) == every[1:]
    assert sorted(_by_stamp(bag, '/piezo_force'))[:n] == every[:n]
    # The plant's counts, which the launcher checked the bag against, are the bag's.
    published = status_lines((out / f'{mode}.logs' / 'plant_node.log').read_text(),
                             'published ', 'plant_node')[-1]
    counts = dict(item.split('=') for item in published.split()[1:])
    recorded = {name: t.message_count for name, t in bag_info(bag).topics.items()}
    for topic, value in counts.items():
        assert recorded[topic] == int(value), (topic, recorded[topic], value)
    assert int(counts['/interaction']) == int(counts['/particle_pose']) == len(ticks)
    assert int(counts['/tip_state']) == int(counts['/clock']) == n + 1
    # The summary: that of the stride-1 run, line for line (the reader computes the
    # outputs of the ticks between the samples).
    assert 'summary unavailable' not in proc.stdout, proc.stdout
    one = procs['stride1']
    assert one.returncode == 0, one.stdout + one.stderr

    def summary(text: str) -> list[str]:
        return [ln for ln in text.splitlines() if ln.startswith('  ')]
    assert any('height_error_rms' in ln for ln in summary(proc.stdout)), proc.stdout
    assert summary(proc.stdout) == summary(one.stdout), (proc.stdout, one.stdout)

    # The values: those of the embedded run at the published ticks.
    inter = _by_stamp(bag, '/interaction')
    pose = _by_stamp(bag, '/particle_pose')
    assert sorted(inter) == sorted(pose) == [every[k] for k in ticks]
    outputs = np.asarray(embedded.outputs)
    states = np.asarray(embedded.state)
    extremes = np.asarray(embedded.extremes)
    assert extremes.shape == (n, len(EXTREME_KEYS))
    d_set = derive(config.plant).d_set
    previous = None
    for k in ticks:
        msg = inter[every[k]]
        assert named(msg, dynamics.OUTPUT_NAMES) == outputs[k].tolist(), k
        got = dict(zip(EXTREME_KEYS, named(msg, EXTREME_KEYS)))
        if previous is None:  # t_0: no period yet, the state's own values
            want = {'separation_min': outputs[0, dynamics.O_H],
                    'separation_max': outputs[0, dynamics.O_H],
                    'particle_velocity_max': abs(states[0, dynamics.YP_DOT]),
                    'normal_force_max': outputs[0, dynamics.O_F]}
        else:
            # Periods previous .. k-1: the min of the minima, the max of the maxima.
            span = extremes[previous:k]
            assert len(span) == k - previous > 0
            want = {key: (span[:, EXTREME_INDEX[key]].min() if key == 'separation_min'
                          else span[:, EXTREME_INDEX[key]].max()) for key in EXTREME_KEYS}
        assert got == {key: float(v) for key, v in want.items()}, (k, got, want)
        p = pose[every[k]].pose.position
        assert (p.x, p.y, p.z) == (0.0, d_set + states[k, dynamics.YP],
                                   config.plant.particle.radius), k
        previous = k
    # Not vacuous: the aggregated extremes differ from the last period's own somewhere.
    last_only = [extremes[k - 1, EXTREME_INDEX['normal_force_max']] for k in ticks[1:]]
    merged = [named(inter[every[k]], ('normal_force_max',))[0] for k in ticks[1:]]
    assert any(a != b for a, b in zip(last_only, merged))


@pytest.mark.ros
@pytest.mark.timeout(900)
def test_a_strided_bag_reads_with_the_stride_1_runs_outputs_and_metrics(runs):
    out, procs, config, embedded = runs
    assert all(p.returncode == 0 for p in procs.values()), [p.stderr for p in procs.values()]
    strided, _ = load_run(out / 'processes')
    one, config1 = load_run(out / 'stride1')
    assert config1.workcell.stream_stride == 1
    # The stride-1 bag's /interaction at every tick, as the plant published them.
    recorded = _by_stamp(out / 'stride1', '/interaction')
    every = [config.scenario.tick_time_ns(k) for k in range(config.scenario.n_ticks + 1)]
    assert sorted(recorded) == every
    published = np.array([named(recorded[t], dynamics.OUTPUT_NAMES) for t in every])
    # The strided bag's outputs: recorded at 32 ticks, computed from the state at 274; all
    # equal the published ones bit for bit (JointState carries float64: nothing rounds).
    got = np.asarray(strided.outputs)
    assert got.shape == published.shape and np.array_equal(got, published)
    assert np.array_equal(got, np.asarray(embedded.outputs))
    for name in ('t', 'state', 'stage_position', 'set_height', 'force', 'stage_velocity'):
        assert np.array_equal(np.asarray(getattr(strided, name)),
                              np.asarray(getattr(one, name)), equal_nan=True), name
    # Each period: the extremes of its stride window, as /interaction carried them.
    ticks = [k for k in range(len(every)) if k % STRIDE == 0 or k == len(every) - 1]
    own, ext = np.asarray(embedded.extremes), np.asarray(strided.extremes)
    assert ext.shape == own.shape
    for lo, hi in zip(ticks[:-1], ticks[1:]):
        for key, col in EXTREME_INDEX.items():
            span = own[lo:hi, col]
            assert (ext[lo:hi, col] == (span.min() if key == 'separation_min'
                                        else span.max())).all(), (lo, key)
    assert np.array_equal(np.asarray(one.extremes), own)
    # Metrics: identical to the stride-1 bag's (every step kept: contact on the steps).
    a, b = summary_metrics(strided, config), summary_metrics(one, config1)
    assert not np.isnan(a['contact_time'])
    assert json.dumps(a) == json.dumps(b), (a, b)


@pytest.mark.ros
@pytest.mark.timeout(900)
def test_the_report_of_a_strided_bag_is_the_stride_1_runs(runs, tmp_path, capsys):
    from afm_ros.report.cli import main as report_main
    out, procs, _, _ = runs
    assert all(p.returncode == 0 for p in procs.values()), [p.stderr for p in procs.values()]
    metrics = {}
    for name in ('processes', 'stride1'):
        assert report_main([str(out / name), '--out', str(tmp_path / name)]) == 0
        metrics[name] = json.loads((tmp_path / name / 'metrics.json').read_text())
    err = capsys.readouterr().err
    assert 'error' not in err, err
    assert metrics['processes'] == metrics['stride1']


@pytest.mark.ros
@pytest.mark.timeout(900)
def test_composed_and_processes_strided_bags_are_identical(runs):
    out, procs, _, _ = runs
    assert all(p.returncode == 0 for p in procs.values()), [p.stderr for p in procs.values()]
    for topic in ('/interaction', '/particle_pose', '/tip_state', '/particle_state'):
        # The serialized messages, byte for byte, by stamp.
        a, b = ({header_stamp_ns(m.data): bytes(m.data) for m in read_messages(out / name,
                                                                               [topic])}
                for name in ('processes', 'composed'))
        assert len(a) == len(b) > 0 and a == b, topic

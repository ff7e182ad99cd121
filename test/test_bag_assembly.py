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
The bag reader's tick assembly (afm_ros.bag.record) on bags written by BagWriter.

The messages are those the plant publishes for an embedded run (built with the plant's
own message builders, ``merge_extremes`` and ``streams_tick``): at ``workcell.stream_stride``
10 the reader must give the outputs of the stride-1 bag (and of the embedded run) at every
tick, bit for bit, and each period the extremes of its stride window; and a topic logged
2000 ticks late must give the same record as the bag in order.
"""
import json

import numpy as np
import pytest
from rclpy.serialization import serialize_message
from rosutil import REPO_ROOT

from afm_ros.bag import BagError
from afm_ros.bag import record as bagrecord
from afm_ros.bag.record import record_from_bag
from afm_ros.bag.writer import BagWriter
from afm_ros.config import from_parameters, read_parameters_file
from afm_ros.embedded import run_embedded
from afm_ros.messages import interaction_values
from afm_ros.metrics import summary_metrics
from afm_ros.model import dynamics
from afm_ros.model.derived import derive
from afm_ros.nodes.convert import (
    joint_state,
    particle_state_msg,
    point_msg,
    substeps_msg,
    tip_state_msg,
    twist_msg,
    wrench_msg,
)
from afm_ros.nodes.plant_node import merge_extremes, streams_tick
from afm_ros.runrecord import EXTREME_INDEX, EXTREME_KEYS
from afm_ros.topics import TOPICS

#: The topics the bag reader assembles, with their contract types.
TYPES = {t.name: t.type for t in TOPICS if t.name in (
    '/tip_state', '/particle_state', '/interaction', '/piezo_force', '/stage_velocity',
    '/height_setpoint', '/plant/substeps')}
STRIDE = 10
#: The default scenario shortened to 20 us approach + 45 us push: 65 periods, so the last
#: tick (65) is not a multiple of the stride; contact is made in the push.
DURATIONS = [20.0e-6, 45.0e-6]


def _config(stride: int):
    raw = read_parameters_file(REPO_ROOT / 'config' / 'default.yaml')
    raw['scenario']['segment_durations'] = list(DURATIONS)
    raw['workcell']['stream_stride'] = stride
    return from_parameters(raw)


@pytest.fixture(scope='module')
def embedded():
    return run_embedded(_config(1))


def _plant_messages(config, rec, n_bag=None):
    """
    Return ``[(k, topic, msg)]``: what the plant publishes for ``rec`` at its stride.

    ``n_bag``: that many ticks, tick k the state of tick k % len(rec.t) (a long bag for the
    assembly; its stamps are tick k's).
    """
    sc, stride = config.scenario, config.workcell.stream_stride
    n_rec = len(rec.t) - 1
    n = n_rec if n_bag is None else n_bag
    packed = dynamics.pack(config.plant, derive(config.plant))
    arr = rec.arrays()
    extremes = np.asarray(rec.extremes)
    out, since = [], None
    for k in range(n + 1):
        i = k % (n_rec + 1)
        t_ns = sc.tick_time_ns(k)
        x = arr['state'][i]
        velocity = float(arr['stage_velocity'][i - 1]) if i > 0 else 0.0
        out.append((k, '/particle_state', particle_state_msg(t_ns, x, packed)))
        out.append((k, '/tip_state', tip_state_msg(t_ns, x, arr['stage_position'][i],
                                                   velocity)))
        out.append((k, '/height_setpoint', point_msg(t_ns, arr['set_height'][i])))
        if k < n:
            j = min(i, n_rec - 1)  # a long bag's tick between two copies: the last commands
            out.append((k, '/piezo_force', wrench_msg(t_ns, arr['force'][j])))
            out.append((k, '/stage_velocity', twist_msg(t_ns, arr['stage_velocity'][j])))
        if k > 0 and i > 0:
            ts, xs = rec.substeps.period(i - 1)
            rows = np.column_stack([ts, xs])
            out.append((k, '/plant/substeps', substeps_msg(t_ns, rows)))
            since = merge_extremes(since, dict(zip(EXTREME_KEYS, extremes[i - 1].tolist())))
        if streams_tick(k, stride, n):
            values = interaction_values(arr['outputs'][i], since, x)
            out.append((k, '/interaction', joint_state('/interaction', t_ns, values)))
            since = None
    return out


def _write(path, config, messages, late: str | None = None, lateness: int = 0):
    """Write ``messages`` to a bag, those of ``late`` logged ``lateness`` ticks late."""
    raw = json.loads(json.dumps(dict(config.raw)))  # plain containers for YAML
    order = list(TYPES)
    logged = sorted(((k + (lateness if topic == late else 0)) * 1000 + order.index(topic),
                     topic, msg) for k, topic, msg in messages)
    with BagWriter(path, config={'parameters': {'/**': {'ros__parameters': raw}}}) as bag:
        for name, kind in TYPES.items():
            bag.add_topic(name, kind)
        for log_ns, topic, msg in logged:
            bag.write(topic, serialize_message(msg), log_ns, log_ns)
    return path


def _same(a, b, names=('t', 'state', 'stage_position', 'outputs', 'set_height', 'force',
                       'stage_velocity', 'extremes')):
    for name in names:
        got, want = np.asarray(getattr(a, name)), np.asarray(getattr(b, name))
        assert got.shape == want.shape, (name, got.shape, want.shape)
        assert np.array_equal(got, want, equal_nan=True), name


def test_a_strided_bag_reads_as_the_stride_1_bag_with_window_extremes(embedded, tmp_path):
    one, ten = _config(1), _config(STRIDE)
    n = len(embedded.t) - 1
    assert n == 65
    msgs_one = _plant_messages(one, embedded)
    msgs_ten = _plant_messages(ten, embedded)
    streamed = sorted(k for k, topic, _ in msgs_ten if topic == '/interaction')
    assert streamed == [0, 10, 20, 30, 40, 50, 60, 65]  # the bag lacks 58 of 66
    rec1, _ = record_from_bag(_write(tmp_path / 'one', one, msgs_one))
    rec10, _ = record_from_bag(_write(tmp_path / 'ten', ten, msgs_ten))
    # Every tick's outputs: those the plant computed, at the ticks without /interaction too.
    out10 = np.asarray(rec10.outputs)
    assert np.isfinite(out10).all()
    assert np.array_equal(out10, np.asarray(embedded.outputs))
    _same(rec10, rec1, names=('t', 'state', 'stage_position', 'outputs', 'set_height',
                              'force', 'stage_velocity'))
    _same(rec1, embedded)  # stride 1: the periods' own extremes, as the embedded run's
    # Stride 10: each period has the extremes of its window (the min of the minima, the
    # max of the maxima), which bound its own.
    own, got = np.asarray(embedded.extremes), np.asarray(rec10.extremes)
    assert got.shape == own.shape == (n, len(EXTREME_KEYS))
    for lo, hi in zip(streamed[:-1], streamed[1:]):
        for key in EXTREME_KEYS:
            col, span = EXTREME_INDEX[key], own[lo:hi, EXTREME_INDEX[key]]
            want = span.min() if key == 'separation_min' else span.max()
            assert (got[lo:hi, col] == want).all(), (lo, key)
    sep_min, sep_max = EXTREME_INDEX['separation_min'], EXTREME_INDEX['separation_max']
    assert (got[:, sep_min] <= own[:, sep_min]).all()
    assert (got[:, sep_max] >= own[:, sep_max]).all()
    assert (got != own).any()  # not vacuous: some window is wider than its last period
    # The summary of both bags (every step kept: contact judged on the steps).
    m1, m10 = summary_metrics(rec1, one), summary_metrics(rec10, ten)
    assert m1['contact_time'] == m1['contact_time']  # contact made: the push is judged
    assert json.dumps(m10) == json.dumps(m1)


def test_a_run_stopped_between_samples_has_no_extremes_for_the_last_window(embedded,
                                                                           tmp_path):
    ten = _config(STRIDE)
    msgs = [m for m in _plant_messages(ten, embedded) if m[0] <= 57]  # stopped at tick 57
    rec, _ = record_from_bag(_write(tmp_path / 'cut', ten, msgs))
    assert len(rec.t) == 58
    assert np.array_equal(np.asarray(rec.outputs), np.asarray(embedded.outputs)[:58])
    ext = np.asarray(rec.extremes)
    assert np.isfinite(ext[:50]).all() and np.isnan(ext[50:]).all() and len(ext) == 57


@pytest.fixture(scope='module')
def long_bag(embedded, tmp_path_factory):
    """Write a bag of 2400 ticks in log-time order; return its config, messages, record."""
    config = _config(STRIDE)
    msgs = _plant_messages(config, embedded, n_bag=2400)
    rec, _ = record_from_bag(_write(tmp_path_factory.mktemp('long') / 'in_order', config,
                                    msgs))
    assert len(rec.t) == 2401 and np.isfinite(np.asarray(rec.force)[:-1]).all()
    return config, msgs, rec


@pytest.mark.parametrize('late', ['/tip_state', '/piezo_force', '/interaction'])
def test_a_topic_logged_2000_ticks_late_assembles_as_in_order(long_bag, tmp_path, late,
                                                              monkeypatch):
    config, msgs, rec = long_bag
    got, _ = record_from_bag(_write(tmp_path / 'late', config, msgs, late, 2000))
    _same(got, rec)
    # Bounded memory: a topic later than MAX_PENDING ticks is refused, not waited for.
    monkeypatch.setattr(bagrecord, 'MAX_PENDING', 1000)
    with pytest.raises(BagError, match='more than 1000 ticks behind the other topics'):
        record_from_bag(tmp_path / 'late')


def test_a_topic_that_first_appears_late_in_an_uncounted_bag_is_waited_for(tmp_path):
    """
    Without the summary's counts the assembler waits for every topic it has seen.

    A topic whose first message comes after another has run ahead (stamp n - 200 while /a
    is at n) joins the topics waited for: the stamps from its first on are not assembled
    before it passes them, so its next message is taken, not refused as logged after its
    stamp was done. For several n, since how far ahead the assembler had judged /a is
    decided by the stamps seen before. Non-tick topics only: nothing reaches the record.
    """
    from afm_ros.runrecord import RunRecord
    window = bagrecord.REORDER_WINDOW
    for n in range(1000, 1400, 25):
        assembler = bagrecord._Assembler(tmp_path / 'uncounted', RunRecord(None), None, None)
        for t in range(n + 1):
            assembler.add('/a', t, None)
        assert assembler.done == n - window, n  # /a alone: all older than the window
        first = n - 200
        assembler.add('/b', first, None)
        for t in range(n + 1, n + 400):
            assembler.add('/a', t, None)
        assert assembler.done == first - 1, n  # waits for /b to pass its first stamp
        assembler.add('/b', first + 1, None)  # BagError if /b were not waited for
        assert assembler.done == first, n
        assembler.finish()
        assert assembler.done == n + 399 and not assembler.pending, n

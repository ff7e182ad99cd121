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
The column reader (afm_ros.bag.columnar) against the message reader, on written bags.

Every bag here is one the column reader must take (no fallback) and read into the very
record the message reader gives: the plant's messages for an embedded run (at stride 1
and 10, a run stopped between samples, a topic logged 2000 ticks late, duplicates of a
stamp, controller diagnostics, one topic in two message shapes, zstd chunks, a
namespace), over many chunks and batches. A bag it must not take (a non-finite state, a
tick without ``/particle_state``) falls back to the message reader and its error.
"""

import json

from bagcheck import present_counts, present_topics, read_by_columns, same_both_ways
import numpy as np
import pytest
from rclpy.serialization import serialize_message
from test_bag_assembly import _config, _plant_messages, STRIDE, TYPES

from afm_ros import cdr
from afm_ros.bag import BagError, columnar
from afm_ros.bag.columnar import Unsupported
from afm_ros.bag.record import record_from_bag
from afm_ros.bag.writer import BagWriter
from afm_ros.embedded import run_embedded
from afm_ros.nodes.convert import diagnostics_msg, joint_state, tip_state_msg

ALL_TYPES = dict(TYPES, **{'/controller/diagnostics': 'sensor_msgs/msg/JointState'})


@pytest.fixture(scope='module')
def embedded():
    return run_embedded(_config(1))


def _with_diagnostics(rec, messages):
    """Add the run's /controller/diagnostics at every tick with commands."""
    out = list(messages)
    n = len(rec.t) - 1
    for k in range(n):
        t_ns = next(m for kk, topic, m in messages if kk == k and topic == '/tip_state')
        out.append((k, '/controller/diagnostics',
                    diagnostics_msg(t_ns.header.stamp.sec * 10**9 + t_ns.header.stamp.nanosec,
                                    rec.diagnostics[k])))
    return out


def _write(path, config, messages, late=None, lateness=0, ns='', **writer):
    """Write ``messages`` ([(k, topic, msg)]) as the recorder orders them, ``late`` later."""
    raw = json.loads(json.dumps(dict(config.raw)))
    order = list(ALL_TYPES)
    logged = sorted(((k + (lateness if topic == late else 0)) * 1000 + order.index(topic),
                     i, topic, msg) for i, (k, topic, msg) in enumerate(messages))
    used = {topic for _, topic, _ in messages}
    with BagWriter(path, config={'parameters': {'/**': {'ros__parameters': raw}}},
                   **writer) as bag:
        for name, kind in ALL_TYPES.items():
            if name in used:
                bag.add_topic(ns + name, kind)
        for log_ns, _, topic, msg in logged:
            bag.write(ns + topic, serialize_message(msg), log_ns, log_ns)
    return path


@pytest.mark.parametrize('stride', [1, STRIDE])
def test_the_plants_bag_reads_the_same_by_columns(embedded, tmp_path, stride):
    config = _config(stride)
    msgs = _with_diagnostics(embedded, _plant_messages(config, embedded))
    rec = same_both_ways(_write(tmp_path / 'bag', config, msgs))
    assert len(rec.t) == len(embedded.t) and len(rec.diagnostics) == len(embedded.t) - 1
    assert rec.diagnostics.keys == embedded.diagnostics.keys
    assert np.array_equal(np.asarray(rec.state), np.asarray(embedded.state))
    assert rec.substeps.n_kept == embedded.substeps.n_kept > 0


def test_a_run_stopped_between_samples_reads_the_same(embedded, tmp_path):
    config = _config(STRIDE)
    msgs = [m for m in _plant_messages(config, embedded) if m[0] <= 57]
    rec = same_both_ways(_write(tmp_path / 'cut', config, msgs))
    assert np.isnan(np.asarray(rec.extremes)[50:]).all()


def test_lost_samples_read_the_same(embedded, tmp_path):
    """Without the samples of ticks 20 and 40 their windows' ticks take the next one's."""
    config = _config(STRIDE)
    msgs = [m for m in _plant_messages(config, embedded)
            if not (m[1] == '/interaction' and m[0] in (20, 40))]
    rec = same_both_ways(_write(tmp_path / 'lost', config, msgs))
    ext = np.asarray(rec.extremes)
    # Period k sits at tick k + 1: ticks 11-19 lost their sample (none), tick 20 is
    # within the stride of the sample at 30 and takes it, as ticks 21-30 do.
    assert np.isnan(ext[10:19]).all() and np.isfinite(ext[19:30]).all()
    assert (ext[19] == ext[29]).all()


@pytest.fixture(scope='module')
def long_messages(embedded):
    config = _config(STRIDE)
    return config, _plant_messages(config, embedded, n_bag=2400)


@pytest.mark.parametrize('late', [None, '/tip_state', '/piezo_force', '/interaction'])
def test_many_chunks_and_batches_and_a_late_topic(long_messages, tmp_path, monkeypatch,
                                                  late):
    config, msgs = long_messages
    monkeypatch.setattr(columnar, 'BATCH_CHUNKS', 3)  # hundreds of batches
    bag = _write(tmp_path / 'long', config, msgs, late, 2000, chunk_size=16384)
    rec = same_both_ways(bag)
    assert len(rec.t) == 2401


def test_zstd_chunks_and_a_namespace(long_messages, tmp_path):
    config, msgs = long_messages
    rec = same_both_ways(_write(tmp_path / 'ns', config, msgs, ns='/cell1',
                                compression='zstd', chunk_size=65536))
    assert len(rec.t) == 2401


def test_the_last_message_of_a_stamp_is_kept_and_shapes_may_change(embedded, tmp_path):
    """A repeated stamp (the later one counts) and /interaction in two shapes."""
    config = _config(1)
    msgs = _plant_messages(config, embedded)
    extra = []
    for k, topic, msg in msgs:
        if topic == '/piezo_force' and k % 7 == 3:
            again = type(msg)()
            again.header = msg.header
            again.wrench.force.z = msg.wrench.force.z * 1.5
            extra.append((k, topic, again))
        if topic == '/interaction' and k % 5 == 0:
            # the outputs alone: another length, no extremes for the window
            names = list(msg.name[:len(msg.position) - 4])
            msg.name, msg.position = names, list(msg.position[:len(names)])
    rec = same_both_ways(_write(tmp_path / 'dup', config, msgs + extra))
    force = np.asarray(rec.force)
    k = 3
    want = next(m for kk, t, m in extra if kk == k).wrench.force.z
    assert force[k] == want
    assert np.isnan(np.asarray(rec.extremes)[9]).all()  # tick 10's sample has none


def test_a_bag_it_does_not_take_falls_back_to_the_message_reader(embedded, tmp_path):
    config = _config(1)
    msgs = _plant_messages(config, embedded)
    # A non-finite state at tick 30: the message reader's error names it.
    bad = []
    for k, topic, msg in msgs:
        if topic == '/tip_state' and k == 30:
            x = np.asarray(embedded.state)[30].copy()
            x[0] = np.nan
            t_ns = msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
            msg = tip_state_msg(t_ns, x, float(np.asarray(embedded.stage_position)[30]), 0.0)
        bad.append((k, topic, msg))
    bag = _write(tmp_path / 'nan', config, bad)
    with pytest.raises(Unsupported, match='non-finite'):
        read_by_columns(bag)
    with pytest.raises(BagError, match='/tip_state at t=.* carries a non-finite value'):
        record_from_bag(bag)
    # A tick without /particle_state.
    gone = [m for m in msgs if not (m[1] == '/particle_state' and m[0] == 12)]
    bag = _write(tmp_path / 'gone', config, gone)
    with pytest.raises(Unsupported, match='without /particle_state'):
        read_by_columns(bag)
    with pytest.raises(BagError, match='has /tip_state but no /particle_state'):
        record_from_bag(bag)


def test_read_rows_reads_as_unpack_and_refuses_other_shapes():
    rng = np.random.default_rng(3)
    layout = cdr.Layout(joint_state('/tip_state', 0, [0.0] * 3, [0.0] * 3))
    stamps = rng.integers(0, 2**31 * 10**9, 50)
    values = rng.standard_normal((50, 6)) * 10.0 ** rng.integers(-12, 3, (50, 6))
    data = [layout.pack(int(t), v.tolist()) for t, v in zip(stamps, values)]
    other = cdr.Layout(joint_state('/particle_state', 0, [0.0] * 2, [0.0] * 2))
    odd = other.pack(5, [1.0, 2.0, 3.0, 4.0])
    rows = np.frombuffer(b''.join(data), np.uint8).reshape(50, -1)
    got_t, got_v, ok = layout.read_rows(rows)
    assert ok.all()
    for i, d in enumerate(data):
        t, v = layout.unpack(d)
        assert got_t[i] == t == stamps[i] and tuple(got_v[i]) == v
    # A message of the same length in another shape (other names) is not in the layout.
    renamed = data[0].replace(b'torsion', b'TORSION')
    assert len(renamed) == len(data[0]) and layout.unpack(renamed) is None
    rows = np.frombuffer(renamed + data[1], np.uint8).reshape(2, -1)
    assert layout.read_rows(rows)[2].tolist() == [False, True]
    with pytest.raises(ValueError):
        layout.read_rows(np.frombuffer(odd, np.uint8).reshape(1, -1)[:, :10])


@pytest.mark.parametrize('n', [0, 1, 37, 1000])
def test_the_substeps_table_reads_as_the_generic_decoder_does(n):
    from afm_ros.bag.columnar import _point_cloud
    from afm_ros.messages import substeps_rows
    from afm_ros.nodes.convert import substeps_msg
    rows = np.random.default_rng(n).standard_normal((n, 8))
    for frame in ('substrate', '', 'a' * 7):
        msg = substeps_msg(123_456_789_012, rows)
        msg.header.frame_id = frame
        t_ns, table = _point_cloud(serialize_message(msg))
        assert t_ns == 123_456_789_012
        assert np.array_equal(table, substeps_rows(msg)) and table.shape == (n, 8)
    # Another table (a column renamed, or one fewer) is not the substeps table.
    msg = substeps_msg(5, rows)
    msg.fields[3].name = 'other'
    with pytest.raises(ValueError):
        _point_cloud(serialize_message(msg))
    msg = substeps_msg(5, rows)
    msg.fields = msg.fields[:-1]
    with pytest.raises(ValueError):
        _point_cloud(serialize_message(msg))


def _windowed(config, embedded, n_bag):
    """Return the plant's messages for ``n_bag`` ticks, /plant/substeps in the first 100."""
    return [m for m in _plant_messages(config, embedded, n_bag=n_bag)
            if m[1] != '/plant/substeps' or m[0] <= 100]


def test_windowed_substeps_read_the_same_and_in_flat_memory(embedded, tmp_path,
                                                            monkeypatch):
    """
    A topic whose messages stop early (substeps in a window) holds the assembly back.

    Both readers then assemble the oldest stamps beyond MAX_PENDING (made 1024 here), and
    the column reader's memory stays flat in the bag's length: the peak traced while
    reading 5000 and 20 000 ticks (spooled), less the bag's parsed MCAP summary (a chunk
    index per chunk, ~1-2 % of the file), differs by far less than the data read.
    """
    import tracemalloc

    from afm_ros.bag import reader
    from afm_ros.bag import record as bagrecord
    from afm_ros.runrecord import RunRecord
    monkeypatch.setattr(bagrecord, 'MAX_PENDING', 1024)
    monkeypatch.setattr(columnar, 'BATCH_CHUNKS', 4)
    config = _config(STRIDE)
    bags = {n: _write(tmp_path / f'w{n}', config, _windowed(config, embedded, n),
                      chunk_size=131072) for n in (5000, 20000)}
    same_both_ways(bags[5000])
    peaks, sizes = {}, {}
    for n, bag in bags.items():
        # The bag's parsed summary (a chunk index per chunk, as any MCAP reader keeps) is
        # the one thing that grows with the bag: its size is taken out of the peak.
        reader._SUMMARIES.clear()
        tracemalloc.start()
        with reader._McapFile(reader.mcap_files(bag)[0]):
            summary = tracemalloc.get_traced_memory()[0]
        reader._SUMMARIES.clear()
        tracemalloc.stop()
        tracemalloc.start()
        rec = RunRecord(tmp_path / f'spool{n}', block=256)
        stored = bagrecord.read_config(bag)
        columnar.read_columns(str(bag), present_topics(bag), present_counts(bag), rec,
                              bagrecord.stored_config(stored), '',
                              (bagrecord.REORDER_WINDOW, bagrecord.MAX_PENDING))
        peaks[n] = tracemalloc.get_traced_memory()[1] - summary
        tracemalloc.stop()
        assert len(rec.t) == n + 1
        sizes[n] = rec.nbytes_disk
    data = sizes[20000] - sizes[5000]
    assert data > 15000 * 180, data  # ~27 float64 per tick written
    assert abs(peaks[20000] - peaks[5000]) < 0.05 * data, (peaks, data)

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
Round trip of :mod:`afm_ros.bag`: write with BagWriter, read with independent readers.

References: the ``mcap`` library with ``mcap-ros2-support``'s decoder, and ``rosbags``'
AnyReader (which recomputes every type's RIHS01 hash from the stored schema text and
compares it with the recorded one), plus the message packages' own ``.json`` hashes.
CDR bytes come from ``rclpy.serialization``; messages are compared decoded, field by field.
"""
import hashlib
import json
import math
import os
from pathlib import Path
import shutil

from ament_index_python.packages import get_package_share_directory
from geometry_msgs.msg import PointStamped, PoseStamped, TwistStamped, WrenchStamped
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory
import pytest
from rclpy.serialization import serialize_message
from rosbags.highlevel import AnyReader
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
import yaml

from afm_ros import messages
from afm_ros.bag import BagError, reader, schema
from afm_ros.bag.decode import decode
from afm_ros.bag.recover import recover
from afm_ros.bag.writer import BagWriter, CONFIG_RECORD, qos_dict

TYPES = {
    '/tip_state': 'sensor_msgs/msg/JointState',
    '/piezo_force': 'geometry_msgs/msg/WrenchStamped',
    '/particle_pose': 'geometry_msgs/msg/PoseStamped',
    '/stage_velocity': 'geometry_msgs/msg/TwistStamped',
    '/height_setpoint': 'geometry_msgs/msg/PointStamped',
    '/clock': 'rosgraph_msgs/msg/Clock',
}
CONFIG = {'controller': 'osmc', 'plant': {'k_z': 0.2, 'mass': 1.5e-11},
          'gains': [1.0, 2.5e-3], 'version': '0.1.0', 'note': 'two\nlines'}
T0 = 1_700_000_000_000_000_000


def _stamp(msg, i):
    msg.header.stamp.sec = 10 + i
    msg.header.stamp.nanosec = 1000 * i + 7
    msg.header.frame_id = 'substrate'
    return msg


def make_message(topic, i):
    """Return message ``i`` of ``topic`` with field values distinct per message."""
    x = 0.1 + 1e-9 * i
    if topic == '/tip_state':
        # Every array filled: serialize_message of a JointState with empty float arrays
        # appends up to 8 uninitialised bytes, more than rosbags' size check allows (3).
        # Messages taken from the middleware (what the recorder stores) have no such tail.
        return _stamp(JointState(name=['torsion', 'deflection', 'stage'],
                                 position=[x, -x, 2 * x], velocity=[1.0, 2.0, float(i)],
                                 effort=[0.0, -1.5, 3e-12]), i)
    if topic == '/piezo_force':
        msg = _stamp(WrenchStamped(), i)
        msg.wrench.force.z = -x
        msg.wrench.torque.x = float(i)
        return msg
    if topic == '/particle_pose':
        msg = _stamp(PoseStamped(), i)
        msg.pose.position.y = x
        msg.pose.orientation.w = 1.0
        return msg
    if topic == '/stage_velocity':
        msg = _stamp(TwistStamped(), i)
        msg.twist.linear.y = 1e-6 * i
        return msg
    if topic == '/height_setpoint':
        msg = _stamp(PointStamped(), i)
        msg.point.z = 5e-9 + x
        return msg
    return Clock(clock=_stamp(PointStamped(), i).header.stamp)


def assert_same(expected, actual, where='msg'):
    """Assert a decoded message equals the rclpy original, recursively by field name."""
    if hasattr(expected, 'get_fields_and_field_types'):
        for name in expected.get_fields_and_field_types():
            assert_same(getattr(expected, name), getattr(actual, name), f'{where}.{name}')
    elif isinstance(expected, (str, bytes, int, float, bool)):
        assert expected == actual, where
    else:
        assert len(expected) == len(actual), where
        for k, (e, a) in enumerate(zip(expected, actual)):
            assert_same(e, a, f'{where}[{k}]')


def write_bag(path, compression='none', n=25, chunk_size=2048):
    """Write ``n`` interleaved messages per topic; return [(topic, msg, log, pub)]."""
    written = []
    with BagWriter(path, compression=compression, config=CONFIG,
                   chunk_size=chunk_size) as writer:
        for topic, msgtype in TYPES.items():
            writer.add_topic(topic, msgtype, [qos_dict('reliable', 'volatile', 1000)])
        for i in range(n):
            for k, topic in enumerate(TYPES):
                msg = make_message(topic, i)
                log = T0 + 1_000_000 * i + 1000 * k
                pub = log - 250 - k
                writer.write(topic, serialize_message(msg), log, pub)
                written.append((topic, msg, log, pub))
    return written


@pytest.fixture(params=['none', 'zstd'])
def bag(request, tmp_path):
    path = tmp_path / 'run_a'
    return path, request.param, write_bag(path, request.param)


def test_folder_layout_and_metadata_yaml(bag):
    path, compression, written = bag
    assert sorted(p.name for p in path.iterdir()) == ['metadata.yaml', 'run_a_0.mcap']
    info = yaml.safe_load((path / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    logs = [w[2] for w in written]
    assert info['version'] == 9
    assert info['storage_identifier'] == 'mcap'
    assert info['relative_file_paths'] == ['run_a_0.mcap']
    assert info['message_count'] == len(written) == 150
    assert info['starting_time']['nanoseconds_since_epoch'] == min(logs)
    assert info['duration']['nanoseconds'] == max(logs) - min(logs)
    assert info['files'][0]['path'] == 'run_a_0.mcap'
    assert info['files'][0]['message_count'] == 150
    assert info['compression_format'] == '' and info['compression_mode'] == ''
    assert yaml.safe_load(info['custom_data'][CONFIG_RECORD]) == CONFIG
    assert info['ros_distro']
    topics = {t['topic_metadata']['name']: t for t in info['topics_with_message_count']}
    assert set(topics) == set(TYPES)
    for name, entry in topics.items():
        meta = entry['topic_metadata']
        assert entry['message_count'] == 25
        assert meta['type'] == TYPES[name]
        assert meta['serialization_format'] == 'cdr'
        assert meta['offered_qos_profiles'][0]['reliability'] == 'reliable'
        assert meta['offered_qos_profiles'][0]['depth'] == 1000
        package, _, name_ = TYPES[name].partition('/msg/')
        share = Path(get_package_share_directory(package))
        desc = json.loads((share / 'msg' / f'{name_}.json').read_text())
        assert meta['type_description_hash'] == desc['type_hashes'][0]['hash_string']


def test_mcap_records_and_mcap_ros2_decoder(bag):
    path, compression, written = bag
    with open(path / 'run_a_0.mcap', 'rb') as stream:
        mcap = make_reader(stream, decoder_factories=[DecoderFactory()])
        assert mcap.get_header().profile == 'ros2'
        summary = mcap.get_summary()
        assert len(summary.chunk_indexes) > 3  # small chunks: several
        assert {c.compression for c in summary.chunk_indexes} == {
            '' if compression == 'none' else 'zstd'}
        assert summary.statistics.message_count == 150
        for sch in summary.schemas.values():
            assert sch.encoding == 'ros2msg'
        for channel in summary.channels.values():
            assert channel.message_encoding == 'cdr'
            assert summary.schemas[channel.schema_id].name == TYPES[channel.topic]
            assert channel.metadata['topic_type_hash'] == schema.type_hash(TYPES[channel.topic])
            qos = yaml.safe_load(channel.metadata['offered_qos_profiles'])
            assert qos == [qos_dict('reliable', 'volatile', 1000)]
        records = {m.name: m.metadata for m in mcap.iter_metadata()}
        assert yaml.safe_load(records[CONFIG_RECORD]['config_yaml']) == CONFIG
        serialized = yaml.safe_load(records['rosbag2']['serialized_metadata'])
        on_disk = yaml.safe_load((path / 'metadata.yaml').read_text())
        assert serialized == on_disk['rosbag2_bagfile_information']
        decoded = list(mcap.iter_decoded_messages(log_time_order=True))
    assert len(decoded) == len(written)
    for (topic, msg, log, pub), (_, channel, raw, value) in zip(written, decoded):
        assert channel.topic == topic
        assert (raw.log_time, raw.publish_time) == (log, pub)
        assert_same(msg, value)


@pytest.mark.parametrize('bare', [False, True])
def test_rosbags_anyreader_checks_hashes_and_decodes(bag, bare):
    path, _, written = bag
    source = path / 'run_a_0.mcap' if bare else path
    with AnyReader([source]) as bag_reader:
        by_topic = {c.topic: c for c in bag_reader.connections}
        assert {t: c.msgtype for t, c in by_topic.items()} == TYPES
        if not bare:  # a folder's metadata.yaml carries the hashes AnyReader verifies
            hashes = {schema.type_hash(t) for t in TYPES.values()}
            assert {c.digest for c in by_topic.values()} == hashes
        got = [(c.topic, t, bag_reader.deserialize(raw, c.msgtype))
               for c, t, raw in bag_reader.messages()]
    assert len(got) == len(written)
    for (topic, msg, log, _), (g_topic, g_time, value) in zip(written, got):
        assert (g_topic, g_time) == (topic, log)
        assert_same(msg, value)


def test_own_reader_and_config(bag):
    path, compression, written = bag
    got = list(reader.read_messages(path))
    assert [(m.topic, m.log_time_ns, m.publish_time_ns) for m in got] == [
        (w[0], w[2], w[3]) for w in written]
    assert all(m.type == TYPES[m.topic] for m in got)
    only = list(reader.read_messages(path / 'run_a_0.mcap', topics=['/piezo_force']))
    assert len(only) == 25 and {m.topic for m in only} == {'/piezo_force'}
    assert reader.read_config(path) == CONFIG
    assert reader.read_config(path / 'run_a_0.mcap') == CONFIG
    info = reader.bag_info(path)
    assert info.message_count == 150
    assert {t: i.message_count for t, i in info.topics.items()} == dict.fromkeys(TYPES, 25)
    assert info.compression == compression
    assert info.duration_ns == written[-1][2] - written[0][2]
    assert reader.topics(path) == TYPES


def test_pure_decode_equals_the_rclpy_messages(bag):
    """afm_ros.bag.decode (no rclpy) gives every field of every written message back."""
    path, _, written = bag
    got = list(decode(path))
    assert [(t, log) for t, _, log in got] == [(w[0], w[2]) for w in written]
    for (_, msg, _, _), (_, value, _) in zip(written, got):
        assert_same(msg, value)
    # Bit for bit: the doubles are the very IEEE values (1e-9 steps of 0.1 differ in the
    # last digits only).
    tips = [v for t, v, _ in got if t == '/tip_state']
    assert [v.position[0] for v in tips] == [0.1 + 1e-9 * i for i in range(len(tips))]
    only = list(decode(path / 'run_a_0.mcap', ['/piezo_force']))
    assert len(only) == 25 and {t for t, _, _ in only} == {'/piezo_force'}
    with pytest.raises(BagError, match='unknown topic /nope'):
        next(decode(path, ['/nope']))


def test_pure_decode_names_a_message_that_does_not_decode(tmp_path):
    path = tmp_path / 'bad'
    with BagWriter(path) as writer:
        writer.add_topic('/tip_state', 'sensor_msgs/msg/JointState')
        writer.write('/tip_state', b'\x00\x01\x00\x00\xff', 1, 1)  # CDR header, then junk
    with pytest.raises(BagError, match='sensor_msgs/msg/JointState message on /tip_state'):
        list(decode(path))


def test_messages_read_channels_by_name():
    msg = JointState(name=['b', 'a'], position=[2.0, 1.0])
    assert messages.named(msg, ['a', 'b', 'c'])[:2] == [1.0, 2.0]
    assert math.isnan(messages.named(msg, ['c'])[0])
    tip = make_message('/tip_state', 3)
    with pytest.raises(messages.MessageError, match='/particle_state: expected joints'):
        messages.state_from_msgs(tip, tip)


def test_stored_bytes_are_the_written_bytes(tmp_path):
    data = [serialize_message(make_message('/tip_state', i)) for i in range(40)]
    with BagWriter(tmp_path / 'b', compression='zstd', chunk_size=512) as writer:
        writer.add_topic('/tip_state', TYPES['/tip_state'])
        for i, blob in enumerate(data):
            writer.write('/tip_state', blob, T0 + i, T0 + i)
    assert [m.data for m in reader.read_messages(tmp_path / 'b')] == data


def test_schema_text_is_complete_in_rosbag2_order():
    text = schema.full_text('geometry_msgs/msg/PoseStamped')
    headers = [line for line in text.splitlines() if line.startswith('MSG: ')]
    # rosbag2: dependencies depth first, each level sorted, each definition once.
    assert headers == ['MSG: geometry_msgs/Pose', 'MSG: geometry_msgs/Point',
                       'MSG: geometry_msgs/Quaternion', 'MSG: std_msgs/Header',
                       'MSG: builtin_interfaces/Time']
    assert text.count('=' * 80 + '\nMSG: ') == 5
    share = Path(get_package_share_directory('geometry_msgs'))
    root = (share / 'msg' / 'PoseStamped.msg').read_text()
    assert text.startswith(root)


def test_unfinished_bag_keeps_completed_chunks(tmp_path):
    """A copy taken while the writer is open is what SIGKILL leaves on disk."""
    writer = BagWriter(tmp_path / 'live', config=CONFIG, chunk_size=1024)
    writer.add_topic('/tip_state', TYPES['/tip_state'])
    blobs = [serialize_message(make_message('/tip_state', i)) for i in range(100)]
    for i, blob in enumerate(blobs):
        writer.write('/tip_state', blob, T0 + 1000 * i, T0 + 1000 * i - 1)
    flushed = writer.flushed_message_count
    assert 0 < flushed < 100
    shutil.copytree(tmp_path / 'live', tmp_path / 'killed')
    writer.close()
    assert not (tmp_path / 'killed' / 'metadata.yaml').exists()
    report = recover(tmp_path / 'killed', tmp_path / 'rescued')
    assert report.messages == flushed and not report.complete
    got = list(reader.read_messages(tmp_path / 'rescued'))
    assert [m.data for m in got] == blobs[:flushed]
    assert reader.read_config(tmp_path / 'rescued') == CONFIG
    with AnyReader([tmp_path / 'rescued']) as bag_reader:
        assert sum(1 for _ in bag_reader.messages()) == flushed


def test_flush_if_due_closes_an_old_chunk(tmp_path):
    writer = BagWriter(tmp_path / 'slow', max_chunk_age=0.0)
    writer.add_topic('/clock', TYPES['/clock'])
    writer.write('/clock', serialize_message(make_message('/clock', 1)), T0, T0)
    assert writer.flushed_message_count == 0
    assert writer.flush_if_due()
    assert writer.flushed_message_count == 1
    assert not writer.flush_if_due()
    writer.close()


def _digest(path: Path) -> str:
    sha = hashlib.sha256()
    for file in [path] if path.is_file() else sorted(path.rglob('*')):
        if file.is_file():
            sha.update(file.name.encode() + file.read_bytes())
    return sha.hexdigest()


def test_recover_at_every_cut_matches_the_chunk_index(tmp_path):
    """Cut a finished file anywhere: recovery returns exactly the chunks before the cut."""
    write_bag(tmp_path / 'full', n=20, chunk_size=1500)
    data = (tmp_path / 'full' / 'full_0.mcap').read_bytes()
    with open(tmp_path / 'full' / 'full_0.mcap', 'rb') as stream:
        chunks = make_reader(stream).get_summary().chunk_indexes
        # Messages per chunk, from the mcap library's index (log times here are unique and
        # increasing, so the chunks' time ranges do not overlap).
        logs = [m.log_time for _, _, m in make_reader(stream).iter_messages()]
    per_chunk = [sum(1 for t in logs if idx.message_start_time <= t <= idx.message_end_time)
                 for idx in chunks]
    assert sum(per_chunk) == 120
    cuts = sorted({chunks[k].chunk_start_offset + d for k in range(len(chunks))
                   for d in (0, 5, chunks[k].chunk_length - 1)}
                  | {chunks[-1].chunk_start_offset + chunks[-1].chunk_length + 3})
    for n, cut in enumerate(cuts):
        (tmp_path / f'cut{n}.mcap').write_bytes(data[:cut])
        before = _digest(tmp_path / f'cut{n}.mcap')
        report = recover(tmp_path / f'cut{n}.mcap', tmp_path / f'out{n}')
        expected = sum(c for c, idx in zip(per_chunk, chunks)
                       if idx.chunk_start_offset + idx.chunk_length <= cut)
        assert report.messages == expected, cut
        assert reader.bag_info(tmp_path / f'out{n}').message_count == expected
        assert _digest(tmp_path / f'cut{n}.mcap') == before


def test_decode_reads_a_topics_shape_through_its_layout_and_the_rest_generically(
        tmp_path, monkeypatch):
    """
    The fast path (afm_ros.cdr layouts learnt per topic) gives the originals, field by field.

    /tip_state changes shape twice (another frame, then back); /clock never; /alternating
    changes every message, past :data:`MAX_SHAPES`; every message must equal the rclpy
    original, through the layout or the generic decoder, and the layout must serve exactly
    the messages after each shape's first.
    """
    from types import SimpleNamespace

    from afm_ros.bag import decode as decode_module
    plan = []
    for i in range(20):
        tip = make_message('/tip_state', i)
        if 10 <= i < 15:
            tip.header.frame_id = 'world'  # shape B
        plan += [('/tip_state', tip), ('/clock', make_message('/clock', i))]
        alt = make_message('/tip_state', i)
        alt.name = ['a' * (i + 1), 'b', 'c']  # a new shape every message
        plan.append(('/alternating', alt))
    path = tmp_path / 'shapes'
    with BagWriter(path) as writer:
        writer.add_topic('/tip_state', TYPES['/tip_state'])
        writer.add_topic('/clock', TYPES['/clock'])
        writer.add_topic('/alternating', TYPES['/tip_state'])
        for k, (topic, msg) in enumerate(plan):
            writer.write(topic, serialize_message(msg), T0 + 1000 * k, T0 + 1000 * k)
    for max_shapes in (decode_module.MAX_SHAPES, 0):  # 0: the generic decoder alone
        monkeypatch.setattr(decode_module, 'MAX_SHAPES', max_shapes)
        decoded = list(decode(path))
        assert [t for t, _, _ in decoded] == [t for t, _ in plan]
        for (topic, original), (_, got, _) in zip(plan, decoded):
            assert_same(original, got, topic)
        fast = {topic: sum(type(m) is SimpleNamespace for t, m, _ in decoded if t == topic)
                for topic in ('/tip_state', '/clock', '/alternating')}
        if max_shapes:
            assert fast == {'/tip_state': 17, '/clock': 19, '/alternating': 0}
        else:
            assert fast == {'/tip_state': 0, '/clock': 0, '/alternating': 0}


def test_an_unchunked_mcap_file_reads_as_the_chunked_one(tmp_path):
    """MCAP without chunks (other writers make it) reads as rosbag2's chunked form does."""
    import io

    from mcap.writer import Writer
    path = tmp_path / 'unchunked'
    write_bag(path, n=20, chunk_size=700)
    chunked = [(m.topic, m.log_time_ns, m.data) for m in reader.read_messages(path)]
    file = reader.mcap_files(path)[0]
    data = file.read_bytes()
    summary = make_reader(io.BytesIO(data)).get_summary()
    with open(file, 'wb') as out:
        rewrite = Writer(out, use_chunking=False)
        rewrite.start(profile='ros2', library='test')
        for s in summary.schemas.values():
            rewrite.register_schema(s.name, s.encoding, s.data)
        for c in summary.channels.values():
            rewrite.register_channel(c.topic, c.message_encoding, c.schema_id, c.metadata)
        for _, channel, m in make_reader(io.BytesIO(data)).iter_messages():
            rewrite.add_message(channel.id, m.log_time, m.data, m.publish_time, m.sequence)
        rewrite.finish()
    with open(file, 'rb') as stream:
        assert not make_reader(stream).get_summary().chunk_indexes
    assert [(m.topic, m.log_time_ns, m.data) for m in reader.read_messages(path)] == chunked
    assert len(chunked) == 20 * len(TYPES)
    wanted = ['/tip_state']
    assert [(m.topic, m.log_time_ns, m.data) for m in reader.read_messages(path, wanted)] \
        == [c for c in chunked if c[0] == '/tip_state']


@pytest.mark.parametrize('wanted', [None, ['/tip_state', '/clock']])
def test_reader_order_is_mcaps_log_time_order_across_overlapping_chunks(tmp_path, wanted):
    """
    reader.read_messages orders as mcap's own ``iter_messages(log_time_order=True)``.

    The reference is the mcap library's heap; the bag has small chunks whose log-time
    ranges overlap (one topic logged 30 us late), ties in log time across topics and
    within a topic, and zstd chunks.
    """
    path = tmp_path / 'overlap'
    with BagWriter(path, compression='zstd', chunk_size=700) as writer:
        for topic, msgtype in TYPES.items():
            writer.add_topic(topic, msgtype)
        for i in range(60):
            for k, topic in enumerate(TYPES):
                late = 30_000 if topic == '/clock' else 0  # overlaps later chunks
                tie = 1000 * (i // 2) if topic in ('/tip_state', '/piezo_force') else 0
                log = T0 + 10_000 * i - late + (tie or 7 * k)
                writer.write(topic, serialize_message(make_message(topic, i)), log, log)
    ours = [(m.topic, m.log_time_ns, m.data) for m in reader.read_messages(path, wanted)]
    with open(reader.mcap_files(path)[0], 'rb') as stream:
        theirs = [(channel.topic, message.log_time, message.data)
                  for _, channel, message in make_reader(stream).iter_messages(
                      topics=wanted, log_time_order=True)]
    assert len(ours) == len(theirs) == (60 * (2 if wanted else len(TYPES)))
    assert ours == theirs
    assert [t for _, t, _ in ours] == sorted(t for _, t, _ in ours)
    with open(reader.mcap_files(path)[0], 'rb') as stream:
        summary = make_reader(stream).get_summary()
    starts = sorted((c.message_start_time, c.message_end_time) for c in summary.chunk_indexes)
    assert len(starts) > 10
    assert any(end > nxt for (_, end), (nxt, _) in zip(starts, starts[1:]))  # overlapping


def test_a_bag_rewritten_in_place_is_read_anew(tmp_path):
    """The parsed summaries kept per file: a rewrite of the same size is not read stale."""
    for name, topic in (('a', '/aaaa'), ('b', '/bbbb')):
        with BagWriter(tmp_path / name) as writer:
            writer.add_topic(topic, 'rosgraph_msgs/msg/Clock')
            for i in range(3):
                writer.write(topic, serialize_message(Clock()), i, i)
    bag = tmp_path / 'a'
    assert reader.topics(bag) == {'/aaaa': 'rosgraph_msgs/msg/Clock'}
    # b's bytes written over a's files, keeping their size, inode and mtime: read anew
    # all the same (the summary's CRC tells the files apart).
    for mine, theirs in zip(sorted(bag.iterdir()), sorted((tmp_path / 'b').iterdir())):
        data = theirs.read_bytes().replace(b'b_0.mcap', b'a_0.mcap')
        before = mine.stat()
        assert len(data) == before.st_size
        with open(mine, 'r+b') as f:
            f.write(data)
        os.utime(mine, ns=(before.st_atime_ns, before.st_mtime_ns))
        after = mine.stat()
        assert (after.st_ino, after.st_size, after.st_mtime_ns) == \
            (before.st_ino, before.st_size, before.st_mtime_ns)
    assert reader.topics(bag) == {'/bbbb': 'rosgraph_msgs/msg/Clock'}
    assert reader.message_counts(bag) == {'/bbbb': 3}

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
Recorder and player as real processes (``python -m afm_ros.nodes.recorder_node``, ...).

The test process publishes or subscribes with rclpy in its own context; each test has its
own ``ROS_DOMAIN_ID`` in 60..69 and localhost discovery. Recorded bags are checked with
``afm_ros.bag.reader`` and with ``rosbags`` (independent), messages decoded with rclpy.
"""
import contextlib
import os
from pathlib import Path
import signal
import statistics
import subprocess
import sys
import time

from geometry_msgs.msg import PointStamped, PoseStamped, WrenchStamped
from mcap.exceptions import McapError
from mcap.records import Message
from mcap.stream_reader import StreamReader
import numpy as np
import pytest
import rclpy
from rclpy.duration import Duration
from rclpy.executors import SingleThreadedExecutor
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message, serialize_message
from rosbags.highlevel import AnyReader
from rosgraph_msgs.msg import Clock
import rosutil
from sensor_msgs.msg import JointState
from test_bag_roundtrip import assert_same, make_message
import yaml

from afm_ros import topics as contract
from afm_ros.bag import reader
from afm_ros.bag.decode import header_stamp_ns
from afm_ros.bag.recover import recover
from afm_ros.bag.writer import BagWriter, qos_dict
from afm_ros.nodes import convert
from afm_ros.nodes.qos import profile_for_topic
from afm_ros.topics import QOS, TOPICS

pytestmark = [pytest.mark.ros, pytest.mark.timeout(120)]

CLASSES = {'/tip_state': JointState, '/piezo_force': WrenchStamped,
           '/particle_pose': PoseStamped, '/height_setpoint': PointStamped}
TYPES = {t.name: t.type for t in TOPICS}
CONFIG_TEXT = '# run configuration\ncontroller: osmc\nplant:\n  mass: 1.5e-11\n'


@contextlib.contextmanager
def ros_node(domain, monkeypatch, name='test_node'):
    """Yield (node, executor) of an rclpy context on ``domain`` (localhost only)."""
    monkeypatch.setenv('ROS_DOMAIN_ID', str(rosutil.run_domain(domain)))
    monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    monkeypatch.delenv('ROS_LOCALHOST_ONLY', raising=False)
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=rosutil.run_domain(domain))
    node = rclpy.create_node(name, context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    try:
        yield node, executor
    finally:
        executor.shutdown()
        node.destroy_node()
        context.try_shutdown()


def _wait_for_line(log: Path, line: str, proc, timeout: float = 30.0) -> None:
    def ready():
        assert proc.poll() is None, f'process exited early:\n{log.read_text()}'
        return line in log.read_text()
    rosutil.wait_until(ready, timeout, what=f'{line!r} in {log}')


@contextlib.contextmanager
def recorder(tmp_path, domain, *extra):
    """Run the recorder on ``tmp_path/bag`` with CONFIG_TEXT; yield (proc, bag, log)."""
    config = tmp_path / 'run_config.yaml'
    config.write_text(CONFIG_TEXT)
    log = tmp_path / 'recorder.log'
    cmd = [sys.executable, '-m', 'afm_ros.nodes.recorder_node', '--output',
           str(tmp_path / 'bag'), '--config', str(config), *extra]
    with open(log, 'w') as out, rosutil.running(cmd, rosutil.ros_test_env(domain),
                                                stdout=out, stderr=subprocess.STDOUT) as proc:
        _wait_for_line(log, 'recorder ready', proc)
        yield proc, tmp_path / 'bag', log


def publish(node, topics, n, start=0):
    """Publish ``n`` messages per topic after the recorder matched; return them by topic."""
    pubs = {t: node.create_publisher(CLASSES[t], t, profile_for_topic(t)) for t in topics}
    rosutil.wait_until(lambda: all(p.get_subscription_count() >= 1 for p in pubs.values()),
                       20, what='recorder subscriptions')
    sent = {t: [] for t in topics}
    # At most half a writer history unacknowledged: reliability repairs a sample the
    # transport dropped only while the writer still holds it (KEEP_LAST), so a burst longer
    # than the history, unpaced, can lose samples without any reader at fault (a suite run
    # under load lost runs of 60-340 in mid-burst). The workcell's plant paces itself the
    # same way by the recorder's progress.
    chunk = max(1, min(profile_for_topic(t).depth for t in topics) // 2)
    for i in range(start, start + n):
        if i == start + 1 or (i > start and (i - start) % chunk == 0):
            # Also: matching is two-sided: the publisher counting the recorder does not mean
            # the recorder's reader knows the publisher. A first sample acknowledged does,
            # so the burst cannot outrun a late reader-side match (seen in CI under load).
            for pub in pubs.values():
                assert pub.wait_for_all_acked(Duration(seconds=10))
        for topic, pub in pubs.items():
            msg = make_message(topic, i)
            pub.publish(msg)
            sent[topic].append(msg)
            if profile_for_topic(topic).depth < 10:
                # Depth 1: the next sample would replace an unacknowledged one (lockstep).
                assert pub.wait_for_all_acked(Duration(seconds=5))
    for pub in pubs.values():
        # A deep writer's acknowledgements wait for its heartbeat (Fast DDS: up to 3 s).
        assert pub.wait_for_all_acked(Duration(seconds=10))
    return sent


def stop(proc, sig, timeout=30):
    proc.send_signal(sig)
    return proc.wait(timeout=timeout)


def test_recorder_records_every_message_and_finalizes_on_sigint(tmp_path, monkeypatch):
    # Lockstep topics: transient local with depth >= 40, so even samples sent before the
    # recorder's side of the match completed reach it (a volatile topic gives no such
    # guarantee for the first samples after a new publisher appears; see docs/BAGS.md).
    topics = ['/tip_state', '/piezo_force', '/height_setpoint']
    assert all(QOS[contract.topic(t).qos][1:] >= ('transient_local', 40) for t in topics)
    with ros_node(60, monkeypatch) as (node, _), recorder(tmp_path, 60) as (proc, bag, log):
        sent = publish(node, topics, 40)
        assert stop(proc, signal.SIGINT) == 0, log.read_text()
    info = reader.bag_info(bag)
    expected = {t.name: 40 if t.name in topics else 0 for t in TOPICS}
    assert {t: i.message_count for t, i in info.topics.items()} == expected
    assert {t: i.type for t, i in info.topics.items()} == TYPES
    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    assert meta['message_count'] == 120
    # What the publishers offered, as ros2 bag record stores it: one profile per publisher,
    # as discovery reports it (no history: unknown, depth 0); none for a topic without one.
    for entry in meta['topics_with_message_count']:
        name = entry['topic_metadata']['name']
        offered = entry['topic_metadata']['offered_qos_profiles']
        if name in topics:
            reliability, durability, _ = QOS[contract.topic(name).qos]
            assert offered == [qos_dict(reliability, durability, 0, history='unknown')]
        else:
            assert offered == []
    got = {t: [] for t in topics}
    # In publish order: a sample sent before the recorder's side of the match completed
    # arrives later, from the writer's history, so receive (log) order may differ.
    for msg in sorted(reader.read_messages(bag), key=lambda m: m.publish_time_ns):
        assert msg.log_time_ns >= msg.publish_time_ns  # received after sent, same clock
        got[msg.topic].append(deserialize_message(msg.data, CLASSES[msg.topic]))
    for name in topics:
        for expected_msg, decoded in zip(sent[name], got[name], strict=True):
            assert_same(expected_msg, decoded)
    assert reader.read_config_text(bag) == CONFIG_TEXT
    with AnyReader([bag]) as bag_reader:  # independent reader, checks the type hashes
        values = [bag_reader.deserialize(raw, c.msgtype)
                  for c, _, raw in bag_reader.messages() if c.topic == '/piezo_force']
        qos = {c.topic: c.ext.offered_qos_profiles for c in bag_reader.connections}
    assert [(q.reliability.name, q.durability.name, q.depth) for q in qos['/piezo_force']] \
        == [('RELIABLE', 'TRANSIENT_LOCAL', 0)]
    assert qos['/particle_pose'] == []
    values.sort(key=lambda m: (m.header.stamp.sec, m.header.stamp.nanosec))
    for expected_msg, decoded in zip(sent['/piezo_force'], values, strict=True):
        assert_same(expected_msg, decoded)


def test_recorder_finalizes_on_sigterm(tmp_path, monkeypatch):
    with ros_node(61, monkeypatch) as (node, _), recorder(tmp_path, 61) as (proc, bag, log):
        publish(node, ['/tip_state'], 20)
        assert stop(proc, signal.SIGTERM) == 0, log.read_text()
    assert (bag / 'metadata.yaml').is_file()
    assert reader.bag_info(bag).topics['/tip_state'].message_count == 20


def _complete_chunk_messages(path: Path) -> int:
    """Count messages in the readable chunks of an unfinished MCAP (mcap library)."""
    count = 0
    with open(path, 'rb') as stream:
        with contextlib.suppress(McapError, ValueError):
            for record in StreamReader(stream, validate_crcs=True).records:
                count += isinstance(record, Message)
    return count


def key(msg):
    """Return the header stamp of ``msg`` as (sec, nanosec)."""
    return msg.header.stamp.sec, msg.header.stamp.nanosec


def test_sigkill_then_recover_keeps_completed_chunks(tmp_path, monkeypatch):
    with ros_node(62, monkeypatch) as (node, _), \
            recorder(tmp_path, 62, '--chunk-size', '1024') as (proc, bag, _):
        first = publish(node, ['/tip_state'], 60)['/tip_state']
        time.sleep(1.5)  # > max chunk age (0.5 s) + flush timer period: all 60 flushed
        pub = node.create_publisher(JointState, '/tip_state', profile_for_topic('/tip_state'))
        for i in range(60, 70):
            pub.publish(make_message('/tip_state', i))
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
    mcap = bag / 'bag_0.mcap'
    assert not (bag / 'metadata.yaml').exists()
    before = mcap.read_bytes()
    result = subprocess.run([sys.executable, '-m', 'afm_ros.bag.cli', 'info', str(bag)],
                            capture_output=True, text=True, env=rosutil.ros_test_env(62))
    assert result.returncode == 1 and 'truncated or unfinished' in result.stderr
    readable = _complete_chunk_messages(mcap)
    report = recover(bag, tmp_path / 'rescued')
    assert mcap.read_bytes() == before
    assert report.messages == readable >= 60
    # By stamp, not in file order: a sample sent before the recorder's side of the match
    # completed arrives later, from the writer's history (see the SIGINT test above).
    got = {key(m): m for m in (deserialize_message(raw.data, JointState)
                               for raw in reader.read_messages(tmp_path / 'rescued'))}
    sent = {key(m): m for m in first + [make_message('/tip_state', i) for i in range(60, 70)]}
    assert len(got) == report.messages
    assert {key(m) for m in first} <= set(got)  # every flushed message survived the kill
    for stamp_key, decoded in got.items():
        assert_same(sent[stamp_key], decoded)
    assert reader.read_config_text(tmp_path / 'rescued') == CONFIG_TEXT


# --- player -------------------------------------------------------------------------------

T0 = 1_750_000_000_000_000_000
MS = 1_000_000


def schedule():
    """Return [(topic, i, log_time)]: irregular spacing over about 1.2 s, three topics."""
    rows = []
    t = T0
    for i in range(30):
        t += (20 if i % 2 else 60) * MS
        rows.append(('/tip_state', i, t))
        rows.append(('/height_setpoint', i, t + 7 * MS))
        if i % 3 == 0:
            rows.append(('/particle_pose', i, t + 13 * MS))
    return rows


def make_player_bag(path):
    rows = schedule()
    with BagWriter(path) as writer:
        for topic in ('/tip_state', '/height_setpoint', '/particle_pose'):
            writer.add_topic(topic, TYPES[topic])
        for topic, i, log in rows:
            writer.write(topic, serialize_message(make_message(topic, i)), log, log - MS)
    return rows


class Listener:
    """Raw subscriptions that keep (topic, bytes, received_timestamp)."""

    def __init__(self, node, topics):
        self.got = []
        self.clock = []
        qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
        for topic in topics:
            node.create_subscription(CLASSES.get(topic, JointState), topic,
                                     lambda data, info, t=topic: self._on(t, data, info),
                                     qos, raw=True)
        node.create_subscription(Clock, '/clock', self.clock.append,
                                 QoSProfile(depth=1000,
                                            reliability=ReliabilityPolicy.BEST_EFFORT))

    def _on(self, topic, data, info):
        self.got.append((topic, data, info['received_timestamp']))


def play(tmp_path, domain, executor, listener, expected, *args, timeout=30.0):
    """Run the player on tmp_path/bag until it exits and ``expected`` messages arrived."""
    log = tmp_path / 'player.log'
    cmd = [sys.executable, '-m', 'afm_ros.nodes.player_node', str(tmp_path / 'bag'), *args]
    with open(log, 'w') as out, rosutil.running(cmd, rosutil.ros_test_env(domain),
                                                stdout=out, stderr=subprocess.STDOUT) as proc:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline and (proc.poll() is None
                                               or len(listener.got) < expected):
            executor.spin_once(timeout_sec=0.01)
            if proc.poll() is not None and len(listener.got) >= expected:
                break
        for _ in range(20):  # anything still in flight beyond the expected count
            executor.spin_once(timeout_sec=0.01)
        assert proc.wait(timeout=10) == 0, log.read_text()
    return log.read_text()


def _check_decoded(rows, got, remap=None):
    remap = remap or {}
    by_topic = {}
    for topic, data, _ in got:
        by_topic.setdefault(topic, []).append(data)
    for topic in {r[0] for r in rows}:
        sent = [make_message(topic, i) for t, i, _ in rows if t == topic]
        received = [deserialize_message(d, CLASSES[topic])
                    for d in by_topic.get(remap.get(topic, topic), [])]
        assert len(received) == len(sent), topic
        for expected_msg, decoded in zip(sent, received):
            assert_same(expected_msg, decoded)


#: Rate-1 timing bounds, measured on this 2-core machine while other jobs ran (load
#: average 1.5-2.5): the receive-time spacing matches the recorded log-time spacing with a
#: median error of 0.15-1.2 ms, but CPU contention stalls the player now and then by 10 to
#: 120 ms (a bare ``time.sleep`` schedule in a plain process shows 18-48 ms worst lateness
#: at the same time), after which the absolute schedule catches up. So the checks are
#: robust ones: the median spacing error, and the slope of a Theil-Sen fit of receive time
#: against log time (1 at rate 1; a rate off by 5 % gives 0.95 or 1.05), plus a loose bound
#: on the worst offset (a player that does not wait at all is off by about 1 s).
MEDIAN_SPACING_ERROR_NS = 2 * MS
SLOPE_TOLERANCE = 0.02
MAX_OFFSET_NS = 300 * MS


def theil_sen_slope(pairs, min_gap):
    """Return the median slope over all point pairs at least ``min_gap`` apart in x."""
    slopes = [(y1 - y0) / (x1 - x0) for k, (x0, y0) in enumerate(pairs)
              for x1, y1 in pairs[k + 1:] if x1 - x0 >= min_gap]
    return statistics.median(slopes)


def test_player_rate_1_reproduces_recorded_spacing(tmp_path, monkeypatch):
    rows = make_player_bag(tmp_path / 'bag')
    with ros_node(63, monkeypatch) as (node, executor):
        listener = Listener(node, ['/tip_state', '/height_setpoint', '/particle_pose'])
        play(tmp_path, 63, executor, listener, len(rows), '--rate', '1',
             '--wait-subscribers', '1', '--delay', '0.5')
    _check_decoded(rows, listener.got)
    # Message identity -> recorded log time; received in the order of the log times.
    log_of = {(t, i): log for t, i, log in rows}
    order = []
    for topic, data, recv in listener.got:
        stamp = deserialize_message(data, CLASSES[topic]).header.stamp.sec - 10
        order.append((log_of[(topic, stamp)], recv))
    order.sort(key=lambda pair: pair[1])
    logs = [p[0] for p in order]
    assert logs == sorted(logs)
    spacing = [abs((r1 - r0) - (l1 - l0)) for (l0, r0), (l1, r1) in zip(order, order[1:])]
    slope = theil_sen_slope(order, 200 * MS)
    offsets = [(r - order[0][1]) - (log - order[0][0]) for log, r in order]
    centre = statistics.median(offsets)
    worst = max(abs(o - centre) for o in offsets)
    print(f'rate 1: spacing error median {statistics.median(spacing) / 1e6:.3f} ms, max '
          f'{max(spacing) / 1e6:.3f} ms; slope {slope:.4f}; worst offset {worst / 1e6:.3f} '
          f'ms over {(logs[-1] - logs[0]) / 1e9:.2f} s')
    assert statistics.median(spacing) < MEDIAN_SPACING_ERROR_NS
    assert abs(slope - 1.0) < SLOPE_TOLERANCE
    assert worst < MAX_OFFSET_NS
    # /clock carries recorded log times, never going back.
    clocks = [c.clock.sec * 10**9 + c.clock.nanosec for c in listener.clock]
    assert clocks and set(clocks) <= {r[2] for r in rows} and clocks == sorted(clocks)


def test_player_rate_0_with_start_offset_is_fast_and_lossless(tmp_path, monkeypatch):
    rows = make_player_bag(tmp_path / 'bag')
    begin = min(r[2] for r in rows) + 500 * MS
    kept = [r for r in rows if r[2] >= begin]
    with ros_node(64, monkeypatch) as (node, executor):
        listener = Listener(node, ['/tip_state', '/height_setpoint', '/particle_pose'])
        play(tmp_path, 64, executor, listener, len(kept), '--rate', '0',
             '--start-offset', '0.5', '--wait-subscribers', '1')
    _check_decoded(kept, listener.got)
    recv = [g[2] for g in listener.got]
    assert max(recv) - min(recv) < 0.5 * (kept[-1][2] - kept[0][2])


def test_player_topic_selection_and_remap(tmp_path, monkeypatch):
    rows = make_player_bag(tmp_path / 'bag')
    chosen = [r for r in rows if r[0] in ('/tip_state', '/particle_pose')]
    with ros_node(65, monkeypatch) as (node, executor):
        listener = Listener(node, ['/replay/tip_state', '/particle_pose', '/tip_state',
                                   '/height_setpoint'])
        play(tmp_path, 65, executor, listener, len(chosen), '--rate', '0',
             '--topics', '/tip_state', '/particle_pose',
             '--remap', '/tip_state:=/replay/tip_state', '--wait-subscribers', '1')
    assert {g[0] for g in listener.got} == {'/replay/tip_state', '/particle_pose'}
    CLASSES['/replay/tip_state'] = JointState
    try:
        _check_decoded(chosen, listener.got, remap={'/tip_state': '/replay/tip_state'})
    finally:
        del CLASSES['/replay/tip_state']


def test_player_loop_until_sigint(tmp_path, monkeypatch):
    with BagWriter(tmp_path / 'bag') as writer:
        writer.add_topic('/tip_state', TYPES['/tip_state'])
        for i in range(5):
            writer.write('/tip_state', serialize_message(make_message('/tip_state', i)),
                         T0 + i * MS, T0 + i * MS)
    log = tmp_path / 'player.log'
    cmd = [sys.executable, '-m', 'afm_ros.nodes.player_node', str(tmp_path / 'bag'),
           '--loop', '--rate', '1', '--wait-subscribers', '1']
    with ros_node(66, monkeypatch) as (node, executor):
        listener = Listener(node, ['/tip_state'])
        with open(log, 'w') as out, rosutil.running(cmd, rosutil.ros_test_env(66), stdout=out,
                                                    stderr=subprocess.STDOUT) as proc:
            deadline = time.monotonic() + 30
            while len(listener.got) < 15 and time.monotonic() < deadline:
                executor.spin_once(timeout_sec=0.01)
            assert stop(proc, signal.SIGINT) == 0, log.read_text()
    assert len(listener.got) >= 15
    stamps = [deserialize_message(d, JointState).header.stamp.sec - 10
              for _, d, _ in listener.got[:15]]
    assert stamps == list(range(5)) * 3


@pytest.mark.parametrize('args, needle', [
    (['{tmp}/nowhere'], 'no such file or folder'),
    (['{tmp}'], 'is not a bag'),
    (['{bag}', '--topics', '/nope'], 'unknown topic /nope'),
    (['{bag}', '--remap', '/tip_state=/x'], 'bad remap'),
    (['{bag}', '--rate', '-1'], '--rate must be >= 0'),
])
def test_player_bad_input(tmp_path, args, needle):
    (tmp_path / 'empty').mkdir()
    make_player_bag(tmp_path / 'bag')
    argv = [a.format(tmp=tmp_path / 'empty', bag=tmp_path / 'bag') for a in args]
    result = subprocess.run([sys.executable, '-m', 'afm_ros.nodes.player_node', *argv],
                            capture_output=True, text=True, env=rosutil.ros_test_env(67),
                            timeout=60)
    assert result.returncode == 1
    assert result.stderr.startswith('error: ') and needle in result.stderr, result.stderr
    assert 'Traceback' not in result.stderr + result.stdout


#: Ticks of the lockstep replay test: issue 16 item 4 lost answers from 251 ticks on.
LOCKSTEP_TICKS = 2001


def make_tick_bag(path, n):
    """Write a bag of ``n`` ticks (1 us apart): the inputs a controller answers."""
    us = 1000
    with BagWriter(path) as writer:
        for topic in ('/tip_state', '/particle_state', '/height_setpoint'):
            writer.add_topic(topic, TYPES[topic])
        for k in range(n):
            t, log = k * us, T0 + k * 10 * us
            z = -1e-9 * (k % 7)  # a state that changes, so every answer is computed anew
            msgs = (('/height_setpoint', convert.point_msg(t, 7.68e-8)),
                    ('/tip_state', convert.tip_state_msg(t, np.array(
                        [0.0, z, 0.0, 0.0, 0.0, 0.0, 0.0]), 5e-5 * t * 1e-9, 5e-5)),
                    ('/particle_state', convert.joint_state('/particle_state', t,
                                                            (0.0, 0.0), (0.0, 0.0))))
            for i, (topic, msg) in enumerate(msgs):
                writer.write(topic, serialize_message(msg), log + i, log + i)


@pytest.mark.slow
def test_player_lockstep_replays_every_tick_to_a_real_controller(tmp_path, monkeypatch):
    """Every tick of a long bag is answered before the player ends (no outrun queue)."""
    make_tick_bag(tmp_path / 'bag', LOCKSTEP_TICKS)
    overlay = tmp_path / 'no_record.yaml'
    overlay.write_text(yaml.safe_dump({'/**': {'ros__parameters': {
        'workcell': {'record': False}}}}))
    env = rosutil.ros_test_env(100)
    ctrl_log = tmp_path / 'controller.log'
    ctrl = [sys.executable, '-m', 'afm_ros.nodes.controller_node', '--ros-args',
            '--params-file', str(rosutil.REPO_ROOT / 'config' / 'default.yaml'),
            '--params-file', str(overlay)]
    with ros_node(100, monkeypatch) as (node, executor), \
            open(ctrl_log, 'w') as out, \
            rosutil.running(ctrl, env, stdout=out, stderr=subprocess.STDOUT) as proc:
        answers = set()
        # Deeper than the bag: this process may take its messages late, none is replaced.
        deep = profile_for_topic('/piezo_force')
        deep.depth = 2 * LOCKSTEP_TICKS
        sub = node.create_subscription(
            WrenchStamped, '/piezo_force',
            lambda m: answers.add(convert.stamp_ns(m.header.stamp)), deep)
        _wait_for_line(ctrl_log, 'ready', proc, timeout=60)
        # This observer must know the controller before the replay: a match seconds late (a
        # missed discovery announcement, seen in CI) lost every answer the controller's
        # history no longer held, and the test failed without a defect of the player.
        rosutil.wait_until(lambda: sub.get_publisher_count() >= 1, 30,
                           what='the /piezo_force publisher')
        log = tmp_path / 'player.log'
        cmd = [sys.executable, '-m', 'afm_ros.nodes.player_node', str(tmp_path / 'bag'),
               '--rate', '0', '--wait-subscribers', '1', '--delay', '0.5',
               '--answers', '/piezo_force', '--window', '32']
        start = time.monotonic()
        with open(log, 'w') as pout, rosutil.running(cmd, env, stdout=pout,
                                                     stderr=subprocess.STDOUT) as player:
            while player.poll() is None and time.monotonic() - start < 100:
                executor.spin_once(timeout_sec=0.01)
        took = time.monotonic() - start
        assert player.returncode == 0, log.read_text()
        # When the player ends, the controller has answered every tick: the player waited.
        assert f'{LOCKSTEP_TICKS} ticks answered on /piezo_force' in log.read_text()
        deadline = time.monotonic() + 10
        while len(answers) < LOCKSTEP_TICKS and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.01)
        assert proc.poll() is None, ctrl_log.read_text()
    assert answers == {k * 1000 for k in range(LOCKSTEP_TICKS)}
    print(f'lockstep replay of {LOCKSTEP_TICKS} ticks: {took:.1f} s')


def test_player_lockstep_without_answers_fails_naming_the_tick(tmp_path):
    make_tick_bag(tmp_path / 'bag', 5)
    env = rosutil.ros_test_env(101)
    result = subprocess.run([sys.executable, '-m', 'afm_ros.nodes.player_node',
                             str(tmp_path / 'bag'), '--rate', '0', '--answers', '/piezo_force',
                             '--window', '2', '--answer-timeout', '1.0'],
                            env=env, capture_output=True, text=True, timeout=60)
    assert result.returncode == 1, result.stdout + result.stderr
    assert 'error: no answer on /piezo_force for 1.0 s: 0 of 2 published ticks answered; ' \
        'first unanswered t=0 ns' in result.stderr, result.stderr
    assert 'Traceback' not in result.stderr


def test_recorder_records_a_default_qos_outside_publisher_once(tmp_path, monkeypatch):
    """Record a default-QoS (volatile) outside writer of a contract topic, and our own."""
    with ros_node(102, monkeypatch) as (node, executor), \
            recorder(tmp_path, 102) as (proc, bag, log):
        outside = node.create_publisher(WrenchStamped, '/piezo_force', 10)  # volatile
        own = node.create_publisher(WrenchStamped, '/piezo_force',
                                    profile_for_topic('/piezo_force'))
        # The recorder adapts: a volatile subscription of its own for the outside writer.
        rosutil.wait_until(lambda: outside.get_subscription_count() >= 1
                           and own.get_subscription_count() >= 1, 20,
                           what='the recorder matching both writers')
        time.sleep(0.5)  # the recorder's side of the volatile match
        for i in range(30):
            outside.publish(make_message('/piezo_force', i))
            own.publish(make_message('/piezo_force', 100 + i))
            time.sleep(0.002)
        for pub in (outside, own):
            assert pub.wait_for_all_acked(Duration(seconds=10))
        assert stop(proc, signal.SIGINT) == 0, log.read_text()
    stamps = sorted(convert.stamp_ns(deserialize_message(m.data, WrenchStamped).header.stamp)
                    for m in reader.read_messages(bag, ['/piezo_force']))
    expected = sorted(convert.stamp_ns(make_message('/piezo_force', i).header.stamp)
                      for i in list(range(30)) + list(range(100, 130)))
    assert stamps == expected  # each once: the two subscriptions split the writers
    assert 'recording it through a reliable, volatile subscription' in log.read_text()
    # Both writers' offered profiles are stored, not the contract's alone.
    offered = reader.bag_info(bag).topics['/piezo_force'].offered_qos_profiles
    assert sorted((q['reliability'], q['durability']) for q in offered) == [
        ('reliable', 'transient_local'), ('reliable', 'volatile')]


def test_recorder_wait_for_holds_the_contract_until_the_topic_is_matched(tmp_path,
                                                                         monkeypatch):
    """
    ``--wait-for``: no contract subscription before the topic's publisher is matched.

    The workcell's nodes wait for the recorder's contract subscriptions before tick 0, so a
    view's first message, sent once the run starts, is in the bag: here the test node plays
    the plant (it sends the extra topic's first message as soon as the recorder subscribes
    ``/tip_state``) and the view (the extra topic's volatile, reliable publisher).
    """
    config = tmp_path / 'run_config.yaml'
    config.write_text(CONFIG_TEXT)
    log = tmp_path / 'recorder.log'
    cmd = [sys.executable, '-m', 'afm_ros.nodes.recorder_node', '--output',
           str(tmp_path / 'bag'), '--config', str(config), '--wait-for', '/view/extra']
    with ros_node(68, monkeypatch) as (node, executor), \
            open(log, 'w') as out, rosutil.running(cmd, rosutil.ros_test_env(68), stdout=out,
                                                   stderr=subprocess.STDOUT) as proc:
        # Held: the warning names the topic waited for, and nothing of the contract is
        # subscribed meanwhile.
        _wait_for_line(log, 'waiting for publishers of /view/extra', proc, timeout=20)
        assert node.count_subscribers('/tip_state') == 0, log.read_text()
        assert 'recorder ready' not in log.read_text()
        view = node.create_publisher(PointStamped, '/view/extra', 10)  # volatile, reliable
        plant = node.create_publisher(JointState, '/tip_state', profile_for_topic('/tip_state'))
        rosutil.wait_until(lambda: plant.get_subscription_count() >= 1, 20,
                           what='the recorder subscribing /tip_state once /view/extra is matched')
        view.publish(make_message('/height_setpoint', 7))  # at once: no sleep for the match
        plant.publish(make_message('/tip_state', 7))
        for pub in (view, plant):
            assert pub.wait_for_all_acked(Duration(seconds=10))
        _wait_for_line(log, 'recorder ready', proc)
        assert stop(proc, signal.SIGINT) == 0, log.read_text()
    info = reader.bag_info(tmp_path / 'bag')
    assert info.topics['/view/extra'].message_count == 1
    assert info.topics['/view/extra'].type == 'geometry_msgs/msg/PointStamped'
    assert info.topics['/tip_state'].message_count == 1
    got = [deserialize_message(m.data, PointStamped)
           for m in reader.read_messages(tmp_path / 'bag', ['/view/extra'])]
    assert_same(got[0], make_message('/height_setpoint', 7))


def test_recorder_logs_a_late_sample_in_stamp_order(tmp_path, monkeypatch):
    """A sample received after later-stamped ones (a repair) is logged in stamp order."""
    order = [i for i in range(40) if i not in (10, 11)]
    order[20:20] = [10, 11]  # received ten samples late
    with ros_node(103, monkeypatch) as (node, _), recorder(tmp_path, 103) as (proc, bag, log):
        pub = node.create_publisher(JointState, '/tip_state', profile_for_topic('/tip_state'))
        rosutil.wait_until(lambda: pub.get_subscription_count() >= 1, 20, what='recorder')
        for i in order:
            pub.publish(make_message('/tip_state', i))
            time.sleep(0.002)
        assert pub.wait_for_all_acked(Duration(seconds=10))
        assert stop(proc, signal.SIGINT) == 0, log.read_text()
    msgs = list(reader.read_messages(bag, ['/tip_state']))
    stamps = [convert.stamp_ns(deserialize_message(m.data, JointState).header.stamp)
              for m in msgs]
    assert stamps == sorted(stamps) and len(stamps) == 40
    late = {convert.stamp_ns(make_message('/tip_state', i).header.stamp) for i in (10, 11)}
    for m, s in zip(msgs, stamps):
        if s not in late:  # at their receive time: after they were sent
            assert m.log_time_ns >= m.publish_time_ns
    # The late ones sit between their neighbours (stamps 9 and 12) in log time.
    times = [m.log_time_ns for m in msgs]
    assert times == sorted(times)


def _hog(seconds):
    """Start a process that keeps one core busy for ``seconds`` (the CPU load of a test)."""
    return subprocess.Popen([sys.executable, '-c', 'import time\nend = time.monotonic() + '
                             f'{seconds}\nwhile time.monotonic() < end:\n    pass'])


def _ranges(values):
    """Return sorted ints ``values`` as 'a-b' runs (a readable list of missing messages)."""
    runs = []
    for v in values:
        if runs and v == runs[-1][1] + 1:
            runs[-1][1] = v
        else:
            runs.append([v, v])
    return ', '.join(f'{a}-{b}' if a != b else f'{a}' for a, b in runs)


@pytest.mark.slow
def test_recorder_bag_is_in_stamp_order_under_cpu_load(tmp_path, monkeypatch):
    """A burst on three stamped topics with both cores busy: complete, in stamp order."""
    topics = ['/tip_state', '/piezo_force', '/height_setpoint']
    hogs = []
    try:
        with ros_node(105, monkeypatch) as (node, _), \
                recorder(tmp_path, 105) as (proc, bag, log):
            hogs = [_hog(30), _hog(30)]
            sent = publish(node, topics, 2000)
            assert stop(proc, signal.SIGINT) == 0, log.read_text()
    finally:
        for hog in hogs:
            hog.kill()
            hog.wait()
    sent_stamps = {t: [convert.stamp_ns(m.header.stamp) for m in sent[t]] for t in topics}
    last = dict.fromkeys(topics, -1)
    counts = dict.fromkeys(topics, 0)
    stamps = {t: set() for t in topics}
    for msg in reader.read_messages(bag, topics):
        t_ns = header_stamp_ns(msg.data)
        assert t_ns > last[msg.topic], f'{msg.topic}: stamp {t_ns} after {last[msg.topic]}'
        last[msg.topic] = t_ns
        counts[msg.topic] += 1
        stamps[msg.topic].add(t_ns)
    missing = {t: _ranges([i for i, s in enumerate(sent_stamps[t]) if s not in stamps[t]])
               for t in topics}
    assert counts == dict.fromkeys(topics, 2000), f'messages missing (index): {missing}'

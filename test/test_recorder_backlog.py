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
A recorder whose Python is starved keeps a backlog deeper than the writers' history.

On a loaded machine the recorder's main thread can go seconds without a take (3.9 s in a
composed recorded run) while the middleware's threads go on receiving. The samples then
wait in the recorder's queues (its readers acknowledge them, so the writers' history of
1000 does not cover them); the recorder must hold more than that, and its drain at stop
must write every one. Here the recorder node runs in the test process and is not spun
while a publisher process sends 2500 stamped messages on each of three contract topics;
then it drains and closes, and the bag must hold every message, once, in stamp order.
"""
import contextlib
import sys

import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
import rosutil

from afm_ros.bag import reader
from afm_ros.bag.decode import header_stamp_ns
from afm_ros.bag.writer import BagWriter
from afm_ros.nodes import recorder_node
from afm_ros.topics import QOS, topic

pytestmark = [pytest.mark.ros, pytest.mark.timeout(120)]

TOPICS = ['/tip_state', '/piezo_force', '/height_setpoint']
#: Messages per topic sent while the recorder is not spun: more than the writers keep.
COUNT = 2500

PUBLISHER = r"""
import sys, time
import rclpy
from rclpy.duration import Duration
from geometry_msgs.msg import PointStamped, WrenchStamped
from sensor_msgs.msg import JointState
from afm_ros.nodes.qos import profile_for_topic
count = int(sys.argv[1])
classes = {'/tip_state': JointState, '/piezo_force': WrenchStamped,
           '/height_setpoint': PointStamped}
rclpy.init()
node = rclpy.create_node('backlog_publisher')
pubs = {t: node.create_publisher(c, t, profile_for_topic(t)) for t, c in classes.items()}
end = time.monotonic() + 30
while any(p.get_subscription_count() < 1 for p in pubs.values()):
    assert time.monotonic() < end, 'no recorder'
    time.sleep(0.05)
for k in range(count):
    for name, pub in pubs.items():
        msg = classes[name]()
        msg.header.stamp.sec, msg.header.stamp.nanosec = 1, 1000 * (k + 1)
        if name == '/tip_state':
            msg.name, msg.position = ['a', 'b', 'c'], [float(k), 0.0, 1.0]
        pub.publish(msg)
    if k == 0:  # two-sided match: the recorder's reader has the first sample
        for pub in pubs.values():
            assert pub.wait_for_all_acked(Duration(seconds=10))
    time.sleep(0.0005)  # ~1000 ticks/s, the composed workcell's rate
for pub in pubs.values():
    assert pub.wait_for_all_acked(Duration(seconds=20))
print('published', flush=True)
"""


@contextlib.contextmanager
def recorder_in_process(domain, monkeypatch, path):
    """Yield (node, executor) of a RecorderNode of TOPICS writing ``path``, in this process."""
    monkeypatch.setenv('ROS_DOMAIN_ID', str(rosutil.run_domain(domain)))
    monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    monkeypatch.delenv('ROS_LOCALHOST_ONLY', raising=False)
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=rosutil.run_domain(domain))
    writers = []

    def open_writer(_ns):
        writers.append(BagWriter(path))
        return writers[0]

    node = recorder_node.RecorderNode(open_writer, TOPICS, context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    try:
        yield node, executor
    finally:
        if writers:
            writers[0].close()
        executor.shutdown()
        node.destroy_node()
        context.try_shutdown()


@pytest.mark.slow
def test_starved_recorder_keeps_and_drains_a_backlog_deeper_than_the_writers(
        tmp_path, monkeypatch):
    depth = QOS[topic('/tip_state').qos][2]
    assert all(QOS[topic(t).qos][2] == depth for t in TOPICS)
    assert COUNT > depth  # the writers' history alone could not cover the stall
    assert recorder_node.DEPTH >= COUNT
    bag = tmp_path / 'bag'
    log = tmp_path / 'publisher.log'
    with recorder_in_process(106, monkeypatch, bag) as (node, executor):
        with open(log, 'w') as out, \
                rosutil.running([sys.executable, '-c', PUBLISHER, str(COUNT)],
                                rosutil.ros_test_env(106), stdout=out,
                                stderr=out) as proc:
            # Not spun (a starved main thread) while the publisher sends; the middleware's
            # own threads receive and acknowledge.
            rosutil.wait_until(lambda: proc.poll() is not None, 90, what='the publisher')
            assert proc.returncode == 0, log.read_text()
        assert node.received == 0  # nothing was taken during the stall
        recorder_node._drain(executor, node)
        node.register_all()
        assert node.largest_take > depth  # the backlog was deeper than the writers keep
        assert node.skipped == 0
    counts = dict.fromkeys(TOPICS, 0)
    last = dict.fromkeys(TOPICS, 1_000_000_000)  # stamps 1 s + 1 us per tick
    for msg in reader.read_messages(bag, TOPICS):
        stamp = header_stamp_ns(msg.data)
        assert stamp == last[msg.topic] + 1000, (msg.topic, stamp, last[msg.topic])
        last[msg.topic] = stamp
        counts[msg.topic] += 1
    assert counts == dict.fromkeys(TOPICS, COUNT)

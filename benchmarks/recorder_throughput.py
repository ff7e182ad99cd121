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
How many messages per second the recorder can take and write: its per-message cost.

One process: a publisher node sends ``--ticks`` ticks of the contract's per-tick topics
(contract QoS; JointStates with the workcell's channel counts; no ``/plant/substeps``)
while the recorder node is not spun; the messages wait in its queues. Then one
``take_waiting`` takes and writes them all into a bag; the CPU time per message and the
rate are printed, per round::

    round 1: 9000 messages, 12.2 us/message CPU (82000 messages/s), wall 0.17 s

The composed workcell sends ~9 messages per tick at ~650-800 ticks/s (~6000-7000
messages/s); the recorder's share of a core is that rate times the cost printed here.
Run::

    source scripts/env.sh && python benchmarks/recorder_throughput.py [--ticks 1000] \
        [--rounds 3]
"""
import argparse
import os
from pathlib import Path
import sys
import tempfile
import time

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def _message(cls, topic: str, k: int):
    msg = cls()
    if topic == '/clock':
        msg.clock.nanosec = 1000 * k
        return msg
    msg.header.stamp.nanosec = 1000 * k
    if cls.__name__ == 'JointState':
        from afm_ros.topics import CHANNELS
        names = [name for name, _ in CHANNELS.get(topic, (('a', ''), ('b', ''), ('c', '')))]
        msg.name = names
        msg.position = [float(i) for i in range(len(names))]
        msg.velocity = [float(i) for i in range(len(names))]
    return msg


def one_round(ticks: int, folder: str) -> tuple[int, float, float]:
    """Return (messages, CPU seconds, wall seconds) of one take of ``ticks`` ticks."""
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    from afm_ros.bag.writer import BagWriter
    from afm_ros.nodes import recorder_node
    from afm_ros.nodes.convert import message_class
    from afm_ros.nodes.qos import profile_for_topic
    from afm_ros.topics import TOPICS

    assert ticks <= recorder_node.DEPTH, 'the queues hold DEPTH messages per topic'
    context = rclpy.Context()
    rclpy.init(context=context)
    topics = [t for t in TOPICS if t.name != '/plant/substeps']
    writers = []

    def open_writer(_ns):
        writers.append(BagWriter(Path(folder) / f'bag_{len(os.listdir(folder))}'))
        return writers[0]

    rec = recorder_node.RecorderNode(open_writer, [t.name for t in topics], context=context)
    pub_node = rclpy.create_node('throughput_publisher', context=context)
    pubs = {t.name: pub_node.create_publisher(message_class(t.type), t.name,
                                              profile_for_topic(t.name)) for t in topics}
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(pub_node)
    end = time.monotonic() + 20
    while any(p.get_subscription_count() < 1 for p in pubs.values()):
        assert time.monotonic() < end, 'the recorder did not match'
        executor.spin_once(timeout_sec=0.05)
    batches = [[(pubs[t.name], _message(pubs[t.name].msg_type, t.name, k)) for t in topics]
               for k in range(1, ticks + 1)]
    for batch in batches:
        for pub, msg in batch:
            pub.publish(msg)
    for pub in pubs.values():
        pub.wait_for_all_acked(rclpy.duration.Duration(seconds=10))
    cpu, wall = time.process_time(), time.perf_counter()
    rec.take_waiting()
    cpu, wall = time.process_time() - cpu, time.perf_counter() - wall
    count = rec.received
    writers[0].close()
    executor.shutdown()
    rec.destroy_node()
    pub_node.destroy_node()
    context.try_shutdown()
    return count, cpu, wall


def main() -> None:
    """Run the rounds and print one line each."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--ticks', type=int, default=1000)
    parser.add_argument('--rounds', type=int, default=3)
    opts = parser.parse_args()
    with tempfile.TemporaryDirectory() as folder:
        for r in range(1, opts.rounds + 1):
            count, cpu, wall = one_round(opts.ticks, folder)
            print(f'round {r}: {count} messages, {cpu / count * 1e6:.1f} us/message CPU '
                  f'({count / cpu:.0f} messages/s), wall {wall:.2f} s', flush=True)


if __name__ == '__main__':
    main()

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
Record workcell topics into a rosbag2-compatible MCAP bag (``ros2 bag record`` in rclpy).

Subscriptions are raw (CDR bytes, no deserialization); ``log_time`` is the middleware's
receive time and ``publish_time`` the source timestamp (both system time, ns), as rosbag2
does. With the ROS parameter ``use_sim_time:=true`` the receive time is read from the node
clock instead (rosbag2's ``--use-sim-time``): sim time at receipt, 0 before the first
``/clock``. SIGINT and SIGTERM finalize the bag; see :mod:`afm_ros.bag.writer` for what a
SIGKILL leaves. Logs ``recorder ready`` once every subscription exists.

``--wait-for T ...`` records topics outside the contract (any type, found in the graph)
from their first message: the contract's topics are subscribed only once each T has a
matched publisher. The workcell's nodes wait for the recorder's contract subscriptions
before tick 0 (``workcell.record``), so what T's publisher sends about the run reaches the
bag whole. ``workcell --viz`` records the view's topics so (:data:`afm_ros.topics.VIEWS`).

QoS adapts to the writers, as ``ros2 bag record`` does: a contract topic is subscribed with
the contract's profile (reliable, transient local: it matches the workcell's writers and
gets the samples they sent before the match completed); a writer that profile cannot match
(volatile, as rclpy's default ``create_publisher(..., 10)``, or best effort) is recorded
through a second, volatile subscription of its reliability that keeps only that writer's
messages (by publisher GID), so every writer is recorded exactly once. Log times increase
with the stamps per topic (:mod:`afm_ros.bag.order`). A topic's channel is registered at
its first message, with the profiles its publishers offer as discovery reports them (what
``ros2 bag record`` stores: history ``unknown``, depth 0); a topic without messages is
registered at close.

Losses: the queues hold :data:`DEPTH` messages per topic, so a recorder starved of CPU
falls behind by that much before it loses one; at stop it takes every queued message,
however many (progress printed every :data:`DRAIN_PROGRESS` s). The closing line counts
the samples the writers' sequence numbers skipped (lost before the bag: a queue overflow,
or a sample the writer no longer held when the recorder asked for its repair, which Fast
DDS also reports as lost) and the most messages one take found queued.

Progress: the counts written per contract topic go out on ``recorder/progress`` of the
namespace recorded (:data:`afm_ros.topics.PROGRESS`), when
:mod:`afm_ros.nodes.record_progress` says, for the plant's backpressure
(``workcell.record_lead``).

Usage: ``recorder_node [--output PATH] [--topics T ...] [--wait-for T ...]
[--compression none|zstd] [--config FILE] [--ros-args ...]``.
"""
from __future__ import annotations

import argparse
from datetime import datetime
import functools
from pathlib import Path
import sys
import time
from typing import Any, Callable, Sequence

import rclpy
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.executors import SingleThreadedExecutor
from rclpy.logging import get_logger
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from rclpy.utilities import remove_ros_args
from sensor_msgs.msg import JointState

from afm_ros.bag import BagError
from afm_ros.bag.decode import header_stamp_ns
from afm_ros.bag.names import to_bag
from afm_ros.bag.order import StampOrder
from afm_ros.bag.writer import BagWriter, parse_config, qos_dict
from afm_ros.nodes.background import memory_line, reset_peak_memory
from afm_ros.nodes.convert import message_class
from afm_ros.nodes.qos import profile_for_topic, profile_to_dict, serves
from afm_ros.nodes.record_progress import IDLE_SPIN, ProgressReports
from afm_ros.nodes.runtime import stop_on_signals
from afm_ros.topics import namespace, PROGRESS_DEPTH, progress_name, QOS, resolve, TOPICS

#: Subscription queue depth (KEEP_LAST; history is not part of QoS matching): the
#: recorder must never be the reason a message is lost. Its reader acknowledges every
#: sample it stores, so a writer never waits for it; what a recorder starved of CPU can
#: fall behind is this many samples per topic. 1000 (~1.3 s of the composed workcell's
#: ticks) lost 7-9 % of the plant's messages in composed recorded runs of 46000 periods
#: at load 3-5 on 2 cores: the recorder went up to 3.9 s without a take. Not deeper than
#: Fast DDS's default resource limit of 5000 samples per reader, which rmw keeps: a reader
#: of depth 10000 that was not read lost 4700 of 12000 samples in one test and made the
#: writer's publish fail in another; 4000 and 5000 lost none. 4000: ~5 s of the composed
#: workcell's ticks; a full queue of small messages held ~4 MB more in the same test.
DEPTH = 4000
FLUSH_PERIOD = 0.25
DISCOVERY_PERIOD = 0.5
#: Seconds between the discovery checks while ``--wait-for`` holds the contract's topics
#: (the workcell's start-up waits for them).
HELD_PERIOD = 0.05
#: Seconds the recorder sleeps after handling a wake-up, so the next one finds a batch.
#: Each executor wake-up costs ~0.15 ms of CPU (the wait set is rebuilt); the workcell
#: sends ~10 messages per tick, spread over it, and the recorder shares 2 cores with the
#: lockstep. A batch of 5 ms is ~1 message per topic, far below the queues' DEPTH, and
#: ``log_time`` is the middleware's receive time, which batching does not change (with
#: ``use_sim_time`` it is the clock at the take: no batching then).
BATCH_PERIOD = 0.005
#: Seconds between the progress lines of a long drain at stop.
DRAIN_PROGRESS = 1.0


def _gid(value: Any) -> bytes:
    """Return a publisher GID (endpoint info: a list of ints; message info: a dict) as bytes."""
    if isinstance(value, dict):
        value = value.get('data', b'')
    return bytes(value or b'')


class RecorderNode(Node):
    """Subscribe (raw) to the given topics and append every message to ``writer``."""

    def __init__(self, open_writer: Callable[[str], BagWriter], topics: list[str],
                 ns: str | None = None, context: Any = None,
                 wait_for: Sequence[str] = ()) -> None:
        super().__init__('recorder_node', context=context)
        # The namespace of the workcell recorded: ``ns``, else this node's own. Opened once
        # it is known: the configuration the writer stores names it.
        ns = namespace(self.get_namespace() if ns is None else ns)
        self.writer = open_writer(ns)
        # Full names, as ``ros2 bag record`` stores them: the contract's relative names
        # resolved in this node's namespace (``/cell1/tip_state``); ``topics`` may name
        # contract topics by contract name (``/tip_state``) and others by full name.
        self.contract = {resolve(t.name, ns): t for t in TOPICS}
        self.pending = list(dict.fromkeys(to_bag(t, ns) for t in [*topics, *wait_for]))
        #: Topics recorded from the run's first message (``--wait-for``): the contract's
        #: topics are subscribed only once each of these has a matched publisher, and the
        #: workcell's nodes wait for the recorder's contract subscriptions before tick 0.
        self.awaited = list(dict.fromkeys(to_bag(t, ns) for t in wait_for))
        self.received = 0
        #: Messages written per contract topic subscribed (by contract name), reported on
        #: ``recorder/progress`` in the namespace recorded (the plant's backpressure).
        self.recorded: dict[str, int] = {}
        #: When the counts go out (:mod:`afm_ros.nodes.record_progress`), and the contract
        #: names they are reported under, in the order subscribed.
        self.reports = ProgressReports()
        self._progress_names: list[str] = []
        self._progress = self.create_publisher(
            JointState, progress_name(ns),
            QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=PROGRESS_DEPTH,
                       reliability=ReliabilityPolicy.RELIABLE,
                       durability=DurabilityPolicy.VOLATILE))
        #: Samples the publication sequence numbers of a writer skipped before they reached
        #: the recorder (lost upstream of the bag), and the losses the middleware reported.
        self.skipped = 0
        self.reported_lost = 0
        #: The most messages one take found queued on one subscription (up to DEPTH).
        self.largest_take = 0
        self._last_seq: dict[tuple[str, bytes], int] = {}
        #: Per subscribed topic: its type and the offered profiles to store if no publisher
        #: is in the graph when its channel is registered; registered: in the writer.
        self._types: dict[str, tuple[str, list[dict[str, Any]]]] = {}
        self._registered: set[str] = set()
        self._sim_time = False
        #: The stop's time (ns, system clock; set by the drain) and the messages received
        #: before it that were taken since: the drain goes on while some are taken.
        self.stop_ns: int | None = None
        self.backlog_taken = 0
        self._subs: dict[str, Any] = {}
        self._qos: dict[str, QoSProfile] = {}
        #: Per topic: publisher GID -> the subscription that records it (None: primary).
        self._writers: dict[str, dict[bytes, str | None]] = {}
        #: (topic, reliability name) -> volatile subscription for writers the primary misses.
        self._fallbacks: dict[tuple[str, str], Any] = {}
        self._publisher_counts: dict[str, int] = {}
        self.order = StampOrder()
        self._announced = False
        self._last_warning = time.monotonic()
        self.create_timer(FLUSH_PERIOD, self.writer.flush_if_due)
        self._discovery = self.create_timer(
            HELD_PERIOD if self.awaited else DISCOVERY_PERIOD, self._subscribe_known)
        self._subscribe_known()

    def held(self) -> list[str]:
        """Return the awaited topics (``--wait-for``) without a matched publisher yet."""
        return [t for t in self.awaited
                if t in self.pending or self._subs[t].get_publisher_count() == 0]

    def _subscribe_known(self) -> None:
        discovered = dict(self.get_topic_names_and_types())
        for topic in [t for t in self.pending if t not in self.contract and t in discovered]:
            self._subscribe_discovered(topic, discovered[topic])
        held = self.held()
        for topic in [t for t in self.pending if t in self.contract and not held]:
            entry = self.contract[topic]
            # What the contract's publishers offer (the profiles stored, unless the graph
            # shows the real ones when the first message comes).
            self._subscribe(topic, entry.type, profile_for_topic(entry.name),
                            [qos_dict(*QOS[entry.qos])])
        if self.pending and time.monotonic() - self._last_warning > 5.0:
            self._last_warning = time.monotonic()
            why = f" (--wait-for: the workcell's topics are subscribed after {', '.join(held)})" \
                if held else ''
            self.get_logger().warning(
                f'waiting for publishers of {", ".join(held or self.pending)}{why}')
        if self.awaited and not held and self._discovery.timer_period_ns != \
                int(DISCOVERY_PERIOD * 1e9):
            self._discovery.timer_period_ns = int(DISCOVERY_PERIOD * 1e9)
        if not self.pending and not self._announced:
            self._announce()
        for topic in self._subs:
            count = self.count_publishers(topic)
            if count != self._publisher_counts.get(topic):
                self._publisher_counts[topic] = count
                self._adapt(topic)

    def _subscribe_discovered(self, topic: str, types: list[str]) -> None:
        if len(types) != 1:
            self.get_logger().error(f'{topic} has several types {types}; not recorded')
            self.pending.remove(topic)
            return
        offered = [info.qos_profile for info in self.get_publishers_info_by_topic(topic)]
        # rosbag2's adaptation: the strongest request every publisher can serve.
        best_effort = any(p.reliability == ReliabilityPolicy.BEST_EFFORT for p in offered)
        volatile = any(p.durability != DurabilityPolicy.TRANSIENT_LOCAL for p in offered)
        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                         reliability=ReliabilityPolicy.BEST_EFFORT if best_effort
                         else ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.VOLATILE if volatile or not offered
                         else DurabilityPolicy.TRANSIENT_LOCAL)
        self._subscribe(topic, types[0], qos, [profile_to_dict(p) for p in offered])

    def _subscribe(self, topic: str, msgtype: str, offered: QoSProfile,
                   offered_dicts: list[dict[str, Any]]) -> None:
        # Same reliability and durability as the publishers offer: a reliable reader would
        # not match a best-effort writer, and a transient-local reader gets the samples a
        # writer sent before this reader had matched it (Fast DDS drops those for a
        # volatile reader); a transient-local writer's history thus reaches the bag once.
        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=DEPTH,
                         reliability=offered.reliability, durability=offered.durability)
        self._types[topic] = (msgtype, offered_dicts)
        events = SubscriptionEventCallbacks(
            incompatible_qos=lambda _event, t=topic: self._adapt(t),
            message_lost=self._on_lost)
        self._qos[topic] = qos
        self._writers[topic] = {}
        self._subs[topic] = self.create_subscription(
            message_class(msgtype), topic, functools.partial(self._on_message, topic), qos,
            raw=True, event_callbacks=events)
        self.pending.remove(topic)
        if topic in self.contract:
            self._progress_names.append(self.contract[topic].name)
        self._adapt(topic)

    def _adapt(self, topic: str) -> None:
        """Give each writer of ``topic`` the primary subscription finds incompatible its own."""
        known = self._writers[topic]
        for info in self.get_publishers_info_by_topic(topic):
            gid = _gid(info.endpoint_gid)
            if gid in known:
                continue
            offered = info.qos_profile
            if serves(offered, self._qos[topic]):
                known[gid] = None
                continue
            kind = offered.reliability.name.lower()
            if (topic, kind) not in self._fallbacks:
                qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=DEPTH,
                                 reliability=offered.reliability,
                                 durability=DurabilityPolicy.VOLATILE)
                self._fallbacks[topic, kind] = self.create_subscription(
                    self._subs[topic].msg_type, topic,
                    functools.partial(self._on_fallback, topic, kind), qos, raw=True)
            known[gid] = kind
            self.get_logger().info(
                f'{topic}: a publisher offers {kind}, {offered.durability.name.lower()}; '
                f'recording it through a {kind}, volatile subscription')

    def register(self, topic: str, received: bool = True) -> None:
        """
        Register ``topic``'s channel with what its publishers offer, as rosbag2 stores it.

        Called at the topic's first message (its publisher is known by then) and, for a
        topic that got none, at close (``received=False``). The profiles are the graph's,
        one per publisher, what ``ros2 bag record`` stores (discovery carries no history:
        ``unknown``, depth 0). With no publisher in the graph: the profiles known at
        subscription (a discovered topic's publishers'; the contract's, for a contract
        topic whose message came before its publisher's discovery), or none for a contract
        topic without a message.
        """
        msgtype, known = self._types[topic]
        offered = [profile_to_dict(info.qos_profile)
                   for info in self.get_publishers_info_by_topic(topic)]
        if not offered and (received or topic not in self.contract):
            offered = known
        self.writer.add_topic(topic, msgtype, offered)
        self._registered.add(topic)

    def register_all(self) -> None:
        """Register the subscribed topics that got no message: the bag lists every one."""
        for topic in self._types:
            if topic not in self._registered:
                self.register(topic, received=False)

    def _on_lost(self, info: Any) -> None:
        self.reported_lost += int(info.total_count_change)

    def _on_fallback(self, topic: str, kind: str, data: bytes, info: Any) -> None:
        self._sim_time = self.get_clock().ros_time_is_active
        self._accept(topic, kind, data, info)
        self.take_waiting()

    def _accept(self, topic: str, kind: str, data: bytes, info: Any) -> None:
        """Record a fallback subscription's message if its writer is assigned to it."""
        gid = _gid(info.get('publisher_gid'))
        if gid not in self._writers[topic]:
            self._adapt(topic)  # a writer the graph had not shown yet
        if self._writers[topic].get(gid) == kind:
            self._record(topic, data, info)

    def unreported(self) -> bool:
        """Whether messages were written since the last report on ``recorder/progress``."""
        return self.reports.unreported(self.received)

    def report_progress(self, idle: bool = True) -> bool:
        """
        Publish the counts written per contract topic, when due; return whether it did.

        When: :meth:`ProgressReports.due`. Every subscribed contract topic is named (0
        before its first message).
        """
        now = time.monotonic()
        counts = [self.recorded.get(name, 0) for name in self._progress_names]
        if not self.reports.due(now, counts, idle):
            return False
        msg = JointState(name=self._progress_names, position=[float(n) for n in counts])
        msg.header.stamp = self.get_clock().now().to_msg()
        self._progress.publish(msg)
        self.reports.sent(now, counts, self.received)
        return True

    def _announce(self) -> None:
        self._announced = True
        log = self.get_logger()
        log.info(f'recording {len(self._subs)} topics to {self.writer.path}')
        log.info('recorder ready')
        reset_peak_memory()  # the exit figure is then the run's own peak
        log.info(f'ready {memory_line()}')

    def _on_message(self, topic: str, data: bytes, info: Any) -> None:
        self._sim_time = self.get_clock().ros_time_is_active
        self._record(topic, data, info)
        self.take_waiting()

    def take_waiting(self) -> None:
        """
        Take every message already queued on any subscription, without the executor.

        The executor dispatches one message per wait (about 100-200 us each in rclpy); a
        direct take costs a fraction of that, so bursts do not overflow the queues. Order
        across topics does not matter: readers order by ``log_time``. rclpy (9.1) has no
        public take on a Subscription, so this goes through its handle, as the executor's
        own take does.
        """
        self._sim_time = self.get_clock().ros_time_is_active
        for topic, sub in self._subs.items():
            taken = None
            for n in range(DEPTH):  # noqa: B007  (n: the count taken, after the loop)
                with sub.handle:
                    taken = sub.handle.take_message(sub.msg_type, True)
                if taken is None:
                    break
                self._record(topic, *taken)
            if taken is not None:
                n = DEPTH
            if n > self.largest_take:
                self.largest_take = n
        for (topic, kind), sub in self._fallbacks.items():
            for _ in range(DEPTH):
                with sub.handle:
                    taken = sub.handle.take_message(sub.msg_type, True)
                if taken is None:
                    break
                self._accept(topic, kind, *taken)

    def _record(self, topic: str, data: bytes, info: Any) -> None:
        if topic not in self._registered:
            self.register(topic)
            self._sim_time = self.get_clock().ros_time_is_active
        if self._sim_time:
            log_time = self.get_clock().now().nanoseconds
        else:
            log_time = info['received_timestamp'] or time.time_ns()
        seq = info['publication_sequence_number']
        if seq is not None:  # None: the rmw does not number its samples
            key = (topic, _gid(info['publisher_gid']))
            last = self._last_seq.get(key)
            if last is not None and seq > last + 1:
                self.skipped += seq - last - 1
            if last is None or seq > last:
                self._last_seq[key] = seq
        if topic in self.contract:  # every contract message starts with its stamp
            try:
                stamp = header_stamp_ns(data)
            except BagError:
                stamp = None  # too short to hold a stamp: logged at its receive time
            if stamp is not None:
                log_time = self.order.log_time(topic, stamp, log_time, info['source_timestamp'])
        self.writer.write(topic, data, log_time, info['source_timestamp'])
        self.received += 1
        if topic in self.contract:
            name = self.contract[topic].name
            self.recorded[name] = self.recorded.get(name, 0) + 1
        if self.stop_ns is not None and (info['received_timestamp'] or 0) < self.stop_ns:
            self.backlog_taken += 1


def with_namespace(config: str | None, ns: str) -> str | None:
    """
    Return the run configuration ``config`` with the recorder's namespace ``ns`` stored.

    The bag readers map ``ns``'s topics back to the contract's names by it
    (:mod:`afm_ros.bag.names`); a configuration that names a namespace keeps its own; the
    root namespace is not written (a bag without one reads as before).
    """
    if config is None or namespace(ns) == '/' or 'namespace' in parse_config(config, 'config'):
        return config
    return config.rstrip('\n') + f'\nnamespace: {namespace(ns)}\n'


def read_config_file(path: str) -> str:
    """Return the YAML text of a configuration file; BagError unless it is a mapping."""
    try:
        text = Path(path).read_text(encoding='utf-8')
    except OSError as exc:
        raise BagError(f'cannot read configuration {path}: {exc.strerror}') from None
    parse_config(text, f'configuration {path}')
    return text


def build_parser() -> argparse.ArgumentParser:
    """Return the argument parser (ROS arguments are removed before parsing)."""
    parser = argparse.ArgumentParser(prog='recorder_node', description=__doc__.splitlines()[0])
    parser.add_argument('--output', help='bag folder to create (default bags/afm_<time>)')
    parser.add_argument('--topics', nargs='+', help='topics to record (default: contract)')
    parser.add_argument('--compression', choices=('none', 'zstd'), default='none')
    parser.add_argument('--config', help='YAML file stored in the bag as run configuration')
    parser.add_argument('--namespace', default=None, metavar='NS',
                        help="record the contract's topics of namespace NS (/NS/tip_state...; "
                        "default: the node's own, -r __ns:=/NS). The launcher keeps its "
                        'recorder in the root namespace, where the plant looks for it, '
                        'as ros2 bag record records any namespace from /rosbag2_recorder')
    parser.add_argument('--wait-for', nargs='+', default=[], metavar='TOPIC',
                        help='record TOPIC (full name, any type) from the first message: '
                        "subscribe the workcell's topics, which the workcell's nodes wait "
                        'for before tick 0, only once each TOPIC has a matched publisher '
                        '(workcell --viz: the markers and diagnostics of its view)')
    parser.add_argument('--chunk-size', type=int, default=None,
                        help='bytes per chunk (default: the writer default, 64 KiB)')
    return parser


def _drain(executor: SingleThreadedExecutor, node: RecorderNode,
           progress: float = DRAIN_PROGRESS) -> None:
    """
    Take every message delivered to the subscriptions before closing, however many.

    The publishers' stop waited until the recorder acknowledged their samples, which it
    does once they are in its queues (up to :data:`DEPTH` per topic), not once written: a
    recorder that fell behind still holds them. Each round takes every queued message
    directly, then lets the executor run once (a fallback subscription's first message, a
    discovery timer); the drain ends after three rounds in a row found nothing received
    before the stop, so a publisher that goes on does not keep it open. A single idle spin
    is no sign of an empty queue: the executor may have run a timer instead (a stopped
    recorder lost the last 11 of 2000 acknowledged messages of a burst that way). A drain
    longer than ``progress`` seconds logs its progress every ``progress`` seconds.
    """
    start = time.monotonic()
    first, shown = node.received, start
    node.stop_ns = time.time_ns()
    idle = 0
    while idle < 3:
        before = node.backlog_taken
        node.take_waiting()
        executor.spin_once(timeout_sec=0.02)
        idle = idle + 1 if node.backlog_taken == before else 0
        if time.monotonic() - shown >= progress:
            shown = time.monotonic()
            node.get_logger().info(f'recorder draining: {node.received - first} messages '
                                   f'taken in {shown - start:.1f} s')
    if shown != start:
        node.get_logger().info(f'recorder drained {node.received - first} messages in '
                               f'{time.monotonic() - start:.1f} s')


def main(args: list[str] | None = None) -> int:
    """Run the recorder until SIGINT or SIGTERM; return the exit status."""
    argv = sys.argv if args is None else args
    opts = build_parser().parse_args(remove_ros_args(argv)[1:])
    # Own handlers, so that a signal never interrupts a write halfway through a chunk.
    stop = stop_on_signals()
    try:
        config = None if opts.config is None else read_config_file(opts.config)
        output = opts.output or f'bags/afm_{datetime.now():%Y_%m_%d-%H_%M_%S}'
        topics = opts.topics or [t.name for t in TOPICS]
        kwargs = {} if opts.chunk_size is None else {'chunk_size': opts.chunk_size}
    except BagError as exc:
        print(f'error: {exc}', file=sys.stderr)
        return 1
    opened: list[BagWriter] = []

    def open_writer(ns: str) -> BagWriter:
        opened.append(BagWriter(output, compression=opts.compression,
                                config=with_namespace(config, ns), **kwargs))
        return opened[0]

    node = None
    # The node's logger (its name; the console and, while the node lives, /rosout).
    log = get_logger('recorder_node')
    try:
        rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
        node = RecorderNode(open_writer, topics, opts.namespace, wait_for=opts.wait_for)
        executor = SingleThreadedExecutor()
        executor.add_node(node)
        while not stop:
            before = node.received
            executor.spin_once(timeout_sec=IDLE_SPIN if node.unreported() else 0.1)
            node.report_progress(idle=node.received == before)
            # Not under sim time, where log_time is the clock at the take.
            if node.received != before and not node.get_clock().ros_time_is_active:
                time.sleep(BATCH_PERIOD)
        _drain(executor, node)
        node.register_all()
        return 0
    except BagError as exc:
        print(f'error: {exc}', file=sys.stderr)
        return 1
    finally:
        if opened:
            opened[0].close()
            count = node.received if node is not None else 0
            lost = '' if node is None else (
                f'; {node.skipped} skipped by the writers sequence numbers, '
                f'{node.reported_lost} reported lost, at most {node.largest_take} queued')
            log.info(f'recorder closed {opened[0].path} ({count} messages{lost})')
        log.info(f'exit {memory_line()}')
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    sys.exit(main())

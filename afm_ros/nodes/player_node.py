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
Replay a bag: republish its CDR bytes on their topics with the recorded timing.

Messages are published in ``log_time`` order, message k at ``wall_0 + (log_time_k -
t_begin) / rate`` with ``t_begin`` the bag's first ``log_time`` plus ``--start-offset``;
``--rate 0`` publishes as fast as possible; then every publisher keeps at least
:data:`FAST_DEPTH` samples, so that a reliable subscriber with a deep queue loses nothing
(a depth-1 writer would replace samples not yet acknowledged). Before exiting, the player
waits (bounded) until reliable subscribers acknowledged every sample.
``/clock`` carries the recorded ``log_time`` of each message before it is published, unless
the bag's own ``/clock`` is replayed (then the recorded clock is what subscribers get).
Publisher QoS comes from the topic contract (by published name), else reliable depth 100.

Namespaces: the bag's contract topics (``/tip_state``, or ``/cell1/tip_state`` in a bag
recorded in ``/cell1``: :mod:`afm_ros.bag.names`) are published at their relative names
(``tip_state``), so into the namespace the player runs in (``--ros-args -r __ns:=/cell2``);
``--topics``, ``--ticks``, ``--answers`` and ``--remap`` sources take contract names or the
bag's names. Other topics keep their recorded names.

``--answers TOPIC`` plays in lockstep with a node that answers each tick (a controller:
``/piezo_force`` stamped like the ``/tip_state`` it answers): at most ``--window`` ticks
(``--ticks TOPIC`` stamps) are published ahead of the answers, and the player ends only
when every tick is answered (exit 1 naming the first unanswered tick if none comes for
``--answer-timeout`` seconds). Without it, a fast replay outruns a slow subscriber, which
then still works through its queue when the player is done.

Usage: ``player_node BAG [--rate R] [--topics T ...] [--remap /a:=/b ...]
[--start-offset S] [--loop] [--wait-subscribers N] [--wait-timeout S] [--delay S]
[--answers TOPIC [--ticks TOPIC] [--window N] [--answer-timeout S]] [--ros-args ...]``.
"""
from __future__ import annotations

import argparse
import sys
import time
from typing import Any

import rclpy
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from rclpy.utilities import remove_ros_args
from rosgraph_msgs.msg import Clock

from afm_ros.bag import BagError, reader
from afm_ros.bag.decode import header_stamp_ns
from afm_ros.bag.names import bag_namespace, to_bag
from afm_ros.nodes.convert import message_class, stamp
from afm_ros.nodes.qos import profile_for_topic
from afm_ros.nodes.runtime import stop_on_signals
from afm_ros.topics import contract_name, ros_name, TOPICS

#: The player's own clock (relative, like the contract's: into the player's namespace).
CLOCK_TOPIC = 'clock'
FAST_DEPTH = 1000
#: Bound of the final wait for acknowledgements: a deep Fast DDS writer's heartbeat period
#: is 3 s, and acknowledgements come after a heartbeat.
ACK_TIMEOUT = Duration(seconds=5.0)
#: Ticks published ahead of the answers in lockstep (``--window``). Below the subscribers'
#: queue depth (the contract's 1000), so none overflows, and above the few ticks by which a
#: tick's messages can be logged out of order, so that the lockstep cannot deadlock.
WINDOW = 64
#: Poll period of the wait for an answer (s): a tick's round trip is ~1 ms.
ANSWER_POLL = 0.0005


class Lockstep:
    """
    The ticks published and the answers received, over a raw subscription to the answers.

    Answers are taken directly from the subscription (no executor: the player's loop is
    the only consumer) and identified by their header stamp.
    """

    def __init__(self, node: Node, answers: str, ticks: str, window: int,
                 timeout: float) -> None:
        types = {t.name: t.type for t in TOPICS}
        if answers not in types:
            raise BagError(f'--answers {answers} is not a topic of the contract')
        self.ticks, self.window, self.timeout = ticks, window, timeout
        self.sub = node.create_subscription(message_class(types[answers]), ros_name(answers),
                                            lambda *_: None, profile_for_topic(answers),
                                            raw=True)
        self.answers = answers
        self.sent = 0
        self.open: set[int] = set()  # published ticks not answered yet
        # Answers to ticks not (yet) published: strays, kept so a later tick is not awaited
        # in vain. Memory stays bounded by the window, not by the length of the bag.
        self.early: set[int] = set()

    def take(self) -> None:
        """Take every answer already queued."""
        while True:
            with self.sub.handle:
                taken = self.sub.handle.take_message(self.sub.msg_type, True)
            if taken is None:
                return
            t_ns = header_stamp_ns(taken[0])
            if t_ns in self.open:
                self.open.remove(t_ns)
            else:
                self.early.add(t_ns)

    def published(self, topic: str, data: bytes) -> None:
        """Note a published message; a tick's stamp is then awaited."""
        if topic == self.ticks:
            t_ns = header_stamp_ns(data)
            self.sent += 1
            if t_ns in self.early:
                self.early.remove(t_ns)
            else:
                self.open.add(t_ns)

    def wait(self, limit: int, stop: list[int]) -> None:
        """Wait until at most ``limit`` ticks are unanswered; BagError if answers stop."""
        self.take()
        last, before = time.monotonic(), len(self.open)
        while len(self.open) > limit and not stop:
            time.sleep(ANSWER_POLL)
            self.take()
            if len(self.open) < before:
                last, before = time.monotonic(), len(self.open)
            elif time.monotonic() - last > self.timeout:
                raise BagError(
                    f'no answer on {self.answers} for {self.timeout} s: '
                    f'{self.sent - len(self.open)} of {self.sent} published ticks answered; '
                    f'first unanswered t={min(self.open)} ns')


def split_remap_args(argv: list[str]) -> tuple[list[str], list[str]]:
    """
    Return ``(argv without --remap items, the items)``.

    ``from:=to`` outside ``--ros-args`` is rcl's deprecated remap syntax, which
    ``remove_ros_args`` would swallow and ``rclpy.init`` apply, so the player takes its
    ``--remap`` items out of the command line first.
    """
    rest: list[str] = []
    items: list[str] = []
    in_ros_args = collecting = False
    for arg in argv:
        if in_ros_args:
            in_ros_args = arg != '--'
            rest.append(arg)
        elif arg == '--ros-args':
            in_ros_args, collecting = True, False
            rest.append(arg)
        elif arg == '--remap':
            collecting = True
        elif arg.startswith('--remap='):
            items.append(arg.partition('=')[2])
            collecting = False
        elif collecting and not arg.startswith('-'):
            items.append(arg)
        else:
            collecting = False
            rest.append(arg)
    return rest, items


def contract_key(published: str) -> str:
    """Return the contract name a published name stands for (``tip_state``: ``/tip_state``)."""
    return published if published.startswith('/') else '/' + published


def parse_remaps(items: list[str], topics: list[str], ns: str = '/') -> dict[str, str]:
    """
    Return ``{bag topic: published topic}`` from ``/a:=/b`` items; BagError if bad.

    Without an item, a contract topic of the bag's namespace ``ns`` is published at its
    relative name, any other topic at its recorded name; a source may be a contract name.
    """
    remap = {}
    for t in topics:
        key = contract_name(t, ns)
        remap[t] = ros_name(key) if key in _CONTRACT else t
    for item in items:
        source, sep, target = item.partition(':=')
        if not sep or not source.startswith('/') or not target.startswith('/'):
            raise BagError(f'bad remap {item!r}; expected /from:=/to')
        source = to_bag(source, ns)
        if source not in remap:
            raise BagError(f'cannot remap {source}: not among the played topics '
                           f'({", ".join(topics)})')
        remap[source] = target
    return remap


_CONTRACT = frozenset(t.name for t in TOPICS)


class PlayerNode(Node):
    """Publishers for the played topics (and ``/clock``) and the timed replay loop."""

    def __init__(self, types: dict[str, str], remap: dict[str, str], fast: bool) -> None:
        super().__init__('player_node')
        self.lockstep: Lockstep | None = None
        self.remap = remap
        self.pubs: dict[str, Any] = {}
        self.reliable: set[str] = set()
        for topic, target in remap.items():
            qos = profile_for_topic(contract_key(target))
            if fast:
                qos.depth = max(qos.depth, FAST_DEPTH)
            self.pubs[topic] = self.create_publisher(message_class(types[topic]), target, qos)
            if qos.reliability == ReliabilityPolicy.RELIABLE:
                self.reliable.add(topic)
        self.clock_pub = None
        if contract_key(CLOCK_TOPIC) not in {contract_key(t) for t in remap.values()}:
            self.clock_pub = self.create_publisher(Clock, CLOCK_TOPIC,
                                                   profile_for_topic(contract_key(CLOCK_TOPIC)))
        self.published = 0

    def wait_for_subscribers(self, count: int, timeout: float, stop: list[int]) -> bool:
        """Wait until every publisher has ``count`` subscribers; False on timeout."""
        deadline = time.monotonic() + timeout
        while not stop:
            short = [self.remap[t] for t, p in self.pubs.items()
                     if p.get_subscription_count() < count]
            if not short:
                return True
            if time.monotonic() > deadline:
                self.get_logger().warning(f'fewer than {count} subscribers on '
                                          f'{", ".join(short)} after {timeout} s; playing '
                                          f'anyway')
                return False
            time.sleep(0.02)
        return False

    def play(self, path: str, topics: list[str], rate: float, offset_ns: int,
             stop: list[int]) -> None:
        """Play the bag once (until it ends or ``stop`` is non-empty)."""
        first, _ = reader.time_range(path)
        begin = first + offset_ns
        wall0 = time.monotonic_ns()
        last_clock = None
        for msg in reader.read_messages(path, topics):
            if stop:
                return
            if msg.log_time_ns < begin:
                continue
            if rate > 0:
                target = wall0 + (msg.log_time_ns - begin) / rate
                while not stop:
                    remaining = (target - time.monotonic_ns()) / 1e9
                    if remaining <= 0:
                        break
                    time.sleep(min(remaining, 0.05))
            if self.clock_pub is not None and msg.log_time_ns != last_clock:
                self.clock_pub.publish(Clock(clock=stamp(msg.log_time_ns)))
                last_clock = msg.log_time_ns
            if self.lockstep is not None and msg.topic == self.lockstep.ticks:
                # Before a new tick: the answers may lag by at most the window.
                self.lockstep.wait(self.lockstep.window - 1, stop)
            self.pubs[msg.topic].publish(msg.data)
            self.published += 1
            if self.lockstep is not None:
                self.lockstep.published(msg.topic, msg.data)
        if self.lockstep is not None:
            self.lockstep.wait(0, stop)

    def wait_delivered(self) -> None:
        """Wait (bounded) until reliable subscribers hold every sample, before exiting."""
        for topic in self.reliable:
            self.pubs[topic].wait_for_all_acked(ACK_TIMEOUT)


def build_parser() -> argparse.ArgumentParser:
    """Return the argument parser (ROS arguments are removed before parsing)."""
    parser = argparse.ArgumentParser(prog='player_node', description=__doc__.splitlines()[0])
    parser.add_argument('bag', help='bag folder or .mcap file')
    parser.add_argument('--rate', type=float, default=1.0,
                        help='playback rate; 0 = as fast as possible (default 1)')
    parser.add_argument('--topics', nargs='+', help='topics to play (default: all)')
    parser.add_argument('--remap', nargs='+', default=[], metavar='/FROM:=/TO',
                        help='publish bag topic FROM on TO (taken out before rclpy sees it)')
    parser.add_argument('--start-offset', type=float, default=0.0, metavar='SECONDS',
                        help='skip this much of the bag from its start')
    parser.add_argument('--loop', action='store_true', help='play again and again')
    parser.add_argument('--wait-subscribers', type=int, default=0, metavar='N',
                        help='before playing, wait until each topic has N subscribers')
    parser.add_argument('--wait-timeout', type=float, default=10.0, metavar='SECONDS',
                        help='bound of --wait-subscribers (default 10 s)')
    parser.add_argument('--delay', type=float, default=0.0, metavar='SECONDS',
                        help='sleep before playing (after --wait-subscribers), so that the '
                        'subscribers also finish matching the player')
    parser.add_argument('--answers', metavar='TOPIC', default=None,
                        help='lockstep: wait for the answer on TOPIC (stamped like the tick) '
                        'to each tick of --ticks, at most --window ticks ahead')
    parser.add_argument('--ticks', metavar='TOPIC', default='/tip_state',
                        help='the played topic whose stamps are the ticks (default /tip_state)')
    parser.add_argument('--window', type=int, default=WINDOW, metavar='N',
                        help=f'ticks published ahead of the answers (default {WINDOW})')
    parser.add_argument('--answer-timeout', type=float, default=30.0, metavar='SECONDS',
                        help='fail when no answer comes for this long (default 30 s)')
    return parser


def _check(opts: argparse.Namespace) -> tuple[dict[str, str], list[str], dict[str, str]]:
    if opts.rate < 0:
        raise BagError(f'--rate must be >= 0, got {opts.rate}')
    if opts.start_offset < 0:
        raise BagError(f'--start-offset must be >= 0, got {opts.start_offset}')
    if opts.wait_subscribers < 0:
        raise BagError('--wait-subscribers must be >= 0')
    if opts.delay < 0:
        raise BagError(f'--delay must be >= 0, got {opts.delay}')
    if opts.window < 1:
        raise BagError(f'--window must be >= 1, got {opts.window}')
    if opts.answer_timeout <= 0:
        raise BagError(f'--answer-timeout must be > 0, got {opts.answer_timeout}')
    if opts.answers is not None and opts.loop:
        raise BagError('--answers and --loop exclude each other (a tick is answered once)')
    types = reader.topics(opts.bag)
    ns = bag_namespace(opts.bag, types)
    # The bag's names from here on: /tip_state is /cell1/tip_state in a bag of /cell1.
    selected = list(dict.fromkeys(to_bag(t, ns) for t in opts.topics)) if opts.topics \
        else sorted(types)
    reader.check_topics(selected, types, opts.bag)
    opts.ticks = to_bag(opts.ticks, ns)
    if opts.answers is not None and opts.ticks not in selected:
        raise BagError(f'--ticks {opts.ticks} is not among the played topics '
                       f'({", ".join(selected)})')
    return types, selected, parse_remaps(opts.remap, selected, ns)


def main(args: list[str] | None = None) -> int:
    """Play a bag; return the exit status."""
    argv, remaps = split_remap_args(list(sys.argv if args is None else args))
    opts = build_parser().parse_args(remove_ros_args(argv)[1:])
    opts.remap = remaps
    stop = stop_on_signals()
    try:
        types, selected, remap = _check(opts)
    except BagError as exc:
        print(f'error: {exc}', file=sys.stderr)
        return 1
    node = None
    try:
        rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
        node = PlayerNode(types, remap, fast=opts.rate == 0)
        if opts.answers is not None:
            node.lockstep = Lockstep(node, opts.answers, opts.ticks, opts.window,
                                     opts.answer_timeout)
        if opts.wait_subscribers:
            node.wait_for_subscribers(opts.wait_subscribers, opts.wait_timeout, stop)
        deadline = time.monotonic() + opts.delay
        while not stop and time.monotonic() < deadline:
            time.sleep(0.01)
        node.get_logger().info('player ready')
        offset_ns = int(round(opts.start_offset * 1e9))
        while not stop:
            node.play(opts.bag, selected, opts.rate, offset_ns, stop)
            if not opts.loop:
                break
        node.wait_delivered()
        answered = '' if node.lockstep is None else \
            f', {node.lockstep.sent} ticks answered on {node.lockstep.answers}'
        node.get_logger().info(f'player done ({node.published} messages{answered})')
        return 0
    except BagError as exc:
        print(f'error: {exc}', file=sys.stderr)
        return 1
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()


if __name__ == '__main__':
    sys.exit(main())

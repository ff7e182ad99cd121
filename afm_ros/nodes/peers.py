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
Lockstep peers: found by their role in the ROS graph, told apart by publisher GID.

A peer is a node by what it does, not by its name (an outside controller has any name):
the controller publishes ``/piezo_force`` and subscribes ``/tip_state``; the trajectory
node publishes ``/stage_velocity`` and subscribes ``/tip_state``. ``ros2 topic echo
/tip_state`` publishes neither, so it is never taken for one. Once matched, a peer's
messages are recognised by the publisher GID that rmw puts in each message's info
(:func:`subscribe_with_info`), and everything else on the topic is dropped.

The plant matches its answering peers once, at start-up (:class:`PlantPeers`); the
controller identifies the senders of its inputs as their messages come
(:class:`InputPeers`), since it outlives a run (a replay, a restarted plant).
"""
from __future__ import annotations

from collections import deque
from dataclasses import dataclass
import math
import time
from typing import Any, Callable

from rclpy.node import Node
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.subscription import Subscription

from afm_ros.nodes import local_delivery
from afm_ros.nodes.wire import Codec, WireError
from afm_ros.topics import ros_name

#: Wall seconds between two log lines of one kind (:class:`RateLimitedLog`).
LOG_INTERVAL = 2.0
#: The node name rmw gives an endpoint whose node it does not know yet (the node's
#: announcement on ros_discovery_info comes after the endpoint's own discovery).
UNKNOWN_NODE = '_NODE_NAME_UNKNOWN_'


@dataclass(frozen=True)
class Endpoint:
    """One publisher in the graph: its node and its GID (bytes of rmw_gid_t.data)."""

    node: str
    gid: bytes


def node_key(namespace: str, name: str) -> str:
    """Return the fully qualified node name (``/ns/name``)."""
    return f'{namespace.rstrip("/")}/{name}'


def role_publishers(node: Node, publishes: str, subscribes: str) -> list[Endpoint]:
    """
    Return the publishers of ``publishes`` whose node also subscribes ``subscribes``.

    The graph is this participant's view (discovery may still be under way); a node's
    own endpoints are included, so the caller's node must not play the role itself. A
    best-effort publisher is left out: the lockstep's reliable readers never match it.
    """
    readers = subscriber_nodes(node, subscribes)
    found = []
    for info in node.get_publishers_info_by_topic(publishes):
        key = node_key(info.node_namespace, info.node_name)
        if info.qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT:
            continue
        if key in readers and info.node_name != UNKNOWN_NODE:
            found.append(Endpoint(key, bytes(info.endpoint_gid)))
    return found


def subscriber_nodes(node: Node, topic: str) -> set[str]:
    """
    Return the fully qualified names of the nodes that subscribe ``topic``.

    Endpoints whose node is not known yet are left out: two of them would otherwise
    look like one node (e.g. a stranger's publisher and the plant's reader).
    """
    return {node_key(s.node_namespace, s.node_name)
            for s in node.get_subscriptions_info_by_topic(topic)
            if s.node_name != UNKNOWN_NODE}


def readers_matched(node: Node, pub: Any) -> bool:
    """
    Tell whether ``pub`` has matched every reader of its topic that this node discovered.

    A reader seen in the graph but not yet matched by the writer would miss what is
    published now: a volatile reader gets only what the writer sends after the match.
    """
    return pub.get_subscription_count() >= len(
        node.get_subscriptions_info_by_topic(pub.topic_name))


def publisher_gid(info: dict | None) -> bytes | None:
    """Return the publisher GID of a message's info (rclpy ``MessageInfo``), if any."""
    gid = (info or {}).get('publisher_gid')
    return None if gid is None else bytes(gid['data'])


def subscribe_with_info(node: Node, msg_type: Any, topic: str,
                        callback: Callable[[Any, dict | None], None], qos: QoSProfile,
                        codec: Codec | None = None, **kwargs: Any) -> Subscription:
    """
    Create a subscription whose ``callback(msg, info)`` gets each message's info.

    Both executors: rclpy's Python executors call a message-info callback as
    ``callback(msg, info)``; the EventsExecutor of this rclpy (9.1) passes the
    ``(msg, info)`` tuple as one argument instead (a two-argument callback then fails
    with "SystemError: null argument to internal routine"). The wrapper takes either
    form, and the subscription is marked as wanting the info by hand, since the
    signature check of ``Subscription.callback`` would take a one-argument wrapper for
    a message-only callback.

    ``codec`` (an :class:`afm_ros.nodes.wire.Codec`): the subscription is raw and the
    callback gets ``codec.decode(bytes)`` (~40 us less per message than rclpy's typed
    take); bytes that do not decode are logged (at most every 5 s) and dropped.

    In composed mode (:mod:`afm_ros.nodes.local_delivery`) the callback also gets what the
    process's own publishers send on the topic, handed over in process; a DDS copy of such
    a message is dropped.
    """
    delivery = local_delivery.active_for(node)

    def deliver(msg: Any, info: dict | None) -> None:
        if codec is not None:
            try:
                msg = codec.decode(msg)
            except WireError as exc:
                node.get_logger().warning(f'dropped: {exc}', throttle_duration_sec=5.0)
                return
        callback(msg, info)

    def receive(msg_or_pair: Any, info: dict | None = None) -> None:
        if info is None and isinstance(msg_or_pair, tuple):
            msg_or_pair, info = msg_or_pair
        if delivery is not None and delivery.is_local_copy(sub.topic_name,
                                                           publisher_gid(info)):
            return
        deliver(msg_or_pair, info)

    sub = node.create_subscription(msg_type, topic, receive, qos, raw=codec is not None,
                                   **kwargs)
    sub._callback_type = Subscription.CallbackType.WithMessageInfo
    if delivery is not None:
        delivery.subscribe(sub.topic_name, deliver)
    return sub


class RateLimitedLog:
    """
    Warnings of one kind at most every :data:`LOG_INTERVAL` s, with the count left out.

    A stranger flooding a topic must not flood the log (nor cost the lockstep a log
    call per message); the first of each kind is logged at once.
    """

    def __init__(self, logger: Any, interval: float = LOG_INTERVAL) -> None:
        self.logger = logger
        self.interval = interval
        self._last: dict[str, float] = {}
        self._skipped: dict[str, int] = {}
        #: Messages of each kind, logged or not.
        self.counts: dict[str, int] = {}

    def warn(self, kind: str, text: str) -> None:
        """Log ``text`` unless a ``kind`` line went out less than ``interval`` s ago."""
        self.counts[kind] = self.counts.get(kind, 0) + 1
        now = time.monotonic()
        if now - self._last.get(kind, -float('inf')) < self.interval:
            self._skipped[kind] = self._skipped.get(kind, 0) + 1
            return
        skipped = self._skipped.pop(kind, 0)
        more = f' ({skipped} more like it since the last line)' if skipped else ''
        self._last[kind] = now
        self.logger.warning(text + more)


class AnswerBox:
    """
    The answers on one lockstep topic: from the matched peer, for the ticks awaited.

    ``offer`` takes a message only from a publisher GID in :attr:`gids` (set when the
    peer is matched at start-up; until then nothing is taken) and only for a stamp in
    the ``allowed`` window the caller gives (the tick awaited, plus the ticks a peer
    that runs ahead may send); anything else is dropped and logged (rate-limited). Two
    different values for one tick from the peer are an error: neither can be trusted.
    The box holds at most the window's ticks: memory does not grow with the run.
    """

    def __init__(self, topic: str, role: str, log: RateLimitedLog) -> None:
        self.topic = topic
        self.role = role
        self.log = log
        #: GIDs of the matched peer's publishers (None: no peer matched yet).
        self.gids: frozenset[bytes] | None = None
        #: Name of the matched peer's node.
        self.peer = ''
        self.values: dict[int, float] = {}
        #: The last tick taken and its value (a repeat of it is harmless).
        self.last: tuple[int, float] | None = None

    def match(self, endpoints: list[Endpoint]) -> None:
        """Take answers from ``endpoints`` (one node's publishers of the topic) from now on."""
        self.gids = frozenset(e.gid for e in endpoints)
        self.peer = endpoints[0].node if endpoints else ''

    def offer(self, t_ns: int, value: float, gid: bytes | None,
              allowed: tuple[int, ...]) -> str | None:
        """Store ``value`` for ``t_ns`` if it is the peer's and awaited; return an error."""
        if self.gids is None or gid not in self.gids:
            who = 'before the peers were matched' if self.gids is None else (
                f'not the {self.role} matched at start-up ({self.peer})')
            kind = 'early' if self.gids is None else 'stranger'
            self.log.warn(f'{self.topic}:{kind}', f'{self.topic}: dropped a message '
                          f'stamped t={t_ns} ns from publisher {_gid_text(gid)}: {who}')
            return None
        if not math.isfinite(value):
            return (f'{self.topic} at t={t_ns} ns carries a non-finite value {value!r}; '
                    f'stopping the run')
        held = self.values.get(t_ns)
        if held is None and self.last is not None and self.last[0] == t_ns:
            held = self.last[1]
        if held is not None:
            if held != value:
                return (f'{self.topic}: two different answers for t={t_ns} ns from the '
                        f'{self.role} {self.peer} ({held!r}, then {value!r}); stopping '
                        f'the run')
            return None  # the same answer again (a writer's history resent): harmless
        if t_ns not in allowed:
            self.log.warn(f'{self.topic}:tick', f'{self.topic}: dropped an answer stamped '
                          f't={t_ns} ns from the {self.role} {self.peer}: waiting for '
                          f't={allowed[0]} ns')
            return None
        self.values[t_ns] = float(value)
        return None

    def take(self, t_ns: int) -> float:
        """Return and forget the answer for ``t_ns`` (KeyError if there is none)."""
        value = self.values.pop(t_ns)
        self.last = (t_ns, value)
        return value


def _gid_text(gid: bytes | None) -> str:
    return 'unknown' if gid is None else gid.hex()


#: Wall seconds a publisher whose node discovery named has, from its first message, to
#: turn out a peer (:class:`InputPeers`): its node's subscriptions known to discovery. Its
#: messages wait meanwhile. More than a lost announcement takes to be sent again (Fast
#: DDS's default heartbeat period is 3 s).
IDENTIFY_TIMEOUT = 10.0
#: Wall seconds between two graph look-ups for one publisher being identified (then, once
#: :data:`IDENTIFY_TIMEOUT` passed with its node still unnamed, :data:`UNNAMED_RECHECK`).
IDENTIFY_RECHECK = 0.02
UNNAMED_RECHECK = 0.5
#: Publishers being identified at once, at most (beyond, the longest waiting is forgotten).
MAX_IDENTIFYING = 16
#: Publishers remembered as strangers, at most (beyond, the oldest is forgotten: if it
#: sends again it is identified, and logged, again).
MAX_STRANGERS = 64


@dataclass
class _Identifying:
    """A publisher not identified yet, and its messages waiting for the verdict."""

    topic: str
    first_stamp: int
    first: float
    due: float
    held: deque
    #: Its node once discovery named it (and the node was not in the role then).
    node: str | None = None
    #: Logged as still unnamed after IDENTIFY_TIMEOUT.
    unnamed: bool = False


class InputPeers:
    """
    The senders of a node's inputs: its peers by role, told apart by publisher GID.

    ``roles`` maps each input topic to ``(role, listens)``: the peer's node publishes the
    topic and subscribes at least one of ``listens`` (the plant publishes /tip_state and
    subscribes /piezo_force; ``ros2 topic pub /tip_state`` subscribes nothing). A
    publisher is looked up in the graph at its first message, by GID (its node, and that
    node's subscriptions): a peer's messages are taken from then on (:meth:`admit`
    returns True). Until a publisher is identified, its messages wait (at most ``hold``
    per publisher) and the look-up is repeated (:meth:`release`, after each spin, returns
    the waiting messages of publishers identified since): discovery may name a node or
    its subscriptions after the publisher's first sample arrived. A publisher whose node
    is known but not in the role is logged once at once, naming its node and topic; if it
    still is not a peer :data:`IDENTIFY_TIMEOUT` s after its first message, it is a
    stranger: its messages are dropped, without another line. A publisher whose node
    discovery never names (no ROS node: a bare DDS writer) is logged once after that
    time and keeps waiting, never taken (a plant's first tick may wait for its peers for
    the start-up timeout). Memory is bounded (:data:`MAX_IDENTIFYING`,
    :data:`MAX_STRANGERS`, ``hold``).
    """

    def __init__(self, node: Node, roles: dict[str, tuple[str, tuple[str, ...]]],
                 logger: Any, hold: int) -> None:
        self.node = node
        self.roles = roles
        self.logger = logger
        self.hold = hold
        self.log = RateLimitedLog(logger)
        #: GIDs of each topic's publishers identified as peers.
        self.peers: dict[str, set[bytes]] = {topic: set() for topic in roles}
        #: GIDs of the strangers, with their node (insertion order: the oldest first).
        self.strangers: dict[bytes, str] = {}
        self.identifying: dict[bytes, _Identifying] = {}
        #: Messages of publishers identified as peers, not yet returned by :meth:`release`.
        self._ready: list[Any] = []
        #: Messages dropped: by stranger, plus those of publishers forgotten or unknown.
        self.dropped = 0

    def describe(self, topic: str) -> str:
        """Return the role of ``topic``'s peer, e.g. ``the plant (a node that ...)``."""
        role, listens = self.roles[topic]
        return (f'the {role} (a node that publishes {topic} and subscribes '
                f'{" or ".join(listens)})')

    def admit(self, topic: str, t_ns: int, gid: bytes | None, item: Any) -> bool:
        """
        Tell whether to take ``item`` (a message on ``topic`` stamped ``t_ns``) now.

        True: from a peer. False: dropped (a stranger's, or no GID to tell) or kept until
        its publisher is identified (:meth:`release` then returns it).
        """
        if gid in self.peers[topic]:
            return True
        if gid is None:
            self.dropped += 1
            self.log.warn(f'{topic}:no-gid', f'{topic}: dropped a message stamped '
                          f't={t_ns} ns: its info has no publisher GID to tell a peer by')
            return False
        if gid in self.strangers:
            self.dropped += 1
            return False
        now = time.monotonic()
        entry = self.identifying.get(gid)
        if entry is None:
            entry = self._identify(topic, t_ns, gid, now)
        if len(entry.held) == entry.held.maxlen:
            self.dropped += 1
        entry.held.append(item)
        if now >= entry.due:
            self._check(gid, entry, now)
        return False

    def release(self) -> list[Any]:
        """Look again at the publishers being identified; return the peers' messages kept."""
        if self.identifying:
            now = time.monotonic()
            for gid, entry in list(self.identifying.items()):
                if now >= entry.due:
                    self._check(gid, entry, now)
        ready, self._ready = self._ready, []
        return ready

    def _identify(self, topic: str, t_ns: int, gid: bytes, now: float) -> _Identifying:
        if len(self.identifying) >= MAX_IDENTIFYING:
            old_gid = next(iter(self.identifying))
            old = self.identifying.pop(old_gid)
            self.dropped += len(old.held)
            self.log.warn('forgot', f'{old.topic}: forgot {len(old.held)} messages of '
                          f'publisher {old_gid.hex()} not identified yet: '
                          f'{MAX_IDENTIFYING} publishers were being identified at once')
        entry = _Identifying(topic, t_ns, now, now, deque(maxlen=self.hold))
        self.identifying[gid] = entry
        return entry

    def _look_up(self, topic: str, gid: bytes) -> tuple[bool, str | None]:
        """Return (is a peer, its node or None while discovery does not name it)."""
        listens = self.roles[topic][1]
        for info in self.node.get_publishers_info_by_topic(ros_name(topic)):
            if bytes(info.endpoint_gid) != gid or info.node_name == UNKNOWN_NODE:
                continue
            key = node_key(info.node_namespace, info.node_name)
            return any(key in subscriber_nodes(self.node, ros_name(t)) for t in listens), key
        return False, None

    def _check(self, gid: bytes, entry: _Identifying, now: float) -> None:
        topic = entry.topic
        peer, node = self._look_up(topic, gid)
        if peer:
            del self.identifying[gid]
            self.peers[topic].add(gid)
            if entry.node is not None:
                self.logger.info(f'{topic}: publisher {gid.hex()} of {node} is '
                                 f'{self.describe(topic)} after all (discovery named its '
                                 f'subscription late): its {len(entry.held)} waiting '
                                 f'messages are taken')
            self._ready.extend(entry.held)
            return
        if node is not None and entry.node is None:
            entry.node = node
            self.logger.warning(f'{topic}: ignoring the messages of {node} (publisher '
                                f'{gid.hex()}, first stamped t={entry.first_stamp} ns): it is '
                                f'not {self.describe(topic)}')
        if now - entry.first < IDENTIFY_TIMEOUT:
            entry.due = now + IDENTIFY_RECHECK
            return
        if entry.node is None:
            if not entry.unnamed:
                entry.unnamed = True
                self.logger.warning(f'{topic}: not taking the messages of publisher '
                                    f'{gid.hex()} (first stamped t={entry.first_stamp} ns): '
                                    f'its node is still unknown after {IDENTIFY_TIMEOUT:g} '
                                    f's; they wait until discovery names '
                                    f'{self.describe(topic)}')
            entry.due = now + UNNAMED_RECHECK
            return
        del self.identifying[gid]
        self.dropped += len(entry.held)
        if len(self.strangers) >= MAX_STRANGERS:
            del self.strangers[next(iter(self.strangers))]
        self.strangers[gid] = entry.node


#: The plant's peers: (role, topic it publishes, how to start one). Each also subscribes
#: /tip_state; the answers on its topic are taken from it alone.
PLANT_PEERS = (('controller', '/piezo_force', 'start a controller, e.g. ros2 run afm_ros '
                "smc_controller --ros-args --params-file <the plant's parameters file>"),
               ('trajectory node', '/stage_velocity', 'start ros2 run afm_ros '
                "trajectory_node --ros-args --params-file <the plant's parameters file>"))
#: The controller's inputs and their peers: topic -> (role, topics one of which the peer's
#: node subscribes). The plant answers to /piezo_force; a player standing in for the plant
#: in a replay (``player_node --answers /piezo_force``) does too and also sends the set
#: height; the trajectory node subscribes /tip_state.
CONTROLLER_PEERS = {'/height_setpoint': ('trajectory node', ('/tip_state', '/piezo_force')),
                    '/particle_state': ('plant', ('/piezo_force',)),
                    '/tip_state': ('plant', ('/piezo_force',))}
#: Node name of the launcher's recorder (awaited on every topic when workcell.record).
RECORDER = '/recorder_node'


def recorder_nodes(node: Node) -> set[str]:
    """Return the node names a recorder of ``node``'s workcell has (launcher's or own ns)."""
    return {RECORDER, node_key(node.get_namespace(), 'recorder_node')}


def recorder_of(node: Node, topic: str, gid: bytes | None) -> tuple[bool, str | None]:
    """
    Return (is a recorder, its node or None) for the publisher ``gid`` of ``topic``.

    A recorder is the launcher's (:data:`RECORDER`, in the root namespace) or one started
    in ``node``'s namespace, as the plant's start-up looks for it. None: discovery does not
    name the publisher (yet).
    """
    recorders = recorder_nodes(node)
    for info in node.get_publishers_info_by_topic(topic):
        if gid is None or bytes(info.endpoint_gid) != gid or info.node_name == UNKNOWN_NODE:
            continue
        key = node_key(info.node_namespace, info.node_name)
        return key in recorders, key
    return False, None


class PlantPeers:
    """
    The plant's side of its peers: who they are, their answers, what start-up waits for.

    Peers by role (:data:`PLANT_PEERS`), not by subscriber count: ``ros2 topic echo`` on
    /tip_state is no controller.
    """

    def __init__(self, node: Node, log: RateLimitedLog) -> None:
        self.node = node
        #: Incompatible-QoS reports by topic (the start-up and watchdog lines name them).
        self.incompatible: dict[str, str] = {}
        self.answers = {topic: AnswerBox(topic, role, log) for role, topic, _ in PLANT_PEERS}

    def names(self) -> str:
        """Return the matched peers, e.g. ``controller /controller_node, ...``."""
        return ', '.join(f'{role} {self.answers[topic].peer}'
                         for role, topic, _ in PLANT_PEERS)

    def missing(self, pubs: dict[str, Any], tick_topics: tuple[str, ...],
                record: bool) -> list[str]:
        """
        Return what the run still waits for at start-up, each with what starts it.

        Matches each peer found alone in its role. Then the tick publishers (every
        publisher in ``pubs`` when recording) must have matched every reader they know of
        (the readers are volatile: a tick published before the match would be lost), and
        with ``record`` the recorder must read every topic of ``pubs``.
        """
        missing = []
        for role, topic, hint in PLANT_PEERS:
            found = role_publishers(self.node, ros_name(topic), ros_name('/tip_state'))
            box = self.answers[topic]
            if len(found) == 1:
                box.match(found)
                continue
            box.gids = None
            if not found:
                why = f'; {self.incompatible[topic]}' if topic in self.incompatible else ''
                missing.append(f'a {role} (a node that publishes {topic} and subscribes '
                               f'/tip_state): {hint}{why}')
            else:
                names = ', '.join(sorted({e.node for e in found}))
                missing.append(f'one {role}, not {len(found)} publishers of {topic} that '
                               f'subscribe /tip_state ({names}): stop all but one')
        if record:
            # The recorder: the launcher's, in the root namespace (recorder_node
            # --namespace), or one started in this node's namespace (-r __ns:=...).
            recorders = recorder_nodes(self.node)
            absent = [n for n in pubs
                      if not recorders & subscriber_nodes(self.node, ros_name(n))]
            if absent:
                missing.append(f'the recorder ({RECORDER}) on {", ".join(absent)}: the '
                               f'launcher starts it (workcell.record is true)')
        if not missing:
            late = [n for n in (pubs if record else tick_topics)
                    if not readers_matched(self.node, pubs[n])]
            if late:
                missing.append(f'the readers of {", ".join(late)} to match (discovery)')
        return missing

    def watchdog_text(self, t_ns: int, timeout: float) -> str:
        """Say which answers are missing, from whom, and whether that peer is still there."""
        missing = []
        for role, topic, _ in PLANT_PEERS:
            box = self.answers[topic]
            if t_ns in box.values:
                continue
            found = role_publishers(self.node, ros_name(topic), ros_name('/tip_state'))
            alive = {e.gid for e in found}
            state = 'still in the graph' if (box.gids or set()) & alive else 'gone from the graph'
            missing.append(f'no {topic} from the {role} {box.peer} ({state})')
            if topic in self.incompatible:
                missing.append(self.incompatible[topic])
        return (f'watchdog: {"; ".join(missing)} stamped t={t_ns} ns within {timeout} s '
                f'(wall clock)')

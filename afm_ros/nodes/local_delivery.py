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
In-process delivery between composed nodes: rclcpp's intra-process idea for rclpy.

In composed mode (:mod:`afm_ros.nodes.workcell_composed`) the plant, the controller and the
trajectory node share one process, so one DDS participant. Through DDS, each message they
send one another costs the sender and the receiver: on the 2-vCPU machine, a CDR message
published to a reader in the same participant and one in the recorder's process cost
44-71 us to publish plus 28-44 us to take, against 21-36 us to publish to the recorder's
reader alone (``benchmarks/README.md``, "Composed mode: the nodes' messages to one
another handed over in process"). rclcpp avoids
that with intra-process communication: its subscriptions ignore local publications
(``rmw_subscription_options_t.ignore_local_publications``) and the message is handed over
in process. rclpy exposes no such option, but Fast DDS has the participant-wide
equivalent: the property ``fastdds.ignore_local_endpoints`` keeps the participant's
writers from matching its own readers. The graph is unchanged (``ros2 topic info -v``
lists the composed nodes' subscriptions; the peers are found by role as before), and
every message still goes out on DDS to the recorder and any outside reader.

:class:`LocalDelivery` then does the hand-over: the composed nodes' publishers are
wrapped (:meth:`LocalDelivery.wrap`) to queue each message for the subscriptions of the
process on its topic (registered by :func:`afm_ros.nodes.peers.subscribe_with_info`),
with the message info rmw would give (the publisher's GID, by which the peers tell a
peer's message from a stranger's). The queue is drained by the shared executor's spin
(:func:`afm_ros.nodes.runtime.spin_once`), so callbacks run where they would with DDS
delivery, never inside a publish. A subscription's count of readers
(``get_subscription_count``) adds the in-process readers DDS no longer matches.

Where the property does not take effect (another RMW, a Fast DDS that ignores it), DDS
delivers the local messages as well: a DDS message from a wrapped publisher is then
dropped (its copy came in process) and counted, and the composed node logs it, so results
stay right and the log says why the run is slower.

:func:`composed_profile` writes the Fast DDS profile: the one the environment names (the
launcher's ``config/fastdds.xml``, or the user's), with the property added to its default
participant profile.
"""
from __future__ import annotations

from collections import deque
import os
from pathlib import Path
import tempfile
import time
from typing import Any, Callable
import xml.etree.ElementTree as ET

from rclpy.node import Node

#: The Fast DDS participant property that keeps a participant's writers from matching its
#: own readers (Fast DDS "ignore local endpoints").
PROPERTY = 'fastdds.ignore_local_endpoints'
#: The Fast DDS XML namespace.
XMLNS = 'http://www.eprosima.com'
#: The RMW implementations that read Fast DDS profiles ('' : the default RMW).
FAST_DDS_RMWS = ('', 'rmw_fastrtps_cpp', 'rmw_fastrtps_dynamic_cpp')

#: A receiver: the raw-subscription callback of :func:`subscribe_with_info`.
Receiver = Callable[[Any, Any], None]


class ProfileError(ValueError):
    """A Fast DDS profile file that cannot be read or extended."""


def _tag(element: ET.Element) -> str:
    return element.tag.rsplit('}', 1)[-1]


def _child(parent: ET.Element, name: str) -> ET.Element:
    """Return ``parent``'s child ``name`` (in the file's namespace), made if missing."""
    for element in parent:
        if _tag(element) == name:
            return element
    namespace = parent.tag[:-len(_tag(parent))]
    return ET.SubElement(parent, namespace + name)


def add_property(text: str) -> str:
    """
    Return Fast DDS profile XML ``text`` with :data:`PROPERTY` set in its default participant.

    The participant profile marked ``is_default_profile="true"`` gets
    ``rtps/propertiesPolicy/properties/property`` (an existing one of that name is set to
    ``true``); a file without one gets a default participant profile holding only it.
    Raises :class:`ProfileError` for text that is not XML or has no ``profiles`` element.
    """
    try:
        root = ET.fromstring(text)
    except ET.ParseError as exc:
        raise ProfileError(f'not XML: {exc}') from None
    ET.register_namespace('', XMLNS)
    profiles = root if _tag(root) == 'profiles' else next(
        (e for e in root if _tag(e) == 'profiles'), None)
    if profiles is None:
        raise ProfileError('no <profiles> element')
    participant = next((e for e in profiles if _tag(e) == 'participant'
                        and e.get('is_default_profile') == 'true'), None)
    if participant is None:
        namespace = profiles.tag[:-len(_tag(profiles))]
        participant = ET.SubElement(profiles, namespace + 'participant',
                                    profile_name='afm_ros_composed',
                                    is_default_profile='true')
    properties = _child(_child(_child(participant, 'rtps'), 'propertiesPolicy'), 'properties')
    for prop in properties:
        names = [e for e in prop if _tag(e) == 'name']
        if names and (names[0].text or '').strip() == PROPERTY:
            _child(prop, 'value').text = 'true'
            break
    else:
        prop = ET.SubElement(properties, properties.tag[:-len(_tag(properties))] + 'property')
        _child(prop, 'name').text = PROPERTY
        _child(prop, 'value').text = 'true'
    return ET.tostring(root, encoding='unicode')


def composed_profile(env: dict[str, str], folder: Path) -> tuple[str | None, str]:
    """
    Write the composed process's Fast DDS profile into ``folder``; return (path, why).

    The path is None where in-process delivery cannot be set up (``why`` says so): an RMW
    other than Fast DDS, or a profile file (``FASTDDS_DEFAULT_PROFILES_FILE``) that cannot
    be read or extended. Otherwise the file is the environment's profile (none: Fast DDS's
    defaults) with :data:`PROPERTY` added (:func:`add_property`).
    """
    rmw = env.get('RMW_IMPLEMENTATION', '')
    if rmw not in FAST_DDS_RMWS:
        return None, f'RMW_IMPLEMENTATION is {rmw}, not Fast DDS'
    source = env.get('FASTDDS_DEFAULT_PROFILES_FILE', '')
    text = f'<dds xmlns="{XMLNS}"><profiles/></dds>'
    if source:
        try:
            text = Path(source).read_text(encoding='utf-8')
        except (OSError, UnicodeDecodeError) as exc:
            return None, f'FASTDDS_DEFAULT_PROFILES_FILE {source}: {exc}'
    try:
        merged = add_property(text)
    except ProfileError as exc:
        return None, f'FASTDDS_DEFAULT_PROFILES_FILE {source}: {exc}'
    path = folder / 'fastdds_composed.xml'
    path.write_text(merged, encoding='utf-8')
    return str(path), f'{PROPERTY} added to {source or "Fast DDS defaults"}'


def enable_in_environment() -> tuple[Any, str]:
    """
    Point this process's ``FASTDDS_DEFAULT_PROFILES_FILE`` at :func:`composed_profile`'s file.

    Call before rclpy starts (Fast DDS reads the profile when it creates the participant).
    The file goes to ``ROS_LOG_DIR`` when set (the launcher's run logs: kept with the run),
    else to a temporary folder. Returns what holds the file (keep it until the process
    ends; None: not enabled) and the reason to log.
    """
    logs = os.environ.get('ROS_LOG_DIR', '')
    if logs and Path(logs).is_dir() and os.access(logs, os.W_OK):
        holder: Any = Path(logs)
        folder = holder
    else:
        holder = tempfile.TemporaryDirectory(prefix='afm_ros_composed_')
        folder = Path(holder.name)
    path, why = composed_profile(dict(os.environ), folder)
    if path is None:
        if isinstance(holder, tempfile.TemporaryDirectory):
            holder.cleanup()
        return None, why
    os.environ['FASTDDS_DEFAULT_PROFILES_FILE'] = path
    return holder, f'{why}: {path}'


class LocalPublisher:
    """A publisher that also queues each message for the process's own subscriptions."""

    def __init__(self, delivery: LocalDelivery, node: Node, publisher: Any) -> None:
        self._delivery = delivery
        self._node = node
        self._publisher = publisher
        self.topic_name: str = publisher.topic_name
        self._gid: bytes | None = None
        self._sequence = 0

    @property
    def gid(self) -> bytes:
        """Return the publisher's GID, from the graph (rclpy's Publisher has no getter)."""
        if self._gid is None:
            name, namespace = self._node.get_name(), self._node.get_namespace()
            found = [bytes(info.endpoint_gid)
                     for info in self._node.get_publishers_info_by_topic(self.topic_name)
                     if info.node_name == name and info.node_namespace == namespace]
            if len(found) != 1:
                raise RuntimeError(f'{self.topic_name}: {len(found)} publishers of '
                                   f'{namespace.rstrip("/")}/{name} in the graph, not 1')
            self._gid = found[0]
            self._delivery.local_gids.setdefault(self.topic_name, set()).add(self._gid)
        return self._gid

    def publish(self, msg: Any) -> None:
        """Publish on DDS, then queue ``msg`` for the in-process readers of the topic."""
        self._publisher.publish(msg)
        if self._delivery.readers.get(self.topic_name):
            self._sequence += 1
            self._delivery.queue(self, msg, self._sequence)

    def get_subscription_count(self) -> int:
        """Count the readers: those DDS matched, and those in process it does not match."""
        return (self._publisher.get_subscription_count()
                + len(self._delivery.readers.get(self.topic_name, ())))

    def __getattr__(self, name: str) -> Any:
        return getattr(self._publisher, name)


class LocalDelivery:
    """The composed process's hand-over of messages from its publishers to its readers."""

    def __init__(self) -> None:
        #: In-process receivers by resolved topic name.
        self.readers: dict[str, list[Receiver]] = {}
        #: The wrapped publishers' GIDs by topic, from their first queued message (a DDS
        #: copy of a message from one of them is dropped).
        self.local_gids: dict[str, set[bytes]] = {}
        self.nodes: set[Node] = set()
        self._queue: deque = deque()
        #: Messages handed over in process, and DDS copies of local messages dropped.
        self.delivered = 0
        self.duplicates = 0

    def serve(self, node: Node) -> None:
        """Register ``node``: its subscriptions made from now on get in-process messages."""
        self.nodes.add(node)

    def wrap(self, node: Node, pubs: dict[str, Any]) -> None:
        """Replace each publisher in ``pubs`` (a node's, by name) by a :class:`LocalPublisher`."""
        self.nodes.add(node)
        for name, publisher in pubs.items():
            if not isinstance(publisher, LocalPublisher):
                pubs[name] = LocalPublisher(self, node, publisher)

    def subscribe(self, topic: str, receive: Receiver) -> None:
        """Hand ``receive`` every message published in process on ``topic`` (resolved)."""
        self.readers.setdefault(topic, []).append(receive)

    def queue(self, publisher: LocalPublisher, msg: Any, sequence: int) -> None:
        # The GID is looked up (and registered in local_gids) at the publisher's first.
        self._queue.append((publisher.topic_name, msg, publisher.gid, sequence))

    def is_local_copy(self, topic: str, gid: bytes | None) -> bool:
        """Tell whether a DDS message is a copy of one handed over in process (counted)."""
        if gid is not None and gid in self.local_gids.get(topic, ()):
            self.duplicates += 1
            return True
        return False

    def drain(self) -> bool:
        """Run the receivers of every queued message (and of what they publish); True if any."""
        if not self._queue:
            return False
        while self._queue:
            topic, msg, gid, sequence = self._queue.popleft()
            now = time.time_ns()
            info = {'publisher_gid': {'data': gid}, 'source_timestamp': now,
                    'received_timestamp': now, 'publication_sequence_number': sequence,
                    'reception_sequence_number': sequence}
            for receive in self.readers.get(topic, ()):
                self.delivered += 1
                receive(msg, info)
        return True

    def summary(self) -> str:
        """Return the log line of the run's hand-overs."""
        text = f'in-process delivery: {self.delivered} messages handed over'
        waiting = sum(len(self.readers.get(topic, ())) for topic, *_ in self._queue)
        if waiting:
            text += f', {waiting} queued when the run ended'
        if self.duplicates:
            text += (f'; {self.duplicates} DDS copies of them dropped ({PROPERTY} did not '
                     f'take effect: every local message also went through DDS)')
        return text


#: The delivery of this process (composed mode only; None: every message goes by DDS).
_ACTIVE: list[LocalDelivery] = []


def activate() -> LocalDelivery:
    """Make and return the process's :class:`LocalDelivery`."""
    if _ACTIVE:
        raise RuntimeError('in-process delivery is already active')
    delivery = LocalDelivery()
    _ACTIVE.append(delivery)
    return delivery


def active_for(node: Node) -> LocalDelivery | None:
    """Return the delivery serving ``node`` (None outside composed mode)."""
    if _ACTIVE and node in _ACTIVE[0].nodes:
        return _ACTIVE[0]
    return None


def drain() -> bool:
    """Drain the process's delivery, if there is one; True if it delivered anything."""
    return _ACTIVE[0].drain() if _ACTIVE else False


def deactivate() -> None:
    """End the process's delivery (the run is over)."""
    _ACTIVE.clear()

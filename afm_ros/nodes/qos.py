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
rclpy QoS profiles from the topic contract (``afm_ros.topics.QOS``), in one place.

Publishers offer the contract's profile (:func:`profile_for_topic`). The lockstep
subscriptions request :func:`subscription_profile`: reliable and volatile, which a
volatile writer (rclpy's default ``create_publisher(..., 10)``) matches as well as a
transient-local one. An incompatible writer or reader is reported by
:func:`incompatible_qos_events` naming the topic and the policy.
"""
from __future__ import annotations

from typing import Any, Callable

from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    qos_policy_name_from_kind,
    QoSProfile,
    ReliabilityPolicy,
)

from afm_ros.topics import QOS, TOPICS, VIEW_QOS

_RELIABILITY = {'reliable': ReliabilityPolicy.RELIABLE,
                'best_effort': ReliabilityPolicy.BEST_EFFORT}
_DURABILITY = {'volatile': DurabilityPolicy.VOLATILE,
               'transient_local': DurabilityPolicy.TRANSIENT_LOCAL}
#: Depth used for topics outside the contract.
DEFAULT_DEPTH = 100
#: The contract's profiles and the views' (:data:`afm_ros.topics.VIEW_QOS`), by name.
_PROFILES = {**QOS, **VIEW_QOS}


def qos_profile(name: str) -> QoSProfile:
    """Return the rclpy profile of QoS ``name`` (contract or view); ValueError lists the names."""
    if name not in _PROFILES:
        raise ValueError(f'unknown QoS profile {name!r}; the contract has: '
                         f'{", ".join(_PROFILES)}')
    reliability, durability, depth = _PROFILES[name]
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=_RELIABILITY[reliability],
                      durability=_DURABILITY[durability])


def profile_for_topic(topic_name: str) -> QoSProfile:
    """Return the contract profile of ``topic_name``, or reliable, volatile, depth 100."""
    for entry in TOPICS:
        if entry.name == topic_name:
            return qos_profile(entry.qos)
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=DEFAULT_DEPTH,
                      reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.VOLATILE)


def subscription_profile(topic_name: str) -> QoSProfile:
    """
    Return what a lockstep subscription requests: the contract's, but volatile.

    A volatile reader matches volatile and transient-local writers (a reader may request
    less than a writer offers, never more), so an outside node that publishes with
    rclpy's defaults connects. What transient-local gave the readers, the history of
    ticks published before a late reader matched, is kept by the publishers instead:
    none publishes a tick before the readers it knows of are matched
    (:func:`afm_ros.nodes.peers.readers_matched`).
    """
    profile = profile_for_topic(topic_name)
    profile.durability = DurabilityPolicy.VOLATILE
    return profile


def incompatible_qos_events(topic_name: str, report: Callable[[str], None],
                            publisher: bool = False) -> Any:
    """
    Return event callbacks that ``report`` an incompatible QoS on ``topic_name``.

    ``report`` gets one line naming the topic, the policy rmw found incompatible and
    what this side uses (instead of rclpy's generic warning); for a subscription
    (default) the peer is a publisher, for ``publisher=True`` a subscriber.
    """
    ours = (subscription_profile if not publisher else profile_for_topic)(topic_name)
    mine = (f'{ours.reliability.name.lower()}, {ours.durability.name.lower()}')
    peer, side = ('subscriber', 'offers') if publisher else ('publisher', 'requests')

    def on_incompatible(info: Any) -> None:
        policy = qos_policy_name_from_kind(int(info.last_policy_kind))
        report(f'{topic_name}: a {peer} with incompatible QoS ({policy}) will not be '
               f'connected; this node {side} {mine} (a reliable publisher, volatile or '
               f'transient-local, connects to the lockstep)')

    if publisher:
        return PublisherEventCallbacks(incompatible_qos=on_incompatible)
    return SubscriptionEventCallbacks(incompatible_qos=on_incompatible)


def _duration(nanoseconds: int) -> dict[str, int]:
    sec, nsec = divmod(int(nanoseconds), 1_000_000_000)
    return {'sec': sec, 'nsec': nsec}


def profile_to_dict(profile: QoSProfile) -> dict[str, Any]:
    """Return ``profile`` in rosbag2's version-9 ``offered_qos_profiles`` form."""
    return {
        'history': profile.history.name.lower(),
        'depth': int(profile.depth),
        'reliability': profile.reliability.name.lower(),
        'durability': profile.durability.name.lower(),
        'deadline': _duration(profile.deadline.nanoseconds),
        'lifespan': _duration(profile.lifespan.nanoseconds),
        'liveliness': profile.liveliness.name.lower(),
        'liveliness_lease_duration': _duration(profile.liveliness_lease_duration.nanoseconds),
        'avoid_ros_namespace_conventions': bool(profile.avoid_ros_namespace_conventions),
    }


def serves(offered: QoSProfile, requested: QoSProfile) -> bool:
    """Whether a writer offering ``offered`` matches a reader requesting ``requested``."""
    reliable_ok = requested.reliability != ReliabilityPolicy.RELIABLE or \
        offered.reliability == ReliabilityPolicy.RELIABLE
    durable_ok = requested.durability != DurabilityPolicy.TRANSIENT_LOCAL or \
        offered.durability == DurabilityPolicy.TRANSIENT_LOCAL
    return reliable_ok and durable_ok

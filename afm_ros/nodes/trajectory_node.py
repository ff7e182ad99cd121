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
trajectory_node: publishes the stage velocity and set height one tick ahead of the plant.

The profile is the ``scenario`` group (segments of constant stage velocity and set
height); after the last segment the stage stops. The commands depend on the tick index
alone, so they need not wait for the state: on ``/tip_state`` stamped t_0 the node
publishes ticks 0 and 1, then on each ``/tip_state`` stamped t_k tick k+1 (up to the
scenario's last tick). The lockstep's critical path is then plant -> controller -> plant:
this node does not sit between the plant's tick and the controller's answer.

Only the plant's ``/tip_state`` moves it on: a message from another publisher (by GID;
the plant is the node that publishes ``/tip_state`` and subscribes ``/stage_velocity``),
or for another tick than the one after the last it answered, is dropped and logged
(rate-limited): a stranger's far-future stamp would otherwise send commands the plant
does not wait for yet, and stall the run.
"""
from __future__ import annotations

from collections import deque
import sys

from geometry_msgs.msg import PointStamped, TwistStamped
import rclpy
from rclpy.node import Node
from sensor_msgs.msg import JointState

from afm_ros.nodes.convert import codec, point_cdr, stamp_ns, twist_cdr
from afm_ros.nodes.parameters import node_config
from afm_ros.nodes.peers import (
    publisher_gid,
    RateLimitedLog,
    readers_matched,
    role_publishers,
    subscribe_with_info,
    UNKNOWN_NODE,
)
from afm_ros.nodes.qos import incompatible_qos_events, profile_for_topic, subscription_profile
from afm_ros.nodes.runtime import EXIT_OK, run_node, spin_once, wait_for_subscribers
from afm_ros.topics import ros_name

#: Ticks published ahead of the newest state (within the lockstep topics' depth, topics.QOS).
LOOKAHEAD = 1
#: Publishers known not to be the plant, kept at most (a look-up of the graph each for a
#: stranger's flood would cost the node a graph query per message).
MAX_STRANGERS = 64
#: /tip_state messages from publishers not identified yet, kept for another look-up: the
#: plant's first tick can arrive before discovery has told this node who published it.
MAX_UNIDENTIFIED = 8


class TrajectoryNode:
    """Stage-velocity and set-height publisher, one tick ahead of the plant."""

    def __init__(self, node: Node) -> None:
        self.node = node
        self.config = node_config(node)
        warn = node.get_logger().warning
        self.pubs = {
            name: node.create_publisher(tp, ros_name(name), profile_for_topic(name),
                                        event_callbacks=incompatible_qos_events(
                                            name, warn, publisher=True))
            for name, tp in (('/stage_velocity', TwistStamped),
                             ('/height_setpoint', PointStamped))}
        self.next_tick = 0
        #: The newest tick asked for by the plant's /tip_state (-1: none yet).
        self.wanted = -1
        #: GIDs of the plant's /tip_state publishers (looked up when a new one shows up).
        self.plant_gids: set[bytes] = set()
        #: GIDs of /tip_state publishers seen in the graph, with their node, and not the plant.
        self.strangers: set[bytes] = set()
        #: (message, info) from a publisher whose node is not known yet (:meth:`step`).
        self.unidentified: deque[tuple[JointState, dict | None]] = deque(
            maxlen=MAX_UNIDENTIFIED)
        self.log = RateLimitedLog(node.get_logger())

    def _is_plant(self, gid: bytes | None) -> bool:
        if gid in self.plant_gids:
            return True
        if gid is None or gid in self.strangers:
            return False
        self.plant_gids = {e.gid for e in role_publishers(
            self.node, ros_name('/tip_state'), ros_name('/stage_velocity'))}
        if gid in self.plant_gids:
            return True
        # A stranger for good only once its node is known (a plant whose node was not yet
        # announced must get another look-up).
        known = {bytes(i.endpoint_gid) for i in self.node.get_publishers_info_by_topic(
            ros_name('/tip_state')) if i.node_name != UNKNOWN_NODE}
        if gid in known and len(self.strangers) < MAX_STRANGERS:
            self.strangers.add(gid)
        return False

    def _on_state(self, msg: JointState, info: dict | None = None) -> None:
        sc = self.config.scenario
        t_ns = stamp_ns(msg.header.stamp)
        expected = self.next_tick - LOOKAHEAD if self.next_tick else 0
        gid = publisher_gid(info)
        plant = self._is_plant(gid)
        if not plant and gid is not None and gid not in self.strangers:
            # Its node is not known yet (or not yet as the plant's): the plant's tick 0 can
            # come before its discovery does, and dropping it would stall the lockstep.
            self.unidentified.append((msg, info))
        elif not plant:
            self.log.warn('stranger', f'/tip_state: ignored a message stamped t={t_ns} ns '
                          f'from publisher {gid.hex() if gid else "unknown"}: not the plant')
        elif t_ns != sc.tick_time_ns(expected):
            self.log.warn('tick', f'/tip_state: ignored a message stamped t={t_ns} ns: '
                          f'waiting for tick {expected} (t={sc.tick_time_ns(expected)} ns)')
        else:
            self.wanted = expected + LOOKAHEAD
            if self.next_tick:  # at once (in order); the first ticks wait in run()
                self._publish_through(self.wanted)

    def _first_ticks_may_go(self) -> bool:
        """
        Tell whether ticks 0 and 1 can go out: the controller's readers are matched.

        The readers are volatile: a controller's /height_setpoint reader gets only what is
        sent once both sides matched. The plant's /tip_state t_0 says that the plant saw
        the controller's /tip_state reader, not that this node did: it waits until it sees
        the controller (the node that publishes /piezo_force and subscribes /tip_state)
        and has matched every reader it knows of. A participant announces its readers in
        the order they were made, reliably, so a controller that subscribes /tip_state
        last (as controller_node does) has its other readers known by then. A controller
        that does not need the set height need not subscribe to it.
        """
        controllers = role_publishers(self.node, ros_name('/piezo_force'),
                                      ros_name('/tip_state'))
        return bool(controllers) and all(
            readers_matched(self.node, p) for p in self.pubs.values())

    def _publish_through(self, k_last: int) -> None:
        """Publish every tick not yet sent up to ``k_last`` (at most the last tick)."""
        sc = self.config.scenario
        for k in range(self.next_tick, min(k_last, sc.n_ticks) + 1):
            velocity, height, _ = sc.command(k)
            t_ns = sc.tick_time_ns(k)
            # Set height first: the controller needs it to answer; the plant needs both.
            self.pubs['/height_setpoint'].publish(point_cdr(t_ns, height))
            self.pubs['/stage_velocity'].publish(twist_cdr(t_ns, velocity))
            self.next_tick = k + 1

    def start(self) -> None:
        """Subscribe once the plant (and a recorder) listen; the plant then sees this node."""
        wait_for_subscribers(self.node, self.pubs, {'/stage_velocity': 1},
                             self.config.workcell)
        subscribe_with_info(self.node, JointState, ros_name('/tip_state'), self._on_state,
                            subscription_profile('/tip_state'), codec('/tip_state'),
                            event_callbacks=incompatible_qos_events(
                                '/tip_state', self.node.get_logger().warning))

    def step(self) -> None:
        """
        Run the loop body after each spin: messages of publishers identified, first ticks.

        A message kept in :attr:`unidentified` is handled once its publisher is known to be
        the plant, dropped (logged) once it is known not to be; ticks 0 and 1 go out once
        the plant asked for them and the controller's readers matched (later ticks go out
        from the /tip_state callback).
        """
        for _ in range(len(self.unidentified)):
            msg, info = self.unidentified.popleft()
            self._on_state(msg, info)  # kept again while still unknown
        if self.next_tick or self.wanted < 0:
            return
        if self._first_ticks_may_go():
            self._publish_through(self.wanted)

    def run(self) -> int:
        self.start()
        while rclpy.ok():
            spin_once(self.node, timeout_sec=0.1)
            self.step()
        return EXIT_OK


def main(args: list[str] | None = None) -> None:
    """Entry point of ``ros2 run afm_ros trajectory_node``."""
    sys.exit(run_node('trajectory_node', TrajectoryNode, args))


if __name__ == '__main__':
    main()

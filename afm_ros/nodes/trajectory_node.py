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
alone, so they need not wait for the state: the node publishes ticks 0 and 1 once the
plant listens, then, on each ``/tip_state`` stamped t_k, tick k+1 (up to the scenario's
last tick). The lockstep's critical path is then plant -> controller -> plant: this node
no longer sits between the plant's tick and the controller's answer.
"""
from __future__ import annotations

import sys

from geometry_msgs.msg import PointStamped, TwistStamped
import rclpy
from rclpy.node import Node
from sensor_msgs.msg import JointState

from afm_ros.nodes.convert import point_msg, stamp_ns, twist_msg
from afm_ros.nodes.parameters import node_config
from afm_ros.nodes.qos import profile_for_topic
from afm_ros.nodes.runtime import EXIT_OK, run_node, spin_once, wait_for_subscribers

#: Ticks published ahead of the newest state (within the lockstep topics' depth, topics.QOS).
LOOKAHEAD = 1


class TrajectoryNode:
    """Stage-velocity and set-height publisher, one tick ahead of the plant."""

    def __init__(self, node: Node) -> None:
        self.node = node
        self.config = node_config(node)
        self.pubs = {
            '/stage_velocity': node.create_publisher(
                TwistStamped, '/stage_velocity', profile_for_topic('/stage_velocity')),
            '/height_setpoint': node.create_publisher(
                PointStamped, '/height_setpoint', profile_for_topic('/height_setpoint')),
        }
        self.next_tick = 0

    def _on_state(self, msg: JointState) -> None:
        sc = self.config.scenario
        k = round(stamp_ns(msg.header.stamp) / (sc.control_period * 1e9))
        self._publish_through(k + LOOKAHEAD)

    def _publish_through(self, k_last: int) -> None:
        """Publish every tick not yet sent up to ``k_last`` (at most the last tick)."""
        sc = self.config.scenario
        for k in range(self.next_tick, min(k_last, sc.n_ticks) + 1):
            velocity, height, _ = sc.command(k)
            t_ns = sc.tick_time_ns(k)
            # Set height first: the controller needs it to answer; the plant needs both.
            self.pubs['/height_setpoint'].publish(point_msg(t_ns, height))
            self.pubs['/stage_velocity'].publish(twist_msg(t_ns, velocity))
            self.next_tick = k + 1

    def run(self) -> int:
        # Commands go out only once the plant (and a recorder) listen; they are
        # transient-local, so a controller that subscribes later still gets them (and a
        # controller that does not need the set height need not subscribe at all).
        wait_for_subscribers(self.node, self.pubs, {'/stage_velocity': 1},
                             self.config.workcell)
        self._publish_through(LOOKAHEAD)
        self.node.create_subscription(JointState, '/tip_state', self._on_state,
                                      profile_for_topic('/tip_state'))
        while rclpy.ok():
            spin_once(self.node, timeout_sec=0.1)
        return EXIT_OK


def main(args: list[str] | None = None) -> None:
    """Entry point of ``ros2 run afm_ros trajectory_node``."""
    sys.exit(run_node('trajectory_node', TrajectoryNode, args))


if __name__ == '__main__':
    main()

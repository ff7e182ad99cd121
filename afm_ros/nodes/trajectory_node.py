"""
trajectory_node: answers each /tip_state tick with the stage velocity and set height.

The profile is the ``scenario`` group (segments of constant stage velocity and set
height); after the last segment the stage stops.
"""
from __future__ import annotations

import sys

from geometry_msgs.msg import PointStamped, TwistStamped
import rclpy
from rclpy.node import Node
from sensor_msgs.msg import JointState

from afm_ros.nodes.common import (
    EXIT_OK,
    node_config,
    run_node,
    spin_once,
    stamp,
    stamp_ns,
    wait_for_subscribers,
)
from afm_ros.nodes.qos import profile_for_topic
from afm_ros.topics import FRAME_ID


class TrajectoryNode:
    """Stage-velocity and set-height publisher in lockstep with the plant."""

    def __init__(self, node: Node) -> None:
        self.node = node
        self.config = node_config(node)
        self.pubs = {
            '/stage_velocity': node.create_publisher(
                TwistStamped, '/stage_velocity', profile_for_topic('/stage_velocity')),
            '/height_setpoint': node.create_publisher(
                PointStamped, '/height_setpoint', profile_for_topic('/height_setpoint')),
        }
        self.answered: set[int] = set()

    def _on_state(self, msg: JointState) -> None:
        t_ns = stamp_ns(msg.header.stamp)
        if t_ns not in self.answered:
            self._answer(t_ns)

    def _answer(self, t_ns: int) -> None:
        sc = self.config.scenario
        k = round(t_ns / (sc.control_period * 1e9))
        velocity, height, _ = sc.command(k)
        twist = TwistStamped()
        twist.header.stamp = stamp(t_ns)
        twist.header.frame_id = FRAME_ID
        twist.twist.linear.y = float(velocity)
        point = PointStamped()
        point.header.stamp = stamp(t_ns)
        point.header.frame_id = FRAME_ID
        point.point.z = float(height)
        # Set height first: the controller needs it to answer; the plant needs both.
        self.pubs['/height_setpoint'].publish(point)
        self.pubs['/stage_velocity'].publish(twist)
        self.answered.add(t_ns)

    def run(self) -> int:
        # Answers go out only once the plant (and a recorder) listen; the set height is
        # transient-local, so a controller that subscribes later still gets it (and a
        # controller that does not need it need not subscribe at all).
        wait_for_subscribers(self.node, self.pubs, {'/stage_velocity': 1},
                             self.config.workcell)
        self.node.create_subscription(JointState, '/tip_state', self._on_state,
                                      profile_for_topic('/tip_state'))
        while rclpy.ok():
            spin_once(self.node, timeout_sec=0.1)
        return EXIT_OK


def main(args: list[str] | None = None) -> None:
    """Entry point of ``ros2 run afm_ros trajectory_node``."""
    sys.exit(run_node('trajectory_node', lambda node: TrajectoryNode(node).run(), args))


if __name__ == '__main__':
    main()

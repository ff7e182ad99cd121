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
workcell_composed: the plant, trajectory and controller nodes in one process, one executor.

The ROS 2 composition idea in Python (``workcell --compose``): three rclpy nodes with the
names, topics, QoS and parameters of ``plant_node``, ``trajectory_node`` and
``controller_node``, built by those modules' own classes, spun by one EventsExecutor in
one thread. Outside tools (``ros2 topic echo``, the recorder, another recorder) see every
topic as with three processes; the lockstep's messages between the three no longer wake
another process, which is where the multi-process run spends its time above the physics.
They do not go through DDS either: :mod:`afm_ros.nodes.local_delivery` hands them over in
process (main() adds Fast DDS's ``fastdds.ignore_local_endpoints`` to the process's
profile first), and DDS carries them to the recorder and outside readers only.

The plant's lockstep loop drives the process: each of its waits spins the shared executor
(:func:`afm_ros.nodes.runtime.spin_once`), which runs every node's callbacks, then the
controller's and the trajectory's loop bodies (:func:`afm_ros.nodes.runtime.compose_node`).
The results equal the embedded and the multi-process runs bit for bit: every node computes
from the same stamped messages. After the plant's last period the process waits (up to
``workcell.watchdog_timeout``) for the controller's answer to the final state, which the
bag then holds as a multi-process run's would, and ends with exit 0. The plant's wait
for the recorder (``workcell.record_lead``) spins the same executor, so the controller's
and the trajectory's callbacks and loop bodies run while it holds the next tick.
"""
from __future__ import annotations

import sys
import time

from rclpy.node import Node

from afm_ros.nodes import local_delivery
from afm_ros.nodes.controller_node import ControllerNode
from afm_ros.nodes.plant_node import PlantNode
from afm_ros.nodes.runtime import (
    compose_node,
    EXIT_OK,
    EXIT_WATCHDOG,
    NodeExit,
    run_node,
    spin_once,
)
from afm_ros.nodes.trajectory_node import TrajectoryNode


class ComposedWorkcell:
    """The three lockstep nodes on one executor; the plant's loop drives them."""

    def __init__(self, node: Node, controller: str | None = None,
                 profile: tuple[object | None, str] = (None, 'not started by main()')) -> None:
        """
        Build the three nodes on ``node``'s executor.

        ``profile``: what :func:`afm_ros.nodes.local_delivery.enable_in_environment`
        returned before rclpy started (``main`` passes it); in-process delivery is on
        where it set Fast DDS up for it.
        """
        self.node = node
        enabled, why = profile
        self.delivery = local_delivery.activate() if enabled is not None else None
        node.get_logger().info(f'in-process delivery: {"on" if self.delivery else "off"} '
                               f'({why})')
        self._serve(node)
        # One GIL for the three: the stream topics go out inline, not from a worker thread
        # that would hold the GIL the lockstep waits for (measured: afm_ros.nodes.background).
        self.plant = PlantNode(node, inline_streams=True)
        # Steps run only once their node started (the executor may spin before that).
        self._answering = False
        self._commanding = False
        trajectory = self._serve(compose_node(node, 'trajectory_node', self._trajectory_step))
        self.trajectory = TrajectoryNode(trajectory)
        controller_node = self._serve(
            compose_node(node, 'controller_node', self._controller_step))
        self.controller = ControllerNode(controller_node, controller)
        if self.delivery is not None:
            for each, pubs in ((node, self.plant.pubs), (trajectory, self.trajectory.pubs),
                               (controller_node, self.controller.pubs)):
                self.delivery.wrap(each, pubs)

    def _serve(self, node: Node) -> Node:
        if self.delivery is not None:
            self.delivery.serve(node)
        return node

    def _controller_step(self) -> None:
        # controller_node's loop body after each spin: answer every complete tick.
        if self._answering:
            self.controller._try_answer()

    def _trajectory_step(self) -> None:
        # trajectory_node's loop body: ticks 0 and 1 once the controller's readers match;
        # later ticks go out from its /tip_state callback.
        if self._commanding:
            self.trajectory.step()

    def _start_controller(self) -> None:
        """Do what ``ControllerNode.run`` does before its loop (its ``start``)."""
        self.controller.start(' (composed)')
        self._answering = True

    def _start_trajectory(self) -> None:
        """Do what ``TrajectoryNode.run`` does before its loop (its ``start``)."""
        self.trajectory.start()
        self._commanding = True

    def _final_answer(self) -> None:
        """Spin until the controller answered the last state (the plant does not wait)."""
        sc = self.plant.config.scenario
        timeout = self.plant.config.workcell.watchdog_timeout
        deadline = time.monotonic() + timeout
        while self.controller.next_tick <= sc.n_ticks:
            if time.monotonic() > deadline:
                raise NodeExit(EXIT_WATCHDOG, f'watchdog: the controller did not answer the '
                               f'final state (t={sc.tick_time_ns(sc.n_ticks)} ns) within '
                               f'{timeout} s')
            spin_once(self.node, timeout_sec=0.05)

    def run(self) -> int:
        self._start_controller()
        self._start_trajectory()
        try:
            code = self.plant.run()
            if code == EXIT_OK:
                self._final_answer()
        finally:
            if self.delivery is not None:
                self.node.get_logger().info(self.delivery.summary())
                local_delivery.deactivate()
        return code


def main(args: list[str] | None = None) -> None:
    """Entry point of ``ros2 run afm_ros workcell_composed``."""
    # (what holds the profile file, or None; why): kept until the process exits.
    profile: list[tuple[object | None, str]] = []

    def set_profile() -> None:
        # Before rclpy starts: Fast DDS reads its profile when it makes the participant.
        profile.append(local_delivery.enable_in_environment())

    sys.exit(run_node('plant_node', lambda node: ComposedWorkcell(node, profile=profile[0]),
                      args, before_init=set_profile))


if __name__ == '__main__':
    main()

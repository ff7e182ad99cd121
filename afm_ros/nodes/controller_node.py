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
controller_node: any registered controller behind the workcell's topic contract.

For each tick it waits for /tip_state, /particle_state and /height_setpoint stamped t_k,
then publishes /piezo_force stamped t_k and /controller/diagnostics. The controller is
``controller.name`` from the parameters, or ``--controller NAME`` (the per-controller
executables, e.g. ``smc_controller``, fix it).
"""
from __future__ import annotations

import argparse
import sys

from geometry_msgs.msg import PointStamped, WrenchStamped
import numpy as np
import rclpy
from rclpy.node import Node
from sensor_msgs.msg import JointState

from afm_ros.control.base import ControllerError, Observation
from afm_ros.control.registry import available
from afm_ros.model.plant import warm_up
from afm_ros.nodes.convert import diagnostics_msg, stamp_ns, state_from_msgs, wrench_msg
from afm_ros.nodes.parameters import node_config
from afm_ros.nodes.qos import profile_for_topic
from afm_ros.nodes.runtime import (
    EXIT_BAD_INPUT,
    EXIT_CONFIG,
    EXIT_OK,
    NodeExit,
    run_node,
    spin_once,
    wait_for_subscribers,
)
from afm_ros.params import ParameterError


class ControllerNode:
    """Synchronizes the tick's inputs by stamp and publishes the command."""

    def __init__(self, node: Node, name: str | None) -> None:
        self.node = node
        self.config = node_config(node)
        cfg = self.config
        try:
            self.controller = cfg.create_controller(name)
        except ParameterError as exc:
            raise NodeExit(EXIT_CONFIG, str(exc)) from None
        self.pubs = {
            '/piezo_force': node.create_publisher(WrenchStamped, '/piezo_force',
                                                  profile_for_topic('/piezo_force')),
            '/controller/diagnostics': node.create_publisher(
                JointState, '/controller/diagnostics',
                profile_for_topic('/controller/diagnostics')),
        }
        self.inbox: dict[str, dict[int, object]] = {'/tip_state': {}, '/particle_state': {},
                                                    '/height_setpoint': {}}
        self.answered: set[int] = set()

    def _inbox_cb(self, topic: str):
        def callback(msg) -> None:
            self.inbox[topic][stamp_ns(msg.header.stamp)] = msg
        return callback

    def _try_answer(self) -> None:
        complete = set.intersection(*(set(box) for box in self.inbox.values()))
        ready = sorted(complete - self.answered)
        if not ready:
            return
        # Every tick in order (a replayed bag delivers many at once); a tick whose inputs
        # are not all here yet holds back the later ones (topics may arrive reordered).
        incomplete = set().union(*(set(box) for box in self.inbox.values())) - complete
        if incomplete:
            ready = [t for t in ready if t < min(incomplete)]
        for t_ns in ready:
            tip = self.inbox['/tip_state'].pop(t_ns)
            particle = self.inbox['/particle_state'].pop(t_ns)
            setpoint = self.inbox['/height_setpoint'].pop(t_ns)
            x, yc, vel = state_from_msgs(tip, particle)
            height = setpoint.point.z
            if not np.isfinite(height):
                raise NodeExit(EXIT_BAD_INPUT, f'/height_setpoint at t={t_ns} ns is not '
                               f'finite: {height!r}')
            obs = Observation(t=t_ns * 1e-9, state=x, stage_position=yc,
                              stage_velocity=vel, set_height=height)
            try:
                u = self.controller.update(obs)
            except ControllerError as exc:
                raise NodeExit(EXIT_BAD_INPUT, str(exc)) from None
            # The command first: the plant waits for it; the diagnostics are for records.
            self.pubs['/piezo_force'].publish(wrench_msg(t_ns, u))
            self.pubs['/controller/diagnostics'].publish(
                diagnostics_msg(t_ns, self.controller.diagnostics()))
            self.answered.add(t_ns)

    def run(self) -> int:
        warm_up(self.controller.model)
        # No wait for the plant: its reader exists before it publishes a tick, and the
        # lockstep topics are transient-local. Only a recorder must be there first.
        wait_for_subscribers(self.node, self.pubs, {}, self.config.workcell)
        # Subscribe only once able to answer (warm, outputs matched): the graph starts when
        # the plant and the trajectory node see this node's subscriptions.
        for topic, tp in (('/tip_state', JointState), ('/particle_state', JointState),
                          ('/height_setpoint', PointStamped)):
            self.node.create_subscription(tp, topic, self._inbox_cb(topic),
                                          profile_for_topic(topic))
        self.node.get_logger().info(f'controller {self.controller.name} ready')
        while rclpy.ok():
            spin_once(self.node, timeout_sec=0.1)
            self._try_answer()
        return EXIT_OK


def _parse(args: list[str] | None, fixed: str | None) -> tuple[str | None, list[str]]:
    argv = list(sys.argv if args is None else args)
    ros_args = rclpy.utilities.remove_ros_args(argv)
    parser = argparse.ArgumentParser(prog=ros_args[0] if ros_args else 'controller_node',
                                     description='afm_ros controller node')
    if fixed is None:
        parser.add_argument('--controller', choices=available(),
                            help='controller to run (default: controller.name)')
    opts = parser.parse_args(ros_args[1:])
    return fixed or getattr(opts, 'controller', None), argv


def main(args: list[str] | None = None, fixed: str | None = None) -> None:
    """Entry point of ``ros2 run afm_ros controller_node [--controller NAME]``."""
    name, argv = _parse(args, fixed)
    sys.exit(run_node('controller_node', lambda node: ControllerNode(node, name), argv))


def _fixed(name: str):
    def entry(args: list[str] | None = None) -> None:
        main(args, fixed=name)
    entry.__doc__ = f'Entry point of ``ros2 run afm_ros {name}_controller``.'
    return entry


main_pid = _fixed('pid')
main_smc = _fixed('smc')
main_lqr = _fixed('lqr')
main_classical_smc = _fixed('classical_smc')
main_super_twisting = _fixed('super_twisting')
main_discrete_smc = _fixed('discrete_smc')


if __name__ == '__main__':
    main()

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

Inputs are taken from the node's peers alone (:data:`afm_ros.nodes.peers.CONTROLLER_PEERS`,
told apart by publisher GID: :class:`afm_ros.nodes.peers.InputPeers`): /tip_state and
/particle_state from the plant (a node that publishes them and subscribes /piezo_force:
the plant, or a player standing in for it in a replay), /height_setpoint from the
trajectory node (subscribes /tip_state) or that player. A stranger's messages are dropped,
its node and topic logged once, and the node keeps answering its peers; a message whose
publisher discovery has not named yet waits and is looked at again after each spin.

Only inputs for ticks still to come are kept: the next tick to answer and up to
:data:`WINDOW` ticks after it (a replayed bag delivers many at once). A peer's message
at a stamp that is no tick of the scenario, for a tick already answered or too far ahead
(a repeat) is dropped and logged (rate-limited), and the node keeps answering. An input
for tick 0 once the last tick was answered starts a new run (a replay, the plant
restarted): the controller is reset first.
"""
from __future__ import annotations

import argparse
import dataclasses
import sys

from geometry_msgs.msg import PointStamped, WrenchStamped
import numpy as np
import rclpy
from rclpy.node import Node
from sensor_msgs.msg import JointState

from afm_ros.control.base import ControllerError, Observation
from afm_ros.control.registry import available
from afm_ros.control.warmup import warm_up
from afm_ros.nodes.convert import codec, diagnostics_cdr, stamp_ns, state_from_msgs, wrench_cdr
from afm_ros.nodes.parameters import node_config
from afm_ros.nodes.peers import (
    CONTROLLER_PEERS,
    InputPeers,
    publisher_gid,
    RateLimitedLog,
    readers_matched,
    subscribe_with_info,
)
from afm_ros.nodes.qos import incompatible_qos_events, profile_for_topic, subscription_profile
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
from afm_ros.topics import QOS, ros_name

#: Ticks after the next one whose inputs are kept: as many as a lockstep reader's history
#: holds (a replay at full speed runs that far ahead at most); the inbox stays bounded.
WINDOW = QOS['lockstep'][2]
#: The inputs, subscribed in this order: the plant publishes its first tick once it sees
#: the /tip_state reader, so the readers of the other inputs exist (and are announced) first.
INPUTS = (('/height_setpoint', PointStamped), ('/particle_state', JointState),
          ('/tip_state', JointState))


class ControllerNode:
    """Synchronizes the tick's inputs by stamp and publishes the command."""

    def __init__(self, node: Node, name: str | None) -> None:
        self.node = node
        self.config = node_config(node)
        cfg = self.config
        try:
            self.controller = cfg.create_controller(name)
            self.controller_name = name
        except ParameterError as exc:
            raise NodeExit(EXIT_CONFIG, str(exc)) from None
        self.pubs = {
            name: node.create_publisher(tp, ros_name(name), profile_for_topic(name),
                                        event_callbacks=self._qos_events(name, True))
            for name, tp in (('/piezo_force', WrenchStamped),
                             ('/controller/diagnostics', JointState))}
        self.inbox: dict[str, dict[int, object]] = {topic: {} for topic, _ in INPUTS}
        #: Index of the next tick to answer.
        self.next_tick = 0
        #: True once the command writers matched their readers (checked before tick 0).
        self.outputs_matched = False
        self.log = RateLimitedLog(node.get_logger())
        #: Who may send the inputs; a message waits while its publisher is identified.
        self.peers = InputPeers(node, CONTROLLER_PEERS, node.get_logger(), hold=WINDOW + 1)

    def _qos_events(self, topic: str, publisher: bool = False):
        return incompatible_qos_events(topic, self.node.get_logger().warning, publisher)

    def _tick_of(self, t_ns: int) -> int | None:
        """
        Return the tick index stamped ``t_ns``, or None if it is no tick's stamp.

        Any k >= 0 on the period's grid: a replayed bag may be longer than the scenario
        this node was configured with.
        """
        sc = self.config.scenario
        k = round(t_ns / (sc.control_period * 1e9))
        return k if k >= 0 and sc.tick_time_ns(k) == t_ns else None

    def _inbox_cb(self, topic: str):
        def callback(msg, info: dict | None = None) -> None:
            t_ns = stamp_ns(msg.header.stamp)
            if self.peers.admit(topic, t_ns, publisher_gid(info), (topic, msg)):
                self._store(topic, t_ns, msg)
        return callback

    def _store(self, topic: str, t_ns: int, msg) -> None:
        """Keep a peer's input for a tick still to come; log and drop any other."""
        k = self._tick_of(t_ns)
        if k == 0 and self.next_tick > self.config.scenario.n_ticks:
            self._new_run()
        if k is None or not self.next_tick <= k <= self.next_tick + WINDOW:
            kind, why = (('stamp', 'is on no tick of the period grid') if k is None else
                         ('past', 'is for a tick already answered') if k < self.next_tick
                         else ('ahead', f'is more than {WINDOW} ticks ahead'))
            self.log.warn(f'{topic}:{kind}', f'{topic}: ignored a message stamped '
                          f't={t_ns} ns: it {why} (next tick: {self.next_tick}, '
                          f't={self.config.scenario.tick_time_ns(self.next_tick)} ns)')
            return
        self.inbox[topic][t_ns] = msg

    def _new_run(self) -> None:
        """Start answering a new run from tick 0, with a controller as new."""
        self.node.get_logger().info(f'tick 0 after the last tick ({self.next_tick - 1}) '
                                    f'was answered: a new run; controller reset')
        self.controller.reset()
        self.next_tick = 0
        self.outputs_matched = False
        for box in self.inbox.values():
            box.clear()

    def _try_answer(self) -> None:
        sc = self.config.scenario
        # Inputs that waited for discovery to name their publisher as a peer.
        for topic, msg in self.peers.release():
            self._store(topic, stamp_ns(msg.header.stamp), msg)
        # Every tick in order (a replayed bag delivers many at once); the next tick's
        # inputs not all here yet hold back the later ones (topics may arrive reordered).
        while all(sc.tick_time_ns(self.next_tick) in box for box in self.inbox.values()):
            if not self.outputs_matched:
                # The readers are volatile: a command sent before its writer matched the
                # plant's reader would be lost (what transient-local readers got from the
                # writer's history). Checked once, when the first tick is ready.
                if not all(readers_matched(self.node, p) for p in self.pubs.values()):
                    return
                self.outputs_matched = True
            t_ns = sc.tick_time_ns(self.next_tick)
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
            self.pubs['/piezo_force'].publish(wrench_cdr(t_ns, u))
            self.pubs['/controller/diagnostics'].publish(
                diagnostics_cdr(t_ns, self.controller.diagnostics()))
            self.next_tick += 1

    def start(self, how: str = '') -> None:
        """Get ready to answer: warm up, wait for a recorder, then subscribe the inputs."""
        # Its kernels and the controller's (compiled or loaded at their first call), so
        # that tick 0's answer is not late by that (discrete_smc: up to ~60 s with an empty
        # cache, :mod:`afm_ros.control.warmup`).
        cfg = self.config
        spare = dataclasses.replace(cfg, on_controller=None)  # its parameters: declared
        warm_up(lambda: spare.create_controller(self.controller_name), self.controller.model,
                cfg.scenario.segment_set_heights[0])
        # No wait for the plant: it publishes a tick only once it matched this node's
        # readers, and the first command waits for the plant's reader (_try_answer).
        # Only a recorder must be there first.
        wait_for_subscribers(self.node, self.pubs, {}, self.config.workcell)
        # Subscribe only once able to answer (warm, outputs matched): the graph starts when
        # the plant and the trajectory node see this node's subscriptions.
        for topic, tp in INPUTS:
            subscribe_with_info(self.node, tp, ros_name(topic), self._inbox_cb(topic),
                                subscription_profile(topic), codec(topic),
                                event_callbacks=self._qos_events(topic))
        self.node.get_logger().info(f'controller {self.controller.name} ready{how}')

    def run(self) -> int:
        self.start()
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

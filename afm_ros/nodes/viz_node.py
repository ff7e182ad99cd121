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
viz_node: the workcell for RViz and Foxglove: markers, diagnostics, and TF where it can.

Watches the run, never takes part in it: its subscriptions are best effort, keep-last-1
(the plant's reliable writers never wait for them), and the plant finds its peers by role
(publishers of ``/piezo_force`` and ``/stage_velocity``), so a view started before the
workcell is not taken for one and sees the run from its first tick.
At most ``--rate`` times a wall second (default 30) it publishes the newest tick:

- ``/visualization/markers`` (``visualization_msgs/MarkerArray``, frame ``substrate``):
  substrate, particle, tip apex and shank, cantilever, a label; drawn at
  :data:`afm_ros.scene.DRAW_SCALE` (1 nm as 1 cm);
- ``/diagnostics`` (``diagnostic_msgs/DiagnosticArray``, :meth:`WorkcellView.statuses`):
  the lockstep (tick rate, wall time since the last tick against the watchdog timeout),
  the controller (|u| against its saturation) and the contact (separation, forces);
- ``/tf`` and ``/tf_static`` (the frames of :mod:`afm_ros.scene`, true metres) when
  ``tf2_msgs`` is installed (every ROS install; ``scripts/setup.sh`` builds it for the PyPI
  venv, whose wheels lack it); where it is not, one log line says so.

Every message is stamped with the simulation time of the tick it shows.
"""
from __future__ import annotations

import argparse
import sys
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import TransformStamped
import rclpy
from rclpy.node import Node
from visualization_msgs.msg import Marker, MarkerArray

from afm_ros import scene
from afm_ros.nodes.convert import header
from afm_ros.nodes.qos import qos_profile
from afm_ros.nodes.runtime import EXIT_OK, run_node
from afm_ros.nodes.workcell_view import Status, WorkcellView
from afm_ros.topics import VIEWS

try:  # tf2_msgs is part of every ROS install, not of the PyPI wheels this venv uses
    from tf2_msgs.msg import TFMessage
except ImportError:  # pragma: no cover - depends on the install
    TFMessage = None

#: Default wall-clock rate of the published views [Hz].
DEFAULT_RATE = 30.0
#: Marker namespace.
NAMESPACE = 'afm_workcell'
_MARKER_TYPES = {'cube': Marker.CUBE, 'sphere': Marker.SPHERE, 'cylinder': Marker.CYLINDER,
                 'text': Marker.TEXT_VIEW_FACING}
_LEVELS = {'ok': DiagnosticStatus.OK, 'warn': DiagnosticStatus.WARN,
           'error': DiagnosticStatus.ERROR, 'stale': DiagnosticStatus.STALE}
#: What it publishes, with the profiles (:data:`afm_ros.topics.VIEWS`): reliable, volatile
#: (RViz's default for markers and /diagnostics); tf2's for /tf and /tf_static.
MARKERS, DIAGNOSTICS, TF, TF_STATIC = VIEWS


def marker(t_ns: int, shape: scene.Shape) -> Marker:
    """Return the visualization_msgs/Marker of a scene shape (frame substrate, drawn m)."""
    msg = Marker(header=header(t_ns), ns=NAMESPACE, id=shape.id,
                 type=_MARKER_TYPES[shape.kind], action=Marker.ADD, text=shape.text)
    p, q = msg.pose.position, msg.pose.orientation
    p.x, p.y, p.z = shape.position
    q.x, q.y, q.z, q.w = shape.rotation
    msg.scale.x, msg.scale.y, msg.scale.z = shape.scale
    msg.color.r, msg.color.g, msg.color.b, msg.color.a = shape.color
    return msg


def transform(t_ns: int, frame: scene.Frame) -> TransformStamped:
    """Return the geometry_msgs/TransformStamped of a scene frame (true metres)."""
    msg = TransformStamped(header=header(t_ns, frame.parent), child_frame_id=frame.child)
    tr, q = msg.transform.translation, msg.transform.rotation
    tr.x, tr.y, tr.z = frame.translation
    q.x, q.y, q.z, q.w = frame.rotation
    return msg


def diagnostic_array(t_ns: int, statuses: list[Status]) -> DiagnosticArray:
    """Return the diagnostic_msgs/DiagnosticArray of the view's statuses."""
    return DiagnosticArray(header=header(t_ns, ''), status=[
        DiagnosticStatus(level=_LEVELS[s.level], name=s.name, message=s.message,
                         hardware_id='afm_workcell',
                         values=[KeyValue(key=k, value=v) for k, v in s.values])
        for s in statuses])


class VizNode:
    """Publishes the newest tick as markers, diagnostics and (where possible) TF."""

    def __init__(self, node: Node, rate: float) -> None:
        self.node = node
        self.view = WorkcellView(node)
        self.period = 1.0 / rate if rate > 0 else 0.0
        # Relative, as the workcell's topics (/diagnostics and /tf stay absolute, by ROS
        # convention: aggregators and tf2 read them there).
        self.markers = node.create_publisher(MarkerArray, MARKERS.name,
                                             qos_profile(MARKERS.qos))
        self.diagnostics = node.create_publisher(DiagnosticArray, DIAGNOSTICS.name,
                                                 qos_profile(DIAGNOSTICS.qos))
        self.tf: Any = None
        if TFMessage is None:
            node.get_logger().info('tf2_msgs is not installed (the PyPI ROS wheels lack it; '
                                   'scripts/setup.sh builds it): '
                                   'no /tf or /tf_static; the markers are published')
        else:
            self.tf = node.create_publisher(TFMessage, TF.name, qos_profile(TF.qos))
            static = node.create_publisher(TFMessage, TF_STATIC.name,
                                           qos_profile(TF_STATIC.qos))
            static.publish(TFMessage(transforms=[
                transform(0, f) for f in scene.static_frames(self.view.geometry)]))
        #: Views published so far (markers, diagnostics); marker arrays, and the stamp of
        #: the first (ns; None before): the node's closing line ``viz published ...``.
        self.published = 0
        self.marker_arrays = 0
        self.first_marker_ns: int | None = None

    def publish(self) -> None:
        """Publish the newest tick's markers and TF (if new), and the diagnostics."""
        shown = self.view.newest()
        t_ns = self.view.last_stamp
        if shown is not None:
            state, label = shown
            g = self.view.geometry
            self.markers.publish(MarkerArray(markers=[
                marker(state.t_ns, s) for s in scene.shapes(g, state, label)]))
            self.marker_arrays += 1
            if self.first_marker_ns is None:
                self.first_marker_ns = state.t_ns
            if self.tf is not None:
                self.tf.publish(TFMessage(transforms=[
                    transform(state.t_ns, f) for f in scene.frames(g, state)]))
        self.diagnostics.publish(diagnostic_array(t_ns, self.view.statuses()))
        self.published += 1

    def run(self) -> int:
        self.node.get_logger().info(
            'viz ready: /visualization/markers, /diagnostics'
            + (', /tf, /tf_static' if self.tf is not None else '')
            + (f' at most {1.0 / self.period:g} per second' if self.period else ' per tick'))
        try:
            while rclpy.ok():
                self.view.pump(self.period)
                self.view.log_idle()
                if self.view.due(self.period):
                    self.publish()
        finally:
            # Its end is a stop signal: what it sent, to compare with a bag of the run.
            first = 'none' if self.first_marker_ns is None else self.first_marker_ns
            self.node.get_logger().info(
                f'viz published {self.published} views, {self.marker_arrays} marker arrays, '
                f'the first stamped {first} ns')
        return EXIT_OK


def _parse(args: list[str] | None) -> tuple[float, list[str]]:
    argv = list(sys.argv if args is None else args)
    own = rclpy.utilities.remove_ros_args(argv)
    parser = argparse.ArgumentParser(
        prog='viz_node', description='afm_ros viz node: markers, /diagnostics and (with '
        'tf2_msgs) /tf of a running workcell, throttled; never part of the lockstep')
    parser.add_argument('--rate', type=float, default=DEFAULT_RATE, metavar='HZ',
                        help='views per wall second at most (0: every tick it sees; '
                        f'default {DEFAULT_RATE:g})')
    opts = parser.parse_args(own[1:])
    if opts.rate < 0:
        parser.error('--rate must be >= 0')
    return opts.rate, argv


def main(args: list[str] | None = None) -> None:
    """Entry point of ``ros2 run afm_ros viz_node [--rate HZ]``."""
    rate, argv = _parse(args)
    sys.exit(run_node('viz_node', lambda node: VizNode(node, rate), argv))


if __name__ == '__main__':
    main()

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
live_node: the running workcell in Foxglove, served over the Foxglove WebSocket protocol.

A ``foxglove-sdk`` WebSocket server (``ws://HOST:PORT``; open it in Foxglove with "Open
connection", and load the layout ``config/foxglove/afm_workcell.json``). Its subprotocol
is ``foxglove.sdk.v1``: the Foxglove WebSocket protocol (``foxglove.websocket.v1``)
under its new name; a client offering only the old name is refused (HTTP 400).

It reads the run as viz_node does (:class:`afm_ros.nodes.viz_node.WorkcellView`: best
effort, keep last 1), so it never takes part in the lockstep, and serves:

- the workcell's topics under their own names as JSON with the ROS field names
  (``/tip_state.position[1]`` is the same message path in a live run and in a bag):
  :data:`STREAMED`, only while a client subscribes, at most ``--stream-rate`` messages a
  wall second each (default 100; 0: every message read);
- ``/workcell/height_error``: apex centre height minus set height at each tick [m]
  (``/interaction`` apex_height and ``/height_setpoint``), with ``t`` [s];
- ``/diagnostics``: viz_node's ``diagnostic_msgs/DiagnosticArray`` as JSON (lockstep,
  controller, contact), with the 3D scene;
- ``/visualization/scene`` (``foxglove.SceneUpdate``, frame ``substrate``, the markers of
  :mod:`afm_ros.scene` drawn at 1 nm = 1 cm) and ``/tf`` (``foxglove.FrameTransforms``,
  the scene's frames in true metres), at most ``--rate`` times a wall second.
"""
from __future__ import annotations

import argparse
import json
import math
import sys
import time
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray
import foxglove
from foxglove import channels as fc
from foxglove import messages as fm
import rclpy
from rclpy.node import Node

from afm_ros import scene
from afm_ros.nodes.convert import stamp_ns
from afm_ros.nodes.runtime import EXIT_CONFIG, EXIT_OK, NodeExit, run_node
from afm_ros.nodes.viz_node import DEFAULT_RATE, diagnostic_array
from afm_ros.nodes.workcell_view import WorkcellView
from afm_ros.topics import channel_names

DEFAULT_PORT = 8765
#: Default cap of each JSON stream [messages per wall second]; 0: every message read.
DEFAULT_STREAM_RATE = 100.0
DEFAULT_HOST = '127.0.0.1'
#: Topics streamed as JSON, with their ROS types.
STREAMED = {'/tip_state': 'sensor_msgs/msg/JointState',
            '/particle_state': 'sensor_msgs/msg/JointState',
            '/interaction': 'sensor_msgs/msg/JointState',
            '/controller/diagnostics': 'sensor_msgs/msg/JointState',
            '/piezo_force': 'geometry_msgs/msg/WrenchStamped',
            '/height_setpoint': 'geometry_msgs/msg/PointStamped'}
#: Set points kept to pair with the /interaction of the same stamp.
SETPOINT_WINDOW = 8
_JSON_TYPES = {'double': 'number', 'float': 'number', 'string': 'string',
               'boolean': 'boolean'}


def _json_type(ros_type: str, msg_class: Any) -> dict[str, Any]:
    """Return the JSON schema of a field of rosidl type ``ros_type``."""
    if ros_type.startswith('sequence<'):
        inner = ros_type[len('sequence<'):-1]
        return {'type': 'array', 'items': _json_type(inner, None)}
    if ros_type in _JSON_TYPES:
        return {'type': _JSON_TYPES[ros_type]}
    if 'int' in ros_type or ros_type in ('octet', 'char'):
        return {'type': 'integer'}
    package, _, name = ros_type.partition('/')
    module = __import__(f'{package}.msg', fromlist=[name])
    return json_schema(getattr(module, name))


def json_schema(msg_class: Any, title: str | None = None) -> dict[str, Any]:
    """Return a JSON schema (an object of the ROS fields) of a rosidl message class."""
    out: dict[str, Any] = {'type': 'object', 'properties': {
        field: _json_type(tp, msg_class)
        for field, tp in msg_class.get_fields_and_field_types().items()}}
    if title:
        out['title'] = title
    return out


def to_json(msg: Any) -> Any:
    """Return a rosidl message as plain JSON values, field by field (ROS names)."""
    if hasattr(msg, 'get_fields_and_field_types'):
        out = {}
        for field, tp in msg.get_fields_and_field_types().items():
            value = getattr(msg, field)
            # A single `byte` field (DiagnosticStatus.level) is a 1-byte bytes object.
            out[field] = (int.from_bytes(value, 'little') if tp in ('octet', 'byte')
                          else to_json(value))
        return out
    if isinstance(msg, (str, bool, int, float)):
        return msg
    return [to_json(v) for v in msg]  # sequences: array.array, lists


def _timestamp(t_ns: int) -> fm.Timestamp:
    return fm.Timestamp(t_ns // 1_000_000_000, t_ns % 1_000_000_000)


def _vec(v: tuple[float, float, float]) -> fm.Vector3:
    return fm.Vector3(x=v[0], y=v[1], z=v[2])


def _pose(s: scene.Shape) -> fm.Pose:
    x, y, z, w = s.rotation
    return fm.Pose(position=_vec(s.position), orientation=fm.Quaternion(x=x, y=y, z=z, w=w))


def scene_update(t_ns: int, shapes: list[scene.Shape]) -> fm.SceneUpdate:
    """Return the Foxglove SceneUpdate of the scene's shapes (one entity per shape)."""
    entities = []
    for s in shapes:
        color = fm.Color(r=s.color[0], g=s.color[1], b=s.color[2], a=s.color[3])
        kwargs: dict[str, Any] = {}
        if s.kind == 'sphere':
            kwargs['spheres'] = [fm.SpherePrimitive(pose=_pose(s), size=_vec(s.scale),
                                                    color=color)]
        elif s.kind == 'cube':
            kwargs['cubes'] = [fm.CubePrimitive(pose=_pose(s), size=_vec(s.scale),
                                                color=color)]
        elif s.kind == 'cylinder':
            kwargs['cylinders'] = [fm.CylinderPrimitive(
                pose=_pose(s), size=_vec(s.scale), bottom_scale=1.0, top_scale=1.0,
                color=color)]
        else:
            kwargs['texts'] = [fm.TextPrimitive(pose=_pose(s), billboard=True,
                                                font_size=s.scale[2], color=color,
                                                text=s.text)]
        entities.append(fm.SceneEntity(timestamp=_timestamp(t_ns), frame_id='substrate',
                                       id=s.name, **kwargs))
    return fm.SceneUpdate(entities=entities)


def frame_transforms(t_ns: int, frames: list[scene.Frame]) -> fm.FrameTransforms:
    """Return the Foxglove FrameTransforms of the scene's frames (true metres)."""
    return fm.FrameTransforms(transforms=[
        fm.FrameTransform(timestamp=_timestamp(t_ns), parent_frame_id=f.parent,
                          child_frame_id=f.child, translation=_vec(f.translation),
                          rotation=fm.Quaternion(x=f.rotation[0], y=f.rotation[1],
                                                 z=f.rotation[2], w=f.rotation[3]))
        for f in frames])


class LiveNode:
    """A Foxglove WebSocket server fed from the running workcell's topics."""

    def __init__(self, node: Node, host: str, port: int, rate: float,
                 stream_rate: float = DEFAULT_STREAM_RATE) -> None:
        self.node = node
        self.stream_period = 1.0 / stream_rate if stream_rate > 0 else 0.0
        #: Wall time each JSON stream last logged a message.
        self._streamed: dict[str, float] = {}
        self.view = WorkcellView(node, forward=self._forward)
        self.period = 1.0 / rate if rate > 0 else 0.0
        self.host = host
        try:
            self.server = foxglove.start_server(name='afm_ros workcell', host=host, port=port)
        except RuntimeError as exc:  # FoxgloveError: e.g. the port is taken
            raise NodeExit(EXIT_CONFIG, f'cannot serve ws://{host}:{port}: {exc}; choose '
                           f'another --port (0: any free one)') from None
        self.streams: dict[str, foxglove.Channel] = {}
        for topic, ros_type in STREAMED.items():
            package, _, name = ros_type.partition('/msg/')
            cls = getattr(__import__(f'{package}.msg', fromlist=[name]), name)
            self.streams[topic] = foxglove.Channel(topic, schema=json_schema(cls, ros_type))
        self.height_error = foxglove.Channel('/workcell/height_error', schema={
            'type': 'object', 'title': 'afm_ros/HeightError', 'properties': {
                't': {'type': 'number'}, 'height_error': {'type': 'number'},
                'apex_height': {'type': 'number'}, 'set_height': {'type': 'number'}}})
        self.diagnostics = foxglove.Channel('/diagnostics', schema=json_schema(
            DiagnosticArray, 'diagnostic_msgs/msg/DiagnosticArray'))
        self.scene = fc.SceneUpdateChannel('/visualization/scene')
        self.tf = fc.FrameTransformsChannel('/tf')
        self.setpoints: dict[int, float] = {}
        self._apex = channel_names('/interaction').index('apex_height')
        #: Messages logged per channel (JSON streams) and scene updates sent.
        self.sent: dict[str, int] = {}

    def _forward(self, topic: str, msg: Any) -> None:
        if topic == '/height_setpoint':  # kept unthrottled: /interaction pairs with it
            self.setpoints[stamp_ns(msg.header.stamp)] = float(msg.point.z)
            while len(self.setpoints) > SETPOINT_WINDOW:
                del self.setpoints[min(self.setpoints)]
        now = time.monotonic()
        if now - self._streamed.get(topic, -math.inf) < 0.5 * self.stream_period:
            return
        self._streamed[topic] = now
        if topic == '/interaction':
            self._height_error(msg)
        channel = self.streams[topic]
        if channel.has_sinks():
            channel.log(json.dumps(to_json(msg)).encode())
            self.sent[topic] = self.sent.get(topic, 0) + 1

    def _height_error(self, msg: Any) -> None:
        t_ns = stamp_ns(msg.header.stamp)
        target = self.setpoints.get(t_ns)
        if target is None or not self.height_error.has_sinks():
            return
        apex = float(msg.position[self._apex])
        self.height_error.log({'t': t_ns * 1e-9, 'height_error': apex - target,
                               'apex_height': apex, 'set_height': target})

    def _publish_scene(self) -> None:
        shown = self.view.newest()
        if shown is None:
            return
        state, label = shown
        g = self.view.geometry
        self.scene.log(scene_update(state.t_ns, scene.shapes(g, state, label)))
        self.tf.log(frame_transforms(state.t_ns, scene.static_frames(g)
                                     + scene.frames(g, state)))
        self.sent['/visualization/scene'] = self.sent.get('/visualization/scene', 0) + 1

    def _publish_diagnostics(self) -> None:
        if self.diagnostics.has_sinks():
            msg = diagnostic_array(self.view.last_stamp, self.view.statuses())
            self.diagnostics.log(json.dumps(to_json(msg)).encode())

    def run(self) -> int:
        log = self.node.get_logger()
        log.info(f'live: Foxglove WebSocket server on ws://{self.server_address()} '
                 f'(subprotocol foxglove.sdk.v1)')
        try:
            log.info('live: streaming ' + ', '.join(
                [*STREAMED, '/workcell/height_error', '/diagnostics', '/visualization/scene',
                 '/tf']))
            while rclpy.ok():
                # Read at the faster of the two rates; the slower output is due less often.
                read = min(self.period, self.stream_period)
                self.view.pump(read)
                self.view.log_idle()
                if self.view.due(self.period, read):
                    self._publish_scene()
                    self._publish_diagnostics()
        finally:
            self.server.stop()
        return EXIT_OK

    def server_address(self) -> str:
        """Return ``host:port`` the server listens on."""
        return f'{self.host}:{self.server.port}'


def _parse(args: list[str] | None) -> tuple[argparse.Namespace, list[str]]:
    argv = list(sys.argv if args is None else args)
    own = rclpy.utilities.remove_ros_args(argv)
    parser = argparse.ArgumentParser(
        prog='live_node', description='afm_ros live view: a Foxglove WebSocket server '
        'streaming a running workcell (throttled; never part of the lockstep)')
    parser.add_argument('--port', type=int, default=DEFAULT_PORT,
                        help=f'TCP port (0: any free one; default {DEFAULT_PORT})')
    parser.add_argument('--host', default=DEFAULT_HOST,
                        help=f'address to listen on (default {DEFAULT_HOST}; 0.0.0.0: all)')
    parser.add_argument('--rate', type=float, default=DEFAULT_RATE, metavar='HZ',
                        help=f'3D scene updates per wall second at most (0: every tick it '
                        f'sees; default {DEFAULT_RATE:g})')
    parser.add_argument('--stream-rate', type=float, default=DEFAULT_STREAM_RATE,
                        metavar='HZ', help='messages per wall second at most on each JSON '
                        f'stream (0: every message read; default {DEFAULT_STREAM_RATE:g})')
    opts = parser.parse_args(own[1:])
    if opts.rate < 0 or opts.stream_rate < 0 or not 0 <= opts.port <= 65535:
        parser.error('--rate and --stream-rate must be >= 0, --port in 0..65535')
    return opts, argv


def main(args: list[str] | None = None) -> None:
    """Entry point of ``ros2 run afm_ros live_node [--port P] [--host H] [--rate HZ] ...``."""
    opts, argv = _parse(args)
    sys.exit(run_node('live_node', lambda node: LiveNode(
        node, opts.host, opts.port, opts.rate, opts.stream_rate), argv))


if __name__ == '__main__':
    main()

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
Messages <-> pure values at the ROS edge: every rclpy message a node builds, built here.

Builders for what the nodes publish (:func:`header` writes the stamp + frame pair of them
all) and the readers of :mod:`afm_ros.messages` with their errors turned into a
:class:`~afm_ros.nodes.runtime.NodeExit`. Channel names and orders come from
:mod:`afm_ros.topics`.

The per-tick messages also have ``*_cdr`` builders: the same message as CDR bytes, packed by
a :class:`~afm_ros.cdr.Layout` compiled from the typed builder's own message (so the
two cannot differ in shape), ~1 us instead of ~15 us to build and ~10 us to serialize;
:func:`codec` reads them back on a raw subscription (:mod:`afm_ros.nodes.wire`).
"""
from __future__ import annotations

import importlib
from typing import Any, Mapping, Sequence

from builtin_interfaces.msg import Time
from geometry_msgs.msg import PointStamped, PoseStamped, TwistStamped, WrenchStamped
import numpy as np
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState, PointCloud2, PointField
from std_msgs.msg import Header

from afm_ros import messages
from afm_ros.bag import BagError
from afm_ros.cdr import Layout, LayoutCache
from afm_ros.model import dynamics
from afm_ros.model.friction import bristle_rate
from afm_ros.nodes import wire
from afm_ros.nodes.runtime import EXIT_BAD_INPUT, NodeExit
from afm_ros.topics import channel_names, FRAME_ID, SUBSTEP_COLUMNS

stamp_ns = messages.stamp_ns


def message_class(msgtype: str) -> Any:
    """Return the Python class of ``pkg/msg/Type``; BagError if it cannot be imported."""
    package, _, name = msgtype.partition('/msg/')
    try:
        return getattr(importlib.import_module(f'{package}.msg'), name)
    except (ImportError, AttributeError, ValueError):
        raise BagError(f'message type {msgtype} is not installed') from None


def stamp(t_ns: int) -> Time:
    """Return the builtin_interfaces/Time of integer nanoseconds."""
    sec, nanosec = messages.split_ns(t_ns)
    return Time(sec=sec, nanosec=nanosec)


def header(t_ns: int, frame: str = FRAME_ID) -> Header:
    """Return the std_msgs/Header stamped ``t_ns`` (simulation time) in ``frame``."""
    return Header(stamp=stamp(t_ns), frame_id=frame)


def joint_state(topic: str, t_ns: int, position: Sequence[float],
                velocity: Sequence[float] = ()) -> JointState:
    """Return a JointState carrying the channels of ``topic`` (names from the contract)."""
    return JointState(header=header(t_ns), name=list(channel_names(topic)),
                      position=[float(v) for v in position],
                      velocity=[float(v) for v in velocity])


def _joint_layout(key: tuple[str, int, int]) -> JointState:
    topic, n_position, n_velocity = key
    return joint_state(topic, 0, [0.0] * n_position, [0.0] * n_velocity)


_JOINT_LAYOUTS = LayoutCache(_joint_layout)


def joint_state_cdr(topic: str, t_ns: int, position: Sequence[float],
                    velocity: Sequence[float] = ()) -> bytes:
    """Return :func:`joint_state`'s message as CDR bytes (:mod:`afm_ros.nodes.wire`)."""
    layout = _JOINT_LAYOUTS((topic, len(position), len(velocity)))
    return layout.pack(t_ns, (*position, *velocity))


def _tip_values(x: np.ndarray, stage_position: float,
                stage_velocity: float) -> tuple[tuple[float, ...], tuple[float, ...]]:
    return ((x[dynamics.THETA], x[dynamics.Z], stage_position),
            (x[dynamics.THETA_DOT], x[dynamics.Z_DOT], stage_velocity))


def tip_state_msg(t_ns: int, x: np.ndarray, stage_position: float,
                  stage_velocity: float) -> JointState:
    """Return /tip_state: torsion, deflection, stage; positions and velocities."""
    return joint_state('/tip_state', t_ns, *_tip_values(x, stage_position, stage_velocity))


def tip_state_cdr(t_ns: int, x: np.ndarray, stage_position: float,
                  stage_velocity: float) -> bytes:
    """Return :func:`tip_state_msg` as CDR bytes."""
    return joint_state_cdr('/tip_state', t_ns,
                           *_tip_values(x, stage_position, stage_velocity))


def _particle_values(x: np.ndarray,
                     packed: np.ndarray) -> tuple[tuple[float, ...], tuple[float, ...]]:
    rate = bristle_rate(x[dynamics.YP_DOT], x[dynamics.BP], packed[dynamics.P_S0],
                        packed[dynamics.P_FC], packed[dynamics.P_FS], packed[dynamics.P_VS])
    return (x[dynamics.YP], x[dynamics.BP]), (x[dynamics.YP_DOT], rate)


def particle_state_msg(t_ns: int, x: np.ndarray, packed: np.ndarray) -> JointState:
    """Return /particle_state: particle displacement and bristle deflection, and rates."""
    return joint_state('/particle_state', t_ns, *_particle_values(x, packed))


def particle_state_cdr(t_ns: int, x: np.ndarray, packed: np.ndarray) -> bytes:
    """Return :func:`particle_state_msg` as CDR bytes."""
    return joint_state_cdr('/particle_state', t_ns, *_particle_values(x, packed))


def substeps_msg(t_ns: int, rows: np.ndarray) -> PointCloud2:
    """
    Return /plant/substeps: one row per integrator step, float64 columns (t, the state).

    ``sensor_msgs/PointCloud2`` is ROS's stamped table of typed, named columns; the bytes
    come straight from numpy, so a period of a thousand steps costs microseconds, where a
    message object per step costs ~70 us each (measured).
    """
    point_step = 8 * len(SUBSTEP_COLUMNS)
    width = int(rows.shape[0])
    return PointCloud2(
        header=header(t_ns), height=1, width=width,
        fields=[PointField(name=name, offset=8 * i, datatype=PointField.FLOAT64, count=1)
                for i, (name, _) in enumerate(SUBSTEP_COLUMNS)],
        is_bigendian=False, point_step=point_step, row_step=point_step * width,
        is_dense=True, data=np.ascontiguousarray(rows, dtype='<f8').tobytes())


def pose_msg(t_ns: int, y: float, z: float) -> PoseStamped:
    """Return /particle_pose: the particle centre at (0, y, z) in the substrate frame [m]."""
    msg = PoseStamped(header=header(t_ns))
    msg.pose.position.y = float(y)
    msg.pose.position.z = float(z)
    msg.pose.orientation.w = 1.0
    return msg


def wrench_msg(t_ns: int, force_z: float) -> WrenchStamped:
    """Return /piezo_force: the control force u on the cantilever base, force.z [N]."""
    msg = WrenchStamped(header=header(t_ns))
    msg.wrench.force.z = float(force_z)
    return msg


def twist_msg(t_ns: int, velocity_y: float) -> TwistStamped:
    """Return /stage_velocity: the stage velocity, linear.y [m/s]."""
    msg = TwistStamped(header=header(t_ns))
    msg.twist.linear.y = float(velocity_y)
    return msg


def point_msg(t_ns: int, z: float) -> PointStamped:
    """Return /height_setpoint: the set height of the apex centre, point.z [m]."""
    msg = PointStamped(header=header(t_ns))
    msg.point.z = float(z)
    return msg


def diagnostics_msg(t_ns: int, values: Mapping[str, float]) -> JointState:
    """Return /controller/diagnostics: the controller's named internals at ``t_ns``."""
    return JointState(header=header(t_ns), name=list(values),
                      position=[float(v) for v in values.values()])


_DIAGNOSTICS = LayoutCache(lambda names: diagnostics_msg(0, dict.fromkeys(names, 0.0)))


def diagnostics_cdr(t_ns: int, values: Mapping[str, float]) -> bytes:
    """Return :func:`diagnostics_msg` as CDR bytes (a layout per set of names, cached)."""
    return _DIAGNOSTICS(tuple(values)).pack(t_ns, tuple(values.values()))


#: The fixed shapes of the single-value messages (their one non-zero float64 is the value).
_WRENCH = Layout(wrench_msg(0, 0.0))
_TWIST = Layout(twist_msg(0, 0.0))
_POINT = Layout(point_msg(0, 0.0))
_POSE = Layout(pose_msg(0, 0.0, 0.0))
_CLOCK = Layout(Clock(clock=stamp(0)))


def wrench_cdr(t_ns: int, force_z: float) -> bytes:
    """Return :func:`wrench_msg` as CDR bytes (force x, y, z, torque x, y, z)."""
    return _WRENCH.pack(t_ns, (0.0, 0.0, force_z, 0.0, 0.0, 0.0))


def twist_cdr(t_ns: int, velocity_y: float) -> bytes:
    """Return :func:`twist_msg` as CDR bytes (linear x, y, z, angular x, y, z)."""
    return _TWIST.pack(t_ns, (0.0, velocity_y, 0.0, 0.0, 0.0, 0.0))


def point_cdr(t_ns: int, z: float) -> bytes:
    """Return :func:`point_msg` as CDR bytes (x, y, z)."""
    return _POINT.pack(t_ns, (0.0, 0.0, z))


def pose_cdr(t_ns: int, y: float, z: float) -> bytes:
    """Return :func:`pose_msg` as CDR bytes (position x, y, z, orientation x, y, z, w)."""
    return _POSE.pack(t_ns, (0.0, y, z, 0.0, 0.0, 0.0, 1.0))


def clock_cdr(t_ns: int) -> bytes:
    """Return the ``rosgraph_msgs/Clock`` of ``t_ns`` as CDR bytes."""
    return _CLOCK.pack(t_ns, ())


#: The layouts the workcell's own publishers write on the topics the nodes read.
_READ_LAYOUTS = {
    '/piezo_force': _WRENCH, '/stage_velocity': _TWIST, '/height_setpoint': _POINT,
    **{topic: _JOINT_LAYOUTS((topic, len(channel_names(topic)), len(channel_names(topic))))
       for topic in ('/tip_state', '/particle_state')},
}


def codec(topic: str) -> wire.Codec:
    """Return the reader of ``topic``'s raw bytes (one of the lockstep's inputs)."""
    return wire.Codec(topic, _READ_LAYOUTS[topic])


def state_from_msgs(tip: JointState, particle: JointState) -> tuple[np.ndarray, float, float]:
    """Return :func:`afm_ros.messages.state_from_msgs`; a bad message stops the node."""
    try:
        return messages.state_from_msgs(tip, particle)
    except messages.MessageError as exc:
        raise NodeExit(EXIT_BAD_INPUT, str(exc)) from None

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
"""
from __future__ import annotations

import importlib
from typing import Any, Mapping, Sequence

from builtin_interfaces.msg import Time
from geometry_msgs.msg import PointStamped, PoseStamped, TwistStamped, WrenchStamped
import numpy as np
from sensor_msgs.msg import JointState, PointCloud2, PointField
from std_msgs.msg import Header

from afm_ros import messages
from afm_ros.bag import BagError
from afm_ros.model import dynamics
from afm_ros.model.friction import bristle_rate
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


def tip_state_msg(t_ns: int, x: np.ndarray, stage_position: float,
                  stage_velocity: float) -> JointState:
    """Return /tip_state: torsion, deflection, stage; positions and velocities."""
    return joint_state('/tip_state', t_ns,
                       (x[dynamics.THETA], x[dynamics.Z], stage_position),
                       (x[dynamics.THETA_DOT], x[dynamics.Z_DOT], stage_velocity))


def particle_state_msg(t_ns: int, x: np.ndarray, packed: np.ndarray) -> JointState:
    """Return /particle_state: particle displacement and bristle deflection, and rates."""
    rate = bristle_rate(x[dynamics.YP_DOT], x[dynamics.BP], packed[dynamics.P_S0],
                        packed[dynamics.P_FC], packed[dynamics.P_FS], packed[dynamics.P_VS])
    return joint_state('/particle_state', t_ns, (x[dynamics.YP], x[dynamics.BP]),
                       (x[dynamics.YP_DOT], rate))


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


def state_from_msgs(tip: JointState, particle: JointState) -> tuple[np.ndarray, float, float]:
    """Return :func:`afm_ros.messages.state_from_msgs`; a bad message stops the node."""
    try:
        return messages.state_from_msgs(tip, particle)
    except messages.MessageError as exc:
        raise NodeExit(EXIT_BAD_INPUT, str(exc)) from None

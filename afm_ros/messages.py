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
The workcell's messages read as plain values, by channel name (pure: no ROS imports).

The readers take any object with ROS's field names (``header.stamp.sec``, ``name``,
``position``...): an rclpy message in a node, or one decoded from a bag by
:func:`afm_ros.bag.decode.decode`. Channel names and orders come from
:mod:`afm_ros.topics`; a malformed or non-finite message raises :class:`MessageError`
naming the topic.
"""
from __future__ import annotations

import math
from typing import Any, Mapping, Sequence

import numpy as np

from afm_ros.model import dynamics
from afm_ros.topics import channel_names, SUBSTEP_COLUMNS

_NS = 1_000_000_000


class MessageError(ValueError):
    """A workcell message is malformed or carries a non-finite value."""


def stamp_ns(stamp: Any) -> int:
    """Integer nanoseconds of a ``builtin_interfaces/Time``."""
    return int(stamp.sec) * _NS + int(stamp.nanosec)


def split_ns(t_ns: int) -> tuple[int, int]:
    """``(sec, nanosec)`` of integer nanoseconds, as ``builtin_interfaces/Time`` holds them."""
    return int(t_ns // _NS), int(t_ns % _NS)


def named(msg: Any, names: Sequence[str]) -> list[float]:
    """
    Positions of a ``sensor_msgs/JointState`` for ``names``, read by name (NaN if absent).

    A reader by name, not by position, survives a publisher that adds channels.
    """
    index = {name: i for i, name in enumerate(msg.name)}
    position = msg.position
    return [float(position[index[n]]) if n in index else math.nan for n in names]


def check_joint_state(topic: str, msg: Any) -> None:
    """Raise MessageError naming the topic when a JointState is malformed or not finite."""
    names = list(channel_names(topic))
    if list(msg.name) != names or len(msg.position) != len(names) or \
            len(msg.velocity) != len(names):
        raise MessageError(f'{topic}: expected joints {names} with position and velocity, '
                           f'got names={list(msg.name)}')
    values = list(msg.position) + list(msg.velocity)
    if not all(math.isfinite(v) for v in values):
        raise MessageError(f'{topic} at t={stamp_ns(msg.header.stamp)} ns carries a '
                           f'non-finite value: {values}')


def state_from_msgs(tip: Any, particle: Any) -> tuple[np.ndarray, float, float]:
    """
    ``(x, stage position, stage velocity)`` from ``/tip_state`` and ``/particle_state``.

    ``x``: (7,) plant state in :data:`afm_ros.model.dynamics.STATE_NAMES` order (SI);
    the bristle rate on ``/particle_state`` is derived, not a state, and is not read.
    """
    check_joint_state('/tip_state', tip)
    check_joint_state('/particle_state', particle)
    x = np.empty(dynamics.N_STATES)
    x[dynamics.THETA], x[dynamics.Z] = tip.position[0], tip.position[1]
    x[dynamics.THETA_DOT], x[dynamics.Z_DOT] = tip.velocity[0], tip.velocity[1]
    x[dynamics.YP], x[dynamics.BP] = particle.position[0], particle.position[1]
    x[dynamics.YP_DOT] = particle.velocity[0]
    return x, float(tip.position[2]), float(tip.velocity[2])


def substeps_rows(msg: Any) -> np.ndarray:
    """Return the (n, 8) float64 table of a ``/plant/substeps`` PointCloud2 (t, state)."""
    names = [f.name for f in msg.fields]
    expected = [name for name, _ in SUBSTEP_COLUMNS]
    if names != expected or msg.point_step != 8 * len(expected):
        raise MessageError(f'/plant/substeps: expected float64 columns {expected}, '
                           f'got {names}')
    return np.frombuffer(bytes(msg.data), dtype='<f8').reshape(-1, len(expected))


def interaction_values(outputs: Sequence[float], extremes: Mapping[str, float] | None,
                       x: np.ndarray) -> list[float]:
    """
    Return the ``/interaction`` channel values, in :data:`afm_ros.topics.CHANNELS` order.

    ``outputs``: (10,) :data:`afm_ros.model.dynamics.OUTPUT_NAMES` at the tick;
    ``extremes``: the period's extremes by name (:data:`afm_ros.runrecord.EXTREME_KEYS`),
    or None at t_0, where there is no period yet and they are the state's own values
    (``x``: (7,) state).
    """
    if extremes is None:
        extremes = {'separation_min': outputs[dynamics.O_H],
                    'separation_max': outputs[dynamics.O_H],
                    'particle_velocity_max': abs(x[dynamics.YP_DOT]),
                    'normal_force_max': outputs[dynamics.O_F]}
    values = dict(zip(dynamics.OUTPUT_NAMES, outputs)) | dict(extremes)
    return [values[name] for name in channel_names('/interaction')]

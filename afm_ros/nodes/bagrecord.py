"""
Decode a recorded workcell bag back into a :class:`~afm_ros.embedded.RunRecord`.

ROS layer (it deserializes CDR with rclpy and the message packages); used by the
launcher's summary, the re-simulation check and the report.
"""
from __future__ import annotations

import importlib
from pathlib import Path
from typing import Any

import numpy as np
from rclpy.serialization import deserialize_message

from afm_ros import topics
from afm_ros.bag import BagError
from afm_ros.bag.reader import read_config, read_messages
from afm_ros.config import from_parameters, WorkcellConfig
from afm_ros.embedded import EXTREME_KEYS, RunRecord
from afm_ros.model import dynamics
from afm_ros.model.derived import derive
from afm_ros.nodes.common import NodeExit, stamp_ns, state_from_msgs, substeps_rows

_TOPICS = ('/tip_state', '/particle_state', '/interaction', '/piezo_force',
           '/stage_velocity', '/height_setpoint', '/plant/substeps', '/particle_path',
           '/controller/diagnostics')


def message_class(type_name: str) -> type:
    """Return the Python class of rosidl type ``pkg/msg/Type``."""
    pkg, kind, name = type_name.split('/')
    return getattr(importlib.import_module(f'{pkg}.{kind}'), name)


def decode(path: str | Path, topics: tuple[str, ...] | None = None):
    """Yield (topic, message, log_time_ns) for the bag's messages, deserialized."""
    types: dict[str, Any] = {}
    for msg in read_messages(path, topics):
        cls = types.get(msg.type)
        if cls is None:
            cls = types[msg.type] = message_class(msg.type)
        yield msg.topic, deserialize_message(msg.data, cls), msg.log_time_ns


def stored_config(stored: dict[str, Any]) -> WorkcellConfig:
    """Return the validated workcell configuration stored in a bag by the launcher."""
    try:
        raw = stored['parameters']['/**']['ros__parameters']
    except (KeyError, TypeError):
        raise BagError('the stored configuration has no parameters/"/**"/ros__parameters; '
                       'was the bag recorded by the afm_ros launcher?') from None
    return from_parameters(raw)


def record_from_bag(path: str | Path) -> tuple[RunRecord, dict[str, Any]]:
    """Rebuild the per-tick history (and return the stored configuration) of a bag."""
    from afm_ros.bag.reader import topics as bag_topics
    stored = read_config(path)
    present = tuple(t for t in _TOPICS if t in bag_topics(path))
    by_tick: dict[str, dict[int, Any]] = {t: {} for t in present}
    poses: list[tuple[int, float]] = []
    substeps: dict[int, np.ndarray] = {}
    for topic, msg, _ in decode(path, present):
        t_ns = stamp_ns(msg.header.stamp)
        if topic == '/plant/substeps':
            substeps[t_ns] = substeps_rows(msg)
        elif topic == '/particle_path':  # bags of afm_ros before /plant/substeps
            poses.extend((stamp_ns(p.header.stamp), p.pose.position.y) for p in msg.poses)
        else:
            by_tick[topic][t_ns] = msg
    ticks = sorted(by_tick['/tip_state'])
    rec = RunRecord()
    # Per-period extremes on /interaction after the output channels (topics.CHANNELS);
    # the message stamped t_k+1 carries those of period k.
    n_out = len(dynamics.OUTPUT_NAMES)
    extreme_names = [name for name, _ in topics.CHANNELS['/interaction'][n_out:]]
    columns = [extreme_names.index(k) if k in extreme_names else None for k in EXTREME_KEYS]
    extremes = []
    for i, t_ns in enumerate(ticks):
        tip = by_tick['/tip_state'][t_ns]
        part = by_tick['/particle_state'][t_ns]
        try:
            x, stage_position, _ = state_from_msgs(tip, part)
        except NodeExit as exc:
            raise BagError(f'{path}: {exc}') from None
        inter = by_tick.get('/interaction', {}).get(t_ns)
        outputs = (np.array(inter.position[:n_out]) if inter is not None
                   else np.full(n_out, np.nan))
        sp = by_tick.get('/height_setpoint', {}).get(t_ns)
        rec.add_tick(t_ns * 1e-9, x, stage_position, outputs,
                     sp.point.z if sp is not None else np.nan)
        if i > 0:
            ext = inter.position[n_out:] if inter is not None else []
            extremes.append(None if len(ext) < len(extreme_names) else
                            {k: (ext[j] if j is not None else np.nan)
                             for k, j in zip(EXTREME_KEYS, columns)})
    for k, t_ns in enumerate(ticks[:-1]):
        force = by_tick.get('/piezo_force', {}).get(t_ns)
        vel = by_tick.get('/stage_velocity', {}).get(t_ns)
        diag = by_tick.get('/controller/diagnostics', {}).get(t_ns)
        # The table stamped t_k+1 holds the steps of period k.
        table = substeps.get(ticks[k + 1])
        rec.add_period(force.wrench.force.z if force is not None else np.nan,
                       vel.twist.linear.y if vel is not None else np.nan,
                       dict(zip(diag.name, diag.position)) if diag is not None else None,
                       extremes[k],
                       table[:, 0] if table is not None and len(table) else None,
                       table[:, 1:] if table is not None and len(table) else None)
    if ticks:
        rec.end()
    if poses and not substeps:
        poses.sort()
        # Only y_p is on the path: pose y = D_set + y_p (origin below the initial apex).
        d_set = derive(stored_config(stored).plant).d_set
        rec.path = (np.array([rec.t[0]] + [p[0] * 1e-9 for p in poses]),
                    np.array([rec.state[0][dynamics.YP]] + [p[1] - d_set for p in poses]))
    return rec, stored

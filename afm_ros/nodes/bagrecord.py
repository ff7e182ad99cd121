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


def is_long_bag(path: str | Path, config: WorkcellConfig) -> bool:
    """
    Whether the bag's run is long enough that its record should be spooled to disk.

    Long as :func:`afm_ros.report.decimate.is_long` means it (at least ``LONG_PERIODS``
    ticks), judged from the bag's time range without reading its messages.
    """
    from afm_ros.bag.reader import time_range
    from afm_ros.report.decimate import LONG_PERIODS
    start, end = time_range(path)
    return (end - start) * 1e-9 / config.scenario.control_period >= LONG_PERIODS


#: Ticks a message may arrive after (in log time) those of later stamps: the stream
#: topics of tick k leave the plant from a worker thread, ticks later at most.
REORDER_WINDOW = 256


class _Assembler:
    """Append ticks to a record in stamp order from messages in log-time order."""

    def __init__(self, path: Path, rec: RunRecord) -> None:
        self.path, self.rec = path, rec
        n_out = len(dynamics.OUTPUT_NAMES)
        names = [name for name, _ in topics.CHANNELS['/interaction'][n_out:]]
        self.n_out = n_out
        self.n_extremes = len(names)
        self.columns = [names.index(k) if k in names else None for k in EXTREME_KEYS]
        self.pending: dict[int, dict[str, Any]] = {}
        self.last: int | None = None          # stamp of the last tick appended
        self.previous: dict[str, Any] = {}   # its messages (the commands of its period)

    def add(self, topic: str, t_ns: int, msg: Any) -> None:
        if self.last is not None and t_ns <= self.last:
            raise BagError(f'{self.path}: {topic} stamped {t_ns} ns was logged more than '
                           f'{REORDER_WINDOW} ticks after later ticks; cannot assemble')
        self.pending.setdefault(t_ns, {})[topic] = msg
        while len(self.pending) > REORDER_WINDOW:
            self._emit(min(self.pending))

    def finish(self) -> None:
        for t_ns in sorted(self.pending):
            self._emit(t_ns)
        if self.last is not None:
            self.rec.end()

    def _extremes(self, inter: Any) -> dict[str, float] | None:
        ext = inter.position[self.n_out:] if inter is not None else []
        if len(ext) < self.n_extremes:
            return None
        return {k: (ext[j] if j is not None else np.nan)
                for k, j in zip(EXTREME_KEYS, self.columns)}

    def _emit(self, t_ns: int) -> None:
        entry = self.pending.pop(t_ns)
        if '/tip_state' not in entry:
            return  # not a tick of the plant (as before: ticks are the /tip_state stamps)
        if '/particle_state' not in entry:
            raise BagError(f'{self.path}: tick {t_ns} ns has /tip_state but no '
                           f'/particle_state')
        try:
            x, stage_position, _ = state_from_msgs(entry['/tip_state'],
                                                   entry['/particle_state'])
        except NodeExit as exc:
            raise BagError(f'{self.path}: {exc}') from None
        inter = entry.get('/interaction')
        if self.last is not None:
            # Period k-1: commands stamped t_k-1, steps and extremes stamped t_k.
            prev = self.previous
            force, vel = prev.get('/piezo_force'), prev.get('/stage_velocity')
            diag = prev.get('/controller/diagnostics')
            table = entry.get('/plant/substeps')
            kept = table is not None and len(table) > 0
            self.rec.add_period(
                force.wrench.force.z if force is not None else np.nan,
                vel.twist.linear.y if vel is not None else np.nan,
                dict(zip(diag.name, diag.position)) if diag is not None else None,
                self._extremes(inter), table[:, 0] if kept else None,
                table[:, 1:] if kept else None)
        outputs = (np.array(inter.position[:self.n_out]) if inter is not None
                   else np.full(self.n_out, np.nan))
        sp = entry.get('/height_setpoint')
        self.rec.add_tick(t_ns * 1e-9, x, stage_position, outputs,
                          sp.point.z if sp is not None else np.nan)
        self.last, self.previous = t_ns, entry


def record_from_bag(path: str | Path, spool_dir: str | Path | None = None
                    ) -> tuple[RunRecord, dict[str, Any]]:
    """
    Rebuild the per-tick history (and return the stored configuration) of a bag.

    Messages are read once, in log-time order, and ticks appended as they complete
    (:data:`REORDER_WINDOW` ticks held at most); ``spool_dir``: the record spools its
    blocks there, so a bag of 1e6 periods is read in bounded memory.
    """
    from afm_ros.bag.reader import topics as bag_topics
    stored = read_config(path)
    present = tuple(t for t in _TOPICS if t in bag_topics(path))
    rec = RunRecord(spool_dir)
    assembler = _Assembler(Path(path), rec)
    poses: list[tuple[int, float]] = []
    for topic, msg, _ in decode(path, present):
        if topic == '/particle_path':  # bags of afm_ros before /plant/substeps
            poses.extend((stamp_ns(p.header.stamp), p.pose.position.y) for p in msg.poses)
            continue
        value = substeps_rows(msg) if topic == '/plant/substeps' else msg
        assembler.add(topic, stamp_ns(msg.header.stamp), value)
    assembler.finish()
    if poses and rec.substeps.n_kept == 0:
        poses.sort()
        # Only y_p is on the path: pose y = D_set + y_p (origin below the initial apex).
        d_set = derive(stored_config(stored).plant).d_set
        rec.path = (np.array([rec.t[0]] + [p[0] * 1e-9 for p in poses]),
                    np.array([rec.state[0][dynamics.YP]] + [p[1] - d_set for p in poses]))
    return rec, stored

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
A recorded workcell bag read back as a :class:`~afm_ros.runrecord.RunRecord` (pure).

Messages are decoded in plain Python (:mod:`afm_ros.bag.decode`) and read by channel name
(:mod:`afm_ros.messages`); used by the launcher's summary, the re-simulation and replay
checks and the report.
"""
from __future__ import annotations

from pathlib import Path
import tempfile
from typing import Any

import numpy as np

from afm_ros.bag import BagError
from afm_ros.bag.decode import decode
from afm_ros.bag.names import bag_namespace, contract_topics
from afm_ros.bag.reader import read_config, time_range
from afm_ros.bag.reader import topics as bag_topics
from afm_ros.config import from_parameters, WorkcellConfig
from afm_ros.messages import MessageError, named, stamp_ns, state_from_msgs, substeps_rows
from afm_ros.model import dynamics
from afm_ros.runrecord import EXTREME_KEYS, RunRecord

#: The topics a record is built from (those the bag has).
RECORD_TOPICS = ('/tip_state', '/particle_state', '/interaction', '/piezo_force',
                 '/stage_velocity', '/height_setpoint', '/plant/substeps',
                 '/controller/diagnostics')

#: Ticks a message may arrive after (in log time) those of later stamps: the stream
#: topics of tick k leave the plant from a worker thread, ticks later at most.
REORDER_WINDOW = 256


def stored_parameters(stored: dict[str, Any]) -> dict[str, Any]:
    """Return the ROS parameters (nested) of a run configuration stored by the launcher."""
    try:
        raw = stored['parameters']['/**']['ros__parameters']
    except (KeyError, TypeError):
        raise BagError('the stored configuration has no parameters/"/**"/ros__parameters; '
                       'was the bag recorded by the afm_ros launcher?') from None
    if not isinstance(raw, dict):
        raise BagError('the stored ros__parameters are not a mapping')
    return raw


def stored_config(stored: dict[str, Any]) -> WorkcellConfig:
    """Return the validated workcell configuration stored in a bag by the launcher."""
    return from_parameters(stored_parameters(stored))


def is_long_bag(path: str | Path, config: WorkcellConfig) -> bool:
    """
    Whether the bag's run is long enough that its record should be spooled to disk.

    Long as :func:`afm_ros.report.decimate.is_long` means it (at least ``LONG_PERIODS``
    ticks), judged from the bag's time range without reading its messages.
    """
    # Here, not at the top: afm_ros.report loads matplotlib, which reading a bag needs not.
    from afm_ros.report.decimate import LONG_PERIODS
    start, end = time_range(path)
    return (end - start) * 1e-9 / config.scenario.control_period >= LONG_PERIODS


class _Assembler:
    """Append ticks to a record in stamp order from messages in log-time order."""

    def __init__(self, path: Path, rec: RunRecord) -> None:
        self.path, self.rec = path, rec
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

    @staticmethod
    def _extremes(inter: Any) -> dict[str, float] | None:
        """Return the period's extremes on ``/interaction``, by name (None: it has none)."""
        if inter is None or not set(EXTREME_KEYS) & set(inter.name):
            return None
        return dict(zip(EXTREME_KEYS, named(inter, EXTREME_KEYS)))

    def _emit(self, t_ns: int) -> None:
        entry = self.pending.pop(t_ns)
        if '/tip_state' not in entry:
            return  # not a tick of the plant (ticks are the /tip_state stamps)
        if '/particle_state' not in entry:
            raise BagError(f'{self.path}: tick {t_ns} ns has /tip_state but no '
                           f'/particle_state')
        try:
            x, stage_position, _ = state_from_msgs(entry['/tip_state'],
                                                   entry['/particle_state'])
        except MessageError as exc:
            raise BagError(f'{self.path}: {exc}') from None
        inter = entry.get('/interaction')
        if self.last is not None:
            # Period k-1: commands stamped t_k-1, steps and extremes stamped t_k.
            prev = self.previous
            force, vel = prev.get('/piezo_force'), prev.get('/stage_velocity')
            diag = prev.get('/controller/diagnostics')
            table = entry.get('/plant/substeps')
            steps = table if table is not None and len(table) > 0 else None
            self.rec.add_period(
                force.wrench.force.z if force is not None else np.nan,
                vel.twist.linear.y if vel is not None else np.nan,
                dict(zip(diag.name, diag.position)) if diag is not None else None,
                self._extremes(inter), steps[:, 0] if steps is not None else None,
                steps[:, 1:] if steps is not None else None)
        outputs = np.array(named(inter, dynamics.OUTPUT_NAMES) if inter is not None
                           else [np.nan] * len(dynamics.OUTPUT_NAMES))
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
    stored = read_config(path)
    known = bag_topics(path)  # opens every file of the bag: once, not per topic
    # By contract name: a namespaced bag (/cell1/tip_state) reads as any other.
    known = contract_topics(known, bag_namespace(path, known))
    present = tuple(t for t in RECORD_TOPICS if t in known)
    rec = RunRecord(spool_dir)
    assembler = _Assembler(Path(path), rec)
    for topic, msg, _ in decode(path, present):
        try:
            value = substeps_rows(msg) if topic == '/plant/substeps' else msg
        except MessageError as exc:
            raise BagError(f'{path}: {exc}') from None
        assembler.add(topic, stamp_ns(msg.header.stamp), value)
    assembler.finish()
    return rec, stored


#: Spool folders of the records :func:`load_run` returned, removed at the process's exit.
_SPOOLS: list[tempfile.TemporaryDirectory[str]] = []


def load_run(bag: str | Path,
             spool_dir: str | Path | None = None) -> tuple[RunRecord, WorkcellConfig]:
    """
    Return (RunRecord, WorkcellConfig) of a bag recorded by the launcher.

    A long run's record (:func:`is_long_bag`) spools its blocks to ``spool_dir`` or, when
    None, to a temporary folder that lives until the process exits, so a bag of 1e6 periods
    is read in bounded memory.
    """
    config = stored_config(read_config(bag))
    spool = None
    if is_long_bag(bag, config):
        if spool_dir is None:
            _SPOOLS.append(tempfile.TemporaryDirectory(prefix='afm_report_'))
            spool_dir = _SPOOLS[-1].name
        spool = spool_dir
    record, _ = record_from_bag(bag, spool_dir=spool)
    return record, config

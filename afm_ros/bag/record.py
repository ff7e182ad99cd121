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

Used by the launcher's summary, the re-simulation and replay checks and the report. Two
readers give the same record, value for value: the column reader
(:mod:`afm_ros.bag.columnar`: batches of chunks read with numpy through each topic's CDR
layout, the ticks assembled with array operations) takes the bags the recorder writes, and
anything it does not take goes to the message reader here, from the start: messages decoded
in plain Python (:mod:`afm_ros.bag.decode`), read by channel name (:mod:`afm_ros.messages`)
and assembled one tick at a time, as below. On a 100 nm push's bag (103 001 ticks, 930 209
messages) :func:`load_run` took 2.9 s by columns against 21.6-22.0 s by messages (fresh
processes, alternated, two each; docs/BAGS.md).

Ticks are assembled by header stamp, whatever the log-time order across topics: a tick is
complete once every topic with messages still to come has moved past its stamp (the
recorder logs each topic in stamp order: docs/BAGS.md), so a topic logged thousands of
ticks behind the others (a sample repaired late by reliability) only holds that many ticks
in memory (:data:`MAX_PENDING` at most).

A bag recorded with ``workcell.stream_stride`` S > 1 holds ``/interaction`` at the ticks
k with k % S == 0 and at the last tick only. The outputs of the ticks between are computed
from the recorded state as the plant computes what it publishes,
``dynamics.interaction(x, y_c, packed)`` (x from ``/tip_state`` and ``/particle_state``,
the stage position y_c from ``/tip_state``, ``packed`` from the bag's stored
configuration): the record's ``outputs`` are those of a stride-1 bag, bit for bit. The
per-period extremes are not recoverable between the samples: the ``/interaction`` of tick
k carries the extremes over every period since the previous sample (the stride window),
and each period of that window gets them in ``record.extremes`` (bounds of the period's
own: the window's minimum is at most the period's, its maxima at least the period's).
Periods of a window whose sample is missing (a run stopped early) have none (nan).
"""
from __future__ import annotations

from contextlib import contextmanager
import gc
import heapq
from pathlib import Path
import tempfile
from typing import Any, Iterator

import numpy as np

from afm_ros import runrecord
from afm_ros.bag import BagError
from afm_ros.bag.columnar import read_columns, Unsupported
from afm_ros.bag.decode import decode
from afm_ros.bag.integrity import summary_counts
from afm_ros.bag.names import bag_namespace, contract_name, contract_topics
from afm_ros.bag.reader import _McapFile, mcap_files, read_config, time_range
from afm_ros.config import from_parameters, WorkcellConfig
from afm_ros.messages import MessageError, named, stamp_ns, state_from_msgs, substeps_rows
from afm_ros.model import dynamics
from afm_ros.model.derived import derive
from afm_ros.params import ParameterError
from afm_ros.runrecord import EXTREME_KEYS, RunRecord

#: The topics a record is built from (those the bag has).
RECORD_TOPICS = ('/tip_state', '/particle_state', '/interaction', '/piezo_force',
                 '/stage_velocity', '/height_setpoint', '/plant/substeps',
                 '/controller/diagnostics')

#: Read the bag column by column where it can be (:mod:`afm_ros.bag.columnar`); False: the
#: message reader below always (the reference the column reader is tested against).
COLUMNAR = True

#: Stamps held at least before the oldest is assembled: room for a topic's messages out of
#: stamp order by up to this many ticks (a bag recorded without the recorder's per-topic
#: order, as ``ros2 bag record`` writes it).
REORDER_WINDOW = 256

#: Stamps held at most (the memory bound): beyond, the oldest is assembled whether or not
#: every topic moved past it, and a message of its stamp logged later is an error.
MAX_PENDING = 16384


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

    Long as :func:`afm_ros.report.decimate.is_long` means it (at least
    :data:`afm_ros.runrecord.LONG_PERIODS` ticks), judged from the bag's time range without
    reading its messages.
    """
    start, end = time_range(path)
    return (end - start) * 1e-9 / config.scenario.control_period >= runrecord.LONG_PERIODS


class _Assembler:
    """Append ticks to a record in stamp order from messages in log-time order."""

    def __init__(self, path: Path, rec: RunRecord, counts: dict[str, int] | None,
                 config: WorkcellConfig | None) -> None:
        self.path, self.rec = path, rec
        self.pending: dict[int, dict[str, Any]] = {}
        self.stamps: list[int] = []          # heap of the pending stamps
        #: Messages still to come per topic (None: the bag's summary does not count them).
        self.left = None if counts is None else {t: n for t, n in counts.items() if n > 0}
        self.newest: dict[str, int] = {}     # per topic the newest stamp read
        #: A lower bound of the oldest newest stamp among the topics :meth:`_passed` asks
        #: about: stamps only grow and topics with messages to come only leave, so it stays
        #: a bound until a topic first appears in a bag without counts (reset to -1).
        self.low = -1
        self.last: int | None = None          # stamp of the last tick assembled
        self.done: int | None = None          # the newest stamp assembled (tick or not)
        self.previous: dict[str, Any] = {}   # its messages (the commands of its period)
        #: Plant constants for the outputs of ticks without /interaction (None: no config).
        self.packed = (None if config is None
                       else dynamics.pack(config.plant, derive(config.plant)))
        #: Ticks between two /interaction samples: (period or None, tick) argument tuples
        #: held until the sample that carries their window's extremes.
        self.window: list[tuple[tuple[Any, ...] | None, tuple[Any, ...]]] = []
        self.stride = 1 if config is None else config.workcell.stream_stride

    def add(self, topic: str, t_ns: int, msg: Any) -> None:
        if self.done is not None and t_ns <= self.done:
            raise BagError(f'{self.path}: {topic} stamped {t_ns} ns was logged after the '
                           f'stamps up to {self.done} ns were assembled (out of stamp order '
                           f'on its topic by more than {REORDER_WINDOW} ticks, or more than '
                           f'{MAX_PENDING} ticks behind the other topics); cannot assemble')
        entry = self.pending.get(t_ns)
        if entry is None:
            entry = self.pending[t_ns] = {}
            heapq.heappush(self.stamps, t_ns)
        entry[topic] = msg  # the last message of a stamp and topic is the one kept
        newest = self.newest.get(topic)
        if newest is None or t_ns > newest:
            if newest is None and self.left is None:
                self.low = -1  # a topic joined the ones _passed waits for
            self.newest[topic] = t_ns
        if self.left is not None and topic in self.left:
            self.left[topic] -= 1
            if not self.left[topic]:
                del self.left[topic]
        while len(self.pending) > REORDER_WINDOW and (
                len(self.pending) > MAX_PENDING or self._passed(self.stamps[0])):
            self._emit(heapq.heappop(self.stamps))

    def _passed(self, t_ns: int) -> bool:
        """Whether every topic with messages still to come has read past ``t_ns``."""
        if self.low > t_ns:  # most calls: the bound, not a pass over the topics
            return True
        live = self.newest if self.left is None else self.left
        self.low = min((self.newest.get(topic, -1) for topic in live), default=-1)
        return not live or self.low > t_ns

    def finish(self) -> None:
        while self.stamps:
            self._emit(heapq.heappop(self.stamps))
        self._flush(None, len(self.window))
        if self.last is not None:
            self.rec.end()

    @staticmethod
    def _extremes(inter: Any) -> dict[str, float] | None:
        """Return the extremes on ``/interaction`` (of its window), by name (None: none)."""
        if inter is None or not set(EXTREME_KEYS) & set(inter.name):
            return None
        return dict(zip(EXTREME_KEYS, named(inter, EXTREME_KEYS)))

    def _flush(self, extremes: dict[str, float] | None, n: int) -> None:
        """Append the oldest ``n`` held ticks, their periods with ``extremes``."""
        for period, tick in self.window[:n]:
            if period is not None:
                force, velocity, diagnostics, log_t, log_x = period
                self.rec.add_period(force, velocity, diagnostics, extremes, log_t, log_x)
            self.rec.add_tick(*tick)
        del self.window[:n]

    def _outputs(self, x: np.ndarray, stage_position: float) -> np.ndarray:
        """Return the outputs of a tick without /interaction, as the plant computes them."""
        if self.packed is None:  # no stored configuration: no plant constants
            return np.full(len(dynamics.OUTPUT_NAMES), np.nan)
        # The plant publishes Plant.advance's (Plant.outputs() at t_0): this function of
        # the state it publishes on /tip_state and /particle_state.
        return dynamics.interaction(x, stage_position, self.packed)

    def _emit(self, t_ns: int) -> None:
        entry = self.pending.pop(t_ns)
        self.done = t_ns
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
        period = None
        if self.last is not None:
            # Period k-1: commands stamped t_k-1, steps and extremes stamped t_k.
            prev = self.previous
            force, vel = prev.get('/piezo_force'), prev.get('/stage_velocity')
            diag = prev.get('/controller/diagnostics')
            table = entry.get('/plant/substeps')
            steps = table if table is not None and len(table) > 0 else None
            period = (force.wrench.force.z if force is not None else np.nan,
                      vel.twist.linear.y if vel is not None else np.nan,
                      dict(zip(diag.name, diag.position)) if diag is not None else None,
                      steps[:, 0] if steps is not None else None,
                      steps[:, 1:] if steps is not None else None)
        if inter is not None:
            outputs = np.array(named(inter, dynamics.OUTPUT_NAMES))
        else:
            outputs = self._outputs(x, stage_position)
        sp = entry.get('/height_setpoint')
        self.window.append((period, (t_ns * 1e-9, x, stage_position, outputs,
                                     sp.point.z if sp is not None else np.nan)))
        if inter is not None:
            self._flush(self._extremes(inter), len(self.window))
        elif len(self.window) > self.stride:  # a window without its sample: none known
            self._flush(None, len(self.window) - self.stride)
        self.last, self.previous = t_ns, entry


def _topic_counts(path: str | Path) -> tuple[dict[str, str], dict[str, int] | None]:
    """Return the bag's ``{topic: type}`` and its summary's messages per topic (or None)."""
    known: dict[str, str] = {}
    summaries = []
    for file in mcap_files(path):  # opens every file of the bag: once
        with _McapFile(file) as mcap:
            known.update(mcap.topics())
            summaries.append(mcap.summary)
    return known, summary_counts(summaries)


def record_from_bag(path: str | Path, spool_dir: str | Path | None = None
                    ) -> tuple[RunRecord, dict[str, Any]]:
    """
    Rebuild the per-tick history (and return the stored configuration) of a bag.

    By columns where the column reader takes the bag (:data:`COLUMNAR`), else message by
    message: read once, in log-time order, and ticks appended in stamp order as they
    complete (at least :data:`REORDER_WINDOW`, at most :data:`MAX_PENDING` stamps held);
    ticks without ``/interaction`` (``workcell.stream_stride`` > 1) get the outputs the
    plant computes from their state (module docstring). ``spool_dir``: the record spools
    its blocks there, so a bag of 1e6 periods is read in bounded memory.
    """
    stored = read_config(path)
    try:
        config: WorkcellConfig | None = stored_config(stored)
    except (BagError, ParameterError):
        config = None  # not recorded by the launcher: no outputs computed (nan)
    known, counts = _topic_counts(path)
    # By contract name: a namespaced bag (/cell1/tip_state) reads as any other.
    ns = bag_namespace(path, known)
    known = contract_topics(known, ns)
    present = tuple(t for t in RECORD_TOPICS if t in known)
    if counts is not None:
        counts = {contract_name(t, ns): n for t, n in counts.items()}
        counts = {t: counts.get(t, 0) for t in present}
    if COLUMNAR:
        rec = RunRecord(spool_dir)
        try:
            with _collector_paused():
                read_columns(str(path), present, counts, rec, config, ns,
                             (REORDER_WINDOW, MAX_PENDING))
            return rec, stored
        except Unsupported:
            pass  # the message reader takes the bag, or names its problem
    rec = RunRecord(spool_dir)  # anew: a spooled record truncates its files
    assembler = _Assembler(Path(path), rec, counts, config)
    with _collector_paused():
        for topic, msg, _ in decode(path, present):
            try:
                value = substeps_rows(msg) if topic == '/plant/substeps' else msg
            except MessageError as exc:
                raise BagError(f'{path}: {exc}') from None
            assembler.add(topic, stamp_ns(msg.header.stamp), value)
        assembler.finish()
    return rec, stored


@contextmanager
def _collector_paused() -> Iterator[None]:
    """
    Run the block with Python's cyclic garbage collector off (as it was after).

    Reading a bag allocates a few objects per message (records, decoded messages) that
    reference counting frees, and almost no cycles, yet each allocation counts toward the
    collector's next pass. A 100 nm run's 724 207 messages: 33.4 s to read into a record
    with it, 24.3 s without, in one process (the collector's 2 210 passes found 1 542
    cyclic objects in all).
    """
    enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if enabled:
            gc.enable()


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

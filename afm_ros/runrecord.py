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
The history of a run: :class:`RunRecord`, its per-period integrator steps and views.

Pure (numpy). Every per-tick quantity is a :class:`afm_ros.columns.Column` (flat memory,
optionally spooled to raw files); the controller diagnostics a
:class:`afm_ros.columns.Diagnostics` matrix; the integrator steps of the periods the
sub-step policy keeps (``WorkcellParams.keeps_substeps``) a :class:`SubstepLog` of flat
columns with per-period offsets. Written by :func:`afm_ros.embedded.run_embedded` and
:func:`afm_ros.nodes.bagrecord.record_from_bag`; read by the metrics and the report, block
by block when spooled.
"""
from __future__ import annotations

from pathlib import Path
from typing import Iterator, Mapping, overload, Sequence

import numpy as np

from afm_ros.columns import BLOCK, Column, Diagnostics, put_floats, Rows
from afm_ros.model import dynamics


class SubstepView:
    """Per-period sequence of one side (times or states) of the kept integrator steps."""

    def __init__(self, log: SubstepLog, which: str) -> None:
        self._log, self._which = log, which

    def __len__(self) -> int:
        return self._log.n_periods

    @overload
    def __getitem__(self, k: int) -> np.ndarray:
        ...

    @overload
    def __getitem__(self, k: slice) -> list[np.ndarray]:
        ...

    def __getitem__(self, k: int | slice) -> np.ndarray | list[np.ndarray]:
        if isinstance(k, slice):
            return [self[i] for i in range(*k.indices(len(self)))]
        t, x = self._log.period(k)
        return t if self._which == 't' else x

    def __iter__(self) -> Iterator[np.ndarray]:
        for t, x in self._log.periods():
            yield t if self._which == 't' else x

    def __bool__(self) -> bool:
        return len(self) > 0


class SubstepLog:
    """
    The integrator steps of the kept periods: flat (m,) times, (m, 7) states and offsets.

    ``offset[k]`` is where period k's steps start; a period not kept has none. Each period
    holds its steps after t_k (the last one ends on t_k+1), as ``Plant.advance``'s log
    without its first row.
    """

    def __init__(self, n_states: int, block: int = BLOCK,
                 spool: Path | None = None) -> None:
        def path(name: str) -> Path | None:
            return None if spool is None else spool / f'{name}.bin'
        self.t = Column(block=block, path=path('substep_t'))
        self.x = Column((n_states,), block=block, path=path('substep_x'))
        self.offset = Column(dtype=np.int64, block=block, path=path('substep_offset'))
        self.n_kept = 0
        self._n_steps = 0   # len(self.t), without asking it every period

    @property
    def n_periods(self) -> int:
        """Return the number of periods appended (kept or not)."""
        return len(self.offset)

    def add(self, t: np.ndarray | None, x: np.ndarray | None) -> None:
        """Append one period's steps (None or empty: not kept)."""
        self.offset.append(self._n_steps)
        if t is not None and len(t):
            self.t.extend(t)
            self.x.extend(x)
            self._n_steps = len(self.t)
            self.n_kept += 1

    def bounds(self, k0: int, k1: int) -> np.ndarray:
        """Return the step offsets of periods k0..k1 (k1 - k0 + 1 entries)."""
        off = self.offset.read(k0, k1 + 1)
        if k1 >= self.n_periods:
            off = np.append(off, len(self.t))
        return off

    def period(self, k: int) -> tuple[np.ndarray, np.ndarray]:
        """Return (times, states) of period k (empty if not kept)."""
        k = k + self.n_periods if k < 0 else k
        if not 0 <= k < self.n_periods:
            raise IndexError(f'period {k} out of range for {self.n_periods} periods')
        a, b = self.bounds(k, k + 1)
        return self.t.read(a, b), self.x.read(a, b)

    def periods(self, k0: int = 0, k1: int | None = None
                ) -> Iterator[tuple[np.ndarray, np.ndarray]]:
        """Yield (times, states) of periods k0..k1-1, reading a block at a time."""
        k1 = self.n_periods if k1 is None else min(k1, self.n_periods)
        for a in range(k0, k1, self.offset.block):
            z = min(a + self.offset.block, k1)
            off = self.bounds(a, z)
            ts, xs = self.t.read(off[0], off[-1]), self.x.read(off[0], off[-1])
            for j in range(z - a):
                lo, hi = off[j] - off[0], off[j + 1] - off[0]
                yield ts[lo:hi], xs[lo:hi]

    def counts(self, k0: int = 0, k1: int | None = None) -> np.ndarray:
        """Return the number of kept steps of periods k0..k1-1."""
        k1 = self.n_periods if k1 is None else min(k1, self.n_periods)
        return np.diff(self.bounds(k0, k1)) if k1 > k0 else np.zeros(0, np.int64)

    def kept_ranges(self) -> list[tuple[int, int]]:
        """Return the maximal runs [k0, k1) of consecutive kept periods."""
        ranges: list[tuple[int, int]] = []
        start = None
        for a in range(0, self.n_periods, self.offset.block):
            kept = self.counts(a, a + self.offset.block) > 0
            for j, on in enumerate(kept):
                if on and start is None:
                    start = a + j
                elif not on and start is not None:
                    ranges.append((start, a + j))
                    start = None
        if start is not None:
            ranges.append((start, self.n_periods))
        return ranges


#: A run is long from this many periods on: a record read from a bag spools to disk
#: (:func:`afm_ros.bag.record.is_long_bag`), and the report draws it from envelopes (as it
#: does when some period did not keep its integrator steps: ``report.decimate.is_long``).
LONG_PERIODS = 20000
#: Columns of :attr:`RunRecord.extremes`: ``PeriodResult.extremes`` over every step.
EXTREME_KEYS = ('separation_min', 'separation_max', 'particle_velocity_max',
                'normal_force_max')
#: Column of each key in :attr:`RunRecord.extremes` (read the extremes by name).
EXTREME_INDEX: dict[str, int] = {key: i for i, key in enumerate(EXTREME_KEYS)}
_NO_EXTREMES = (np.nan,) * len(EXTREME_KEYS)
_PER_TICK = (('t', ()), ('state', (dynamics.N_STATES,)), ('stage_position', ()),
             ('outputs', (len(dynamics.OUTPUT_NAMES),)), ('set_height', ()), ('force', ()),
             ('stage_velocity', ()), ('extremes', (len(EXTREME_KEYS),)))


class RunRecord:
    """
    History of a run: tick k at t_k = k T, ``n_ticks + 1`` rows per tick column.

    Columns (:class:`afm_ros.columns.Column`, float64; index, slice, iterate or
    ``np.asarray``): ``t`` [s], ``state`` (n, 7) in :data:`dynamics.STATE_NAMES` order,
    ``stage_position`` [m], ``outputs`` (n, 10) the interaction outputs at t_k,
    ``set_height`` [m]; ``force`` [N] and ``stage_velocity`` [m/s] held over
    [t_k, t_k+1) (last entry: nan). Per period k: ``extremes`` (n - 1, 4) of
    :data:`EXTREME_KEYS` over every integrator step, ``diagnostics`` (dicts with the
    first period's keys), and, for the periods the policy keeps, every integrator step
    after t_k (``substep_t[k]`` (m,), ``substep_x[k]`` (m, 7); empty when not kept).
    ``path``: (t, y_p) between ticks of a bag older than ``/plant/substeps``, else None.

    ``spool_dir``: full blocks of every column are appended to raw float64 files there
    (``<column>.bin``, C order) and freed.
    """

    def __init__(self, spool_dir: str | Path | None = None, block: int = BLOCK) -> None:
        self.spool_dir = None if spool_dir is None else Path(spool_dir)
        if self.spool_dir is not None:
            self.spool_dir.mkdir(parents=True, exist_ok=True)
        cols = {name: Column(shape, block=block, path=self._file(name))
                for name, shape in _PER_TICK}
        # The columns of _PER_TICK, one attribute each (named, so that they are typed).
        self.t: Column = cols['t']
        self.state: Column = cols['state']
        self.stage_position: Column = cols['stage_position']
        self.outputs: Column = cols['outputs']
        self.set_height: Column = cols['set_height']
        self.force: Column = cols['force']
        self.stage_velocity: Column = cols['stage_velocity']
        self.extremes: Column = cols['extremes']
        # One row per tick and one per period, each through one buffer (see Rows); end()
        # appends the last tick's nan commands to force and stage_velocity directly.
        self._tick = Rows([self.t, self.state, self.stage_position, self.outputs,
                           self.set_height])
        self._period = Rows([self.force, self.stage_velocity, self.extremes])
        self.diagnostics = Diagnostics(block, self._file('diagnostics'))
        self.substeps = SubstepLog(dynamics.N_STATES, block, self.spool_dir)
        self.path: tuple[np.ndarray, np.ndarray] | None = None
        self.wall_time = 0.0

    def _file(self, name: str) -> Path | None:
        return None if self.spool_dir is None else self.spool_dir / f'{name}.bin'

    @property
    def substep_t(self) -> SubstepView:
        """Return the times [s] of the kept integrator steps, one array per period."""
        return SubstepView(self.substeps, 't')

    @property
    def substep_x(self) -> SubstepView:
        """States of the kept integrator steps, one (m, 7) array per period."""
        return SubstepView(self.substeps, 'x')

    @property
    def n_periods(self) -> int:
        """Return the number of complete control periods (ticks minus one)."""
        return max(0, len(self.t) - 1)

    @property
    def spooled(self) -> bool:
        """Whether the record writes its blocks to disk."""
        return self.spool_dir is not None

    def add_tick(self, t: float, state: np.ndarray, stage_position: float,
                 outputs: np.ndarray, set_height: float) -> None:
        """Append tick k: its time, state, stage position, outputs and set height."""
        rows = self._tick
        p = rows.pending
        try:
            p.append(t)
            put_floats(p, state)
            p.append(stage_position)
            put_floats(p, outputs)
            p.append(set_height)
        except BaseException:
            del p[rows.n_pending * rows.width:]   # no partial row
            raise
        rows.commit()

    def add_period(self, force: float, stage_velocity: float,
                   diagnostics: Mapping[str, float] | None = None,
                   extremes: Mapping[str, float] | None = None,
                   log_t: np.ndarray | None = None, log_x: np.ndarray | None = None,
                   diagnostics_tail: tuple[str, float] | None = None) -> None:
        """
        Append period k: its commands, diagnostics, extremes and kept steps (or None).

        ``diagnostics_tail`` (key, value): the diagnostics are ``diagnostics`` with that
        entry added (``Controller.diagnostics_parts``: no dict built per period).
        """
        rows = self._period
        p = rows.pending
        try:
            p.append(force)
            p.append(stage_velocity)
            if extremes is None:
                p.extend(_NO_EXTREMES)
            elif tuple(extremes) == EXTREME_KEYS:  # Plant.advance's order
                p.extend(extremes.values())
            else:
                p.extend([extremes.get(k, np.nan) for k in EXTREME_KEYS])
        except BaseException:
            del p[rows.n_pending * rows.width:]
            raise
        rows.commit()
        if diagnostics is not None:
            if diagnostics_tail is None:
                self.diagnostics.append(diagnostics)
            else:
                self.diagnostics.append_with(diagnostics, *diagnostics_tail)
        self.substeps.add(log_t, log_x)

    def extend_ticks(self, t: np.ndarray, state: np.ndarray, stage_position: np.ndarray,
                     outputs: np.ndarray, set_height: np.ndarray) -> None:
        """Append n ticks at once (each argument n rows): what n :meth:`add_tick` append."""
        for col, values in ((self.t, t), (self.state, state),
                            (self.stage_position, stage_position), (self.outputs, outputs),
                            (self.set_height, set_height)):
            col.extend(np.asarray(values, dtype=np.float64))

    def extend_periods(self, force: np.ndarray, stage_velocity: np.ndarray,
                       extremes: np.ndarray,
                       diagnostics: tuple[tuple[str, ...], np.ndarray] | None,
                       steps: Sequence[tuple[np.ndarray | None, np.ndarray | None]]
                       ) -> None:
        """
        Append n periods at once: what n :meth:`add_period` calls append.

        ``extremes`` (n, 4) in :data:`EXTREME_KEYS` order (nan: none); ``diagnostics``
        (keys, rows) of the periods that have them, in order; ``steps`` per period its
        (log_t, log_x) or (None, None).
        """
        for col, values in ((self.force, force), (self.stage_velocity, stage_velocity),
                            (self.extremes, extremes)):
            col.extend(np.asarray(values, dtype=np.float64))
        if diagnostics is not None:
            self.diagnostics.extend(*diagnostics)
        for log_t, log_x in steps:
            self.substeps.add(log_t, log_x)

    def end(self) -> None:
        """Close the last tick: it holds no command (nan force and stage velocity)."""
        self.force.append(np.nan)
        self.stage_velocity.append(np.nan)

    def columns(self) -> dict[str, Column]:
        """Return every column by name (per-tick, extremes, diagnostics, sub-steps)."""
        cols = {name: getattr(self, name) for name, _ in _PER_TICK}
        if self.diagnostics.matrix() is not None:
            cols['diagnostics'] = self.diagnostics.matrix()
        cols.update(substep_t=self.substeps.t, substep_x=self.substeps.x,
                    substep_offset=self.substeps.offset)
        return cols

    @property
    def nbytes_memory(self) -> int:
        """Bytes of column data held in memory."""
        return sum(c.nbytes_memory for c in self.columns().values())

    @property
    def nbytes_disk(self) -> int:
        """Bytes of column data written to the spool folder."""
        return sum(c.nbytes_disk for c in self.columns().values())

    def arrays(self) -> dict[str, np.ndarray]:
        """Return the per-tick history as numpy arrays; spooled columns are read whole."""
        return {name: np.asarray(getattr(self, name)) for name in
                ('t', 'state', 'stage_position', 'outputs', 'set_height', 'force',
                 'stage_velocity')}

"""
Embedded mode: the workcell's pure cores in one process, without DDS.

The same plant, trajectory and controller objects the nodes wrap, stepped in the same
lockstep order, so an embedded run is the reference the multi-process run must equal
(test/test_workcell.py). Also the engine of batch studies and the comparison command.
The history is a :class:`RunRecord` in flat memory (:mod:`afm_ros.runrecord`); with
``spool_dir`` its blocks go to disk as they fill, so a run of 1e6 periods keeps a few
blocks in memory.
"""
from __future__ import annotations

import inspect
from pathlib import Path
import time
from typing import Any, Mapping

import numpy as np

from afm_ros.config import WorkcellConfig
from afm_ros.control.base import Controller, Observation
from afm_ros.control.registry import create
from afm_ros.model import dynamics
from afm_ros.model.plant import Plant
from afm_ros.runrecord import BLOCK, Column, Diagnostics, SubstepLog, SubstepView

#: Columns of :attr:`RunRecord.extremes`: ``PeriodResult.extremes`` over every step.
EXTREME_KEYS = ('separation_min', 'separation_max', 'particle_velocity_max',
                'normal_force_max')
_NO_EXTREMES = [np.nan] * len(EXTREME_KEYS)
_PER_TICK = (('t', ()), ('state', (dynamics.N_STATES,)), ('stage_position', ()),
             ('outputs', (len(dynamics.OUTPUT_NAMES),)), ('set_height', ()), ('force', ()),
             ('stage_velocity', ()), ('extremes', (len(EXTREME_KEYS),)))


class RunRecord:
    """
    History of a run: tick k at t_k = k T, ``n_ticks + 1`` rows per tick column.

    Columns (:class:`afm_ros.runrecord.Column`, float64; index, slice, iterate or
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
        for name, shape in _PER_TICK:
            setattr(self, name, Column(shape, block=block, path=self._file(name)))
        self.diagnostics = Diagnostics(block, self._file('diagnostics'))
        self.substeps = SubstepLog(dynamics.N_STATES, block, self.spool_dir)
        self.path: tuple[np.ndarray, np.ndarray] | None = None
        self.wall_time = 0.0

    def _file(self, name: str) -> Path | None:
        return None if self.spool_dir is None else self.spool_dir / f'{name}.bin'

    @property
    def substep_t(self) -> SubstepView:
        """Times [s] of the kept integrator steps, one array per period."""
        return SubstepView(self.substeps, 't')

    @property
    def substep_x(self) -> SubstepView:
        """States of the kept integrator steps, one (m, 7) array per period."""
        return SubstepView(self.substeps, 'x')

    @property
    def n_periods(self) -> int:
        """Number of complete control periods (ticks minus one)."""
        return max(0, len(self.t) - 1)

    @property
    def spooled(self) -> bool:
        """Whether the record writes its blocks to disk."""
        return self.spool_dir is not None

    def add_tick(self, t: float, state: np.ndarray, stage_position: float,
                 outputs: np.ndarray, set_height: float) -> None:
        """Append tick k: its time, state, stage position, outputs and set height."""
        self.t.append(t)
        self.state.append(state)
        self.stage_position.append(stage_position)
        self.outputs.append(outputs)
        self.set_height.append(set_height)

    def add_period(self, force: float, stage_velocity: float,
                   diagnostics: Mapping[str, float] | None = None,
                   extremes: Mapping[str, float] | None = None,
                   log_t: np.ndarray | None = None, log_x: np.ndarray | None = None) -> None:
        """Append period k: its commands, diagnostics, extremes and kept steps (or None)."""
        self.force.append(force)
        self.stage_velocity.append(stage_velocity)
        if diagnostics is not None:
            self.diagnostics.append(diagnostics)
        if extremes is None:
            self.extremes.append(_NO_EXTREMES)
        elif tuple(extremes) == EXTREME_KEYS:  # Plant.advance's order
            self.extremes.append(extremes.values())
        else:
            self.extremes.append([extremes.get(k, np.nan) for k in EXTREME_KEYS])
        self.substeps.add(log_t, log_x)

    def end(self) -> None:
        """Close the last tick: it holds no command (nan force and stage velocity)."""
        self.force.append(np.nan)
        self.stage_velocity.append(np.nan)

    def columns(self) -> dict[str, Any]:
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
        """Return the per-tick history as numpy arrays (reads spooled columns whole)."""
        return {name: np.asarray(getattr(self, name)) for name in
                ('t', 'state', 'stage_position', 'outputs', 'set_height', 'force',
                 'stage_velocity')}


def observation(t: float, plant: Plant, set_height: float, last_velocity: float
                ) -> Observation:
    """Return what the controller sees at t_k (the same fields the ROS messages carry)."""
    return Observation(t=t, state=plant.state.copy(), stage_position=plant.stage_position,
                       stage_velocity=last_velocity, set_height=set_height)


def _has_keep_log(plant: Plant) -> bool:
    """Whether ``Plant.advance`` takes ``keep_log`` (skips copying unkept steps)."""
    return 'keep_log' in inspect.signature(plant.advance).parameters


def run_embedded(config: WorkcellConfig, controller: Controller | None = None,
                 n_ticks: int | None = None, spool_dir: str | Path | None = None,
                 block: int = BLOCK) -> RunRecord:
    """
    Run the scenario of ``config`` in-process and return its history.

    Periods keep their integrator steps as ``config.workcell.keeps_substeps`` says (the
    plant node asks the same); ``spool_dir``: write the record's blocks (``block`` rows)
    there, so memory stays flat in run length.
    """
    sc = config.scenario
    policy = config.workcell
    plant = Plant(config.plant)
    if controller is None:
        controller = create(config.controller, config.raw['plant'], sc.control_period)
    n_ticks = sc.n_ticks if n_ticks is None else n_ticks
    rec = RunRecord(spool_dir, block)
    keep_log = _has_keep_log(plant)
    start = time.perf_counter()
    last_velocity = 0.0
    for k in range(n_ticks + 1):
        t_k = sc.tick_time_ns(k) * 1e-9  # exactly what the nodes see in a stamp
        velocity, height, _ = sc.command(k)
        rec.add_tick(t_k, plant.state, plant.stage_position, plant.outputs(), height)
        if k == n_ticks:
            rec.end()
            break
        u = controller.update(observation(t_k, plant, height, last_velocity))
        keep = policy.keeps_substeps(k, sc)
        if keep_log:
            result = plant.advance(sc.control_period, u, velocity, keep_log=keep)
        else:
            result = plant.advance(sc.control_period, u, velocity)
        rec.add_period(u, velocity, controller.diagnostics(), result.extremes,
                       result.log_t[1:] if keep else None, result.log_x[1:] if keep else None)
        last_velocity = velocity
    rec.wall_time = time.perf_counter() - start
    return rec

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
The run at integrator resolution: every tick and every accepted integrator step between.

Pure (numpy and the plant core). A slip lasts nanoseconds and a control period is a
microsecond, so figures and statistics must not be drawn from the per-tick samples. An
embedded :class:`~afm_ros.embedded.RunRecord` and a bag with ``/plant/substeps`` carry the
full sub-step states; an older bag carries only the particle position y_p between ticks
(``/particle_path``). For such a bag the other states are recovered by re-integrating
every period from its recorded tick state
with its recorded force and stage velocity (zero-order hold, as the plant did): each period
starts again from the recorded state, so nothing accumulates, and the deviation of each
period's end from the next recorded tick is measured (:attr:`Timeline.max_deviation`).
"""
from __future__ import annotations

import copy
from dataclasses import dataclass
from typing import Iterable, TYPE_CHECKING

import numpy as np

from afm_ros.model import dynamics
from afm_ros.model.plant import Plant
from afm_ros.runrecord import RunRecord, SubstepLog

if TYPE_CHECKING:  # annotations only
    from afm_ros.config import WorkcellConfig

#: A re-integration reproduces the recording when every period ends within this of the
#: recorded next tick's y_p [m] (the integrator's length tolerance is 1e-15 m).
RESIMULATION_TOLERANCE = 1e-12


@dataclass(frozen=True)
class Timeline:
    """
    States and interaction outputs at every tick and integrator step, time-ordered.

    ``t`` [s] (n,); ``x`` (n, 7) in the order of :data:`dynamics.STATE_NAMES`; ``outputs``
    (n, 10) in the order of :data:`dynamics.OUTPUT_NAMES`; ``period`` (n,) the control
    period each point belongs to (-1 for the initial tick); ``source``: ``'record'`` (the
    record's own sub-step states) or ``'resimulated'``; ``max_deviation`` the largest
    |y_p| difference [m] between a re-integrated period end and the recorded next tick
    (0 for ``'record'``).
    """

    t: np.ndarray
    x: np.ndarray
    outputs: np.ndarray
    period: np.ndarray
    source: str
    max_deviation: float

    @property
    def reproduces_record(self) -> bool:
        """Whether the sub-steps are the record's own or re-integrate it faithfully."""
        return self.source == 'record' or self.max_deviation <= RESIMULATION_TOLERANCE

    def output(self, name: str) -> np.ndarray:
        """Return the output channel ``name`` (one of :data:`dynamics.OUTPUT_NAMES`)."""
        return self.outputs[:, dynamics.OUTPUT_NAMES.index(name)]


def n_periods(record: RunRecord) -> int:
    """Return the number of complete control periods in ``record`` (ticks minus one)."""
    return max(0, len(record.t) - 1)


def has_full_substeps(record: RunRecord) -> bool:
    """Whether ``record`` holds finite full sub-step states for every period."""
    n = n_periods(record)
    log = getattr(record, 'substeps', None)
    if n == 0 or log is None or log.n_periods != n or log.n_kept != n:
        return False
    return all(np.isfinite(xs).all() for _, xs in log.x.blocks())


def recorded_path(record: RunRecord) -> tuple[np.ndarray, np.ndarray] | None:
    """Return (t, y_p) between the ticks as recorded (with tick 0), or None if none was."""
    if getattr(record, 'path', None) is not None:
        return record.path
    log = getattr(record, 'substeps', None)
    if log is None or log.n_kept == 0:
        return None
    t = np.concatenate([[record.t[0]], log.t.read()])
    y = np.concatenate([[record.state[0][dynamics.YP]], log.x.read()[:, dynamics.YP]])
    return t, y


def _resimulate(record: RunRecord, config: WorkcellConfig
                ) -> tuple[list[np.ndarray], list[np.ndarray], float]:
    """Re-integrate every period from its recorded tick state; return (ts, xs, max dev)."""
    plant = Plant(config.plant)
    times: list[np.ndarray] = []
    states: list[np.ndarray] = []
    deviation = 0.0
    arr = record.arrays()
    tick_t, tick_x = arr['t'], arr['state']
    for k in range(n_periods(record)):
        force, velocity = arr['force'][k], arr['stage_velocity'][k]
        if not (np.isfinite(force) and np.isfinite(velocity)):
            raise ValueError(f'period {k} (t = {tick_t[k] * 1e6:.3f} us) has no recorded '
                             f'force or stage velocity; cannot recover its sub-steps')
        plant.restart(float(tick_t[k]), tick_x[k].copy(), float(arr['stage_position'][k]))
        result = plant.advance(float(tick_t[k + 1] - tick_t[k]), force, velocity)
        times.append(result.log_t[1:])
        states.append(result.log_x[1:])
        deviation = max(deviation, abs(result.state[dynamics.YP] - tick_x[k + 1, dynamics.YP]))
    return times, states, deviation


def timeline(record: RunRecord, config: WorkcellConfig) -> Timeline:
    """Return the run of ``record`` (ran with ``config``) at integrator resolution."""
    if len(record.t) == 0:
        raise ValueError('the record has no ticks')
    packed = Plant(config.plant).packed
    times: Iterable[np.ndarray]
    states: Iterable[np.ndarray]
    if has_full_substeps(record):
        times, states, source, deviation = record.substep_t, record.substep_x, 'record', 0.0
    else:
        times, states, deviation = _resimulate(record, config)
        source = 'resimulated'
    t_parts = [np.array([record.t[0]])]
    x_parts = [np.asarray(record.state[0], dtype=float)[None, :]]
    p_parts = [np.array([-1])]
    for k, (ts, xs) in enumerate(zip(times, states)):
        t_parts.append(np.asarray(ts, dtype=float))
        x_parts.append(np.asarray(xs, dtype=float))
        p_parts.append(np.full(len(ts), k))
    t = np.concatenate(t_parts)
    x = np.concatenate(x_parts)
    period = np.concatenate(p_parts)
    outputs = np.empty((len(t), len(dynamics.OUTPUT_NAMES)))
    stage = np.asarray(record.stage_position, dtype=float)
    tick_t = np.asarray(record.t, dtype=float)
    vel = np.asarray(record.stage_velocity, dtype=float)
    for i in range(len(t)):
        k = period[i]
        # The stage moves linearly over a period (zero-order-hold velocity).
        yc = stage[0] if k < 0 else stage[k] + vel[k] * (t[i] - tick_t[k])
        outputs[i] = dynamics.interaction(x[i], yc, packed)
    return Timeline(t=t, x=x, outputs=outputs, period=period, source=source,
                    max_deviation=float(deviation))


def full_record(record: RunRecord, line: Timeline) -> RunRecord:
    """
    Return a copy of ``record`` with the sub-steps of ``line``, one array per period.

    What an embedded run records; :func:`afm_ros.metrics.summary_metrics` then judges
    contact on every integrator step of a bag too, not only at the ticks.
    """
    full = copy.copy(record)
    full.substeps = SubstepLog(dynamics.N_STATES)
    for k in range(n_periods(record)):
        sel = line.period == k
        full.substeps.add(line.t[sel], line.x[sel])
    return full

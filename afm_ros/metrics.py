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
Summary metrics of a run: tracking, effort, chattering, manipulation outcome (pure).

:func:`summary_metrics` takes a :class:`afm_ros.embedded.RunRecord` (per-tick history,
per-period extremes, the kept integrator steps) and the
:class:`afm_ros.config.WorkcellConfig` it ran. Contact and its loss are judged on every
integrator step, not only at ticks (a slip lasts nanoseconds, a control period a
microsecond): on the steps themselves where the period kept them, on the period's
extremes (separation min/max over every step) where it did not. The record is read in
chunks of :data:`CHUNK` ticks, so a spooled run of 1e6 periods is summarized in bounded
memory.
"""

from __future__ import annotations

import math
from typing import Mapping, TYPE_CHECKING

import numpy as np

from afm_ros.columns import Column
from afm_ros.effort import EFFORT_METRICS, record_effort
from afm_ros.model import dynamics
from afm_ros.model.derived import derive
from afm_ros.runrecord import EXTREME_INDEX, RunRecord

if TYPE_CHECKING:  # config imports the controllers; the metrics need its type only
    from afm_ros.config import WorkcellConfig

#: The mean velocity ratio is measured from this long after first contact to the end [s]
#: (skips the snap-in transient).
VELOCITY_SETTLE = 5e-6
#: Ticks read at a time.
CHUNK = 16384

#: A run's metrics as :func:`summary_metrics` returns them: name -> value (bools: flags).
Metrics = Mapping[str, float | bool]

#: Keys of :func:`summary_metrics`, with units, in table order.
#: Effort is the total variation of u per ms and the RMS of du (:mod:`afm_ros.effort`),
#: over the run and split at first contact. ``chattering_per_ms`` (sign changes of du per
#: ms) is a secondary figure only: it ignores amplitude, rises with the sampling rate while
#: the command gets smoother, and scores uncorrelated noise as high as the default run
#: (docs/CONTROL.md, section 3).
METRICS = (
    ('height_error_rms', 'm'), ('height_error_max', 'm'), ('height_undershoot_max', 'm'),
    ('force_peak', 'N'), ('force_rms', 'N'),
    ('u_tv_per_ms', 'N/ms'), ('du_rms', 'N'),
    ('u_tv_per_ms_approach', 'N/ms'), ('du_rms_approach', 'N'),
    ('u_tv_per_ms_contact', 'N/ms'), ('du_rms_contact', 'N'),
    ('chattering_per_ms', '1/ms'),
    ('particle_travel', 'm'), ('mean_velocity_ratio', '1'), ('contact_time', 's'),
    ('lost_contact', ''), ('jumped_over', ''), ('success', ''),
)


def _sign_changes(force: np.ndarray, last: tuple[float, float]
                  ) -> tuple[int, tuple[float, float]]:
    """Count sign changes of du; ``last`` = (previous command, previous nonzero sign)."""
    prev_u, prev_sign = last
    values = np.asarray(force, dtype=float)
    if math.isfinite(prev_u):
        values = np.concatenate([[prev_u], values])
    du = np.diff(values)
    signs = np.sign(du[du != 0.0])
    if prev_sign != 0.0:
        signs = np.concatenate([[prev_sign], signs])
    changes = int(np.count_nonzero(signs[1:] != signs[:-1]))
    new_u = float(values[-1]) if len(values) else prev_u
    return changes, (new_u, float(signs[-1]) if len(signs) else prev_sign)


def chattering(force: np.ndarray, period: float) -> float:
    """Sign changes of du/dt per millisecond of the command sequence ``force``."""
    changes, _ = _sign_changes(force, (math.nan, 0.0))
    duration = len(force) * period
    return changes / (duration * 1e3) if duration > 0 else 0.0


class _ContactScan:
    """
    First sustained contact, its loss and a jump-over, fed chunk by chunk in time order.

    A point is (t, in contact, lateral gap); a run of contact points that spans a control
    period is sustained (the particle bounces off the tip for a few ns at snap-in).
    """

    def __init__(self, duration: float) -> None:
        self.duration = duration
        self.run_start: float | None = None
        self.first: float | None = None
        self.lost = False
        self.jumped = False

    def feed(self, t: np.ndarray, flag: np.ndarray, lateral: np.ndarray) -> None:
        self.jumped = self.jumped or bool(np.any(lateral <= 0.0))
        if not len(t):
            return
        if self.first is not None:
            self.lost = self.lost or bool(np.any(~flag))
            return
        idx = np.arange(len(t))
        before = np.concatenate([[self.run_start is not None], flag[:-1]])
        starts = np.maximum.accumulate(np.where(flag & ~before, idx, -1))
        start_t = np.where(starts >= 0, t[np.maximum(starts, 0)],
                           np.nan if self.run_start is None else self.run_start)
        hit = np.flatnonzero(flag & (t - start_t >= self.duration))
        if len(hit):
            self.first = float(start_t[hit[0]])
            self.lost = bool(np.any(~flag[hit[0] + 1:]))
        else:
            self.run_start = float(start_t[-1]) if flag[-1] else None


def _scan_contact(record: RunRecord, config: WorkcellConfig, scan: _ContactScan) -> None:
    """Feed ``scan`` every tick and, between ticks, the kept steps or the extremes."""
    derived = derive(config.plant)
    packed = dynamics.pack(config.plant, derived)
    a0 = config.plant.interaction.interatomic_distance
    n_ticks = len(record.t)
    extremes = record.extremes
    n_ext = len(extremes)
    log = record.substeps
    n_sub = log.n_periods
    for a in range(0, n_ticks, CHUNK):
        z = min(a + CHUNK, n_ticks)
        t, x, out = record.t.read(a, z), record.state.read(a, z), record.outputs.read(a, z)
        h = out[:, dynamics.O_H]
        gap = derived.d_set + x[:, dynamics.YP] - out[:, dynamics.O_YA]
        sep_max = np.full(z - a, np.nan)
        if n_ext > a:
            got = extremes.read(a, z)[:, EXTREME_INDEX['separation_max']]
            sep_max[:len(got)] = got
        z_sub = min(z, n_sub)
        off = log.bounds(a, z_sub) if z_sub > a else np.zeros(1, np.int64)
        counts = np.zeros(z - a, np.int64)
        counts[:len(off) - 1] = np.diff(off)
        # Not kept: a step of the period was out of contact (where in the period is not
        # known), so no contact run spans it: an out-of-contact point after its tick.
        out_point = (counts == 0) & (sep_max >= a0)
        kept = np.flatnonzero(counts)
        steps_t = log.t.read(off[0], off[-1])   # empty when no period of the chunk kept
        steps_x = log.x.read(off[0], off[-1])
        j = 0
        for k in [*kept.tolist(), z - a]:
            if k > j:  # ticks j..k-1 keep no steps: one vectorized piece
                rep = 1 + out_point[j:k]
                first = np.cumsum(rep) - rep
                ts = np.repeat(t[j:k], rep)
                hs = np.full(len(ts), np.inf)
                gs = np.full(len(ts), np.inf)
                hs[first], gs[first] = h[j:k], gap[j:k]
                scan.feed(ts, hs < a0, gs)
            if k == z - a:
                break
            # The last step of a period ends on the next tick, recorded there.
            lo, hi = off[k] - off[0], off[k + 1] - off[0] - 1
            st, sx = steps_t[lo:hi], steps_x[lo:hi]
            yc0, vel = record.stage_position[a + k], record.stage_velocity[a + k]
            o = np.array([dynamics.interaction(xi, yc0 + vel * (ti - t[k]), packed)
                          for ti, xi in zip(st, sx)]).reshape(-1, len(dynamics.OUTPUT_NAMES))
            scan.feed(np.concatenate([[t[k]], st]),
                      np.concatenate([[h[k]], o[:, dynamics.O_H]]) < a0,
                      np.concatenate([[gap[k]], derived.d_set + sx[:, dynamics.YP]
                                      - o[:, dynamics.O_YA]]))
            j = k + 1


def _searchsorted(column: Column, value: float) -> int:
    """Return the first index with column[i] >= value (column sorted), read by chunks."""
    for a, rows in column.blocks(size=CHUNK):
        if len(rows) and rows[-1] >= value:
            return a + int(np.searchsorted(rows, value))
    return len(column)


def summary_metrics(record: RunRecord, config: WorkcellConfig) -> dict[str, float | bool]:
    """
    Return the metrics of :data:`METRICS` for one run.

    Height error e = z_a - h_ref at the ticks; undershoot = max(-e, 0); force over the
    commands; particle travel y_p(end) - y_p(0); mean velocity ratio = mean particle
    velocity / mean stage velocity from :data:`VELOCITY_SETTLE` after first contact to
    the end (nan without contact). Contact: separation h < a0; first contact
    (``contact_time``) is the start of the first contact that lasts a control period (the
    particle bounces off the tip for a few ns at snap-in, for every controller: making
    contact, not losing it); where a period's steps are not kept, a period whose extremes
    show a step out of contact ends any contact run (first contact then at a tick, at
    most a period later). ``lost_contact``: h >= a0 at some integrator step after that;
    ``jumped_over``: the apex centre passes the particle centre laterally (at the kept
    steps and the ticks); ``success``: contact made, never lost, no jump.
    """
    n = len(record.t)
    if n < 2:
        raise ValueError(f'the run has {n} complete ticks (at least 2 needed): '
                         f'no period was recorded, nothing to summarize')
    sq_err = sq_force = 0.0
    err_max = undershoot = force_peak = 0.0
    n_force = 0
    changes, last = 0, (math.nan, 0.0)
    for a in range(0, n, CHUNK):
        z = min(a + CHUNK, n)
        out, height = record.outputs.read(a, z), record.set_height.read(a, z)
        force = record.force.read(a, min(z, n - 1))
        err = out[:, dynamics.O_ZA] - height
        sq_err += float(np.sum(err ** 2))
        err_max = max(err_max, float(np.max(np.abs(err))))
        undershoot = max(undershoot, -float(err.min()))
        if len(force):
            sq_force += float(np.sum(force ** 2))
            force_peak = max(force_peak, float(np.max(np.abs(force))))
            n_force += len(force)
            c, last = _sign_changes(force, last)
            changes += c
    period = config.scenario.control_period
    scan = _ContactScan(period)
    _scan_contact(record, config, scan)
    contact = scan.first is not None
    contact_time = math.nan if scan.first is None else scan.first
    yp0, yp1 = record.state[0][dynamics.YP], record.state[-1][dynamics.YP]
    ratio = math.nan
    if contact:
        start = _searchsorted(record.t, contact_time + VELOCITY_SETTLE)
        if start < n - 1:
            travel_stage = record.stage_position[-1] - record.stage_position[start]
            if travel_stage != 0.0:
                ratio = float((yp1 - record.state[start][dynamics.YP]) / travel_stage)
    duration = n_force * period
    effort = record_effort(record, config, contact_time)
    return {
        'height_error_rms': float(np.sqrt(sq_err / n)),
        'height_error_max': err_max,
        'height_undershoot_max': float(max(0.0, undershoot)),
        'force_peak': force_peak,
        'force_rms': float(np.sqrt(sq_force / n_force)) if n_force else 0.0,
        **{key: effort[key] for key in EFFORT_METRICS},
        'chattering_per_ms': changes / (duration * 1e3) if duration > 0 else 0.0,
        'particle_travel': float(yp1 - yp0),
        'mean_velocity_ratio': ratio,
        'contact_time': contact_time,
        'lost_contact': bool(contact and scan.lost),
        'jumped_over': scan.jumped,
        'success': bool(contact and not scan.lost and not scan.jumped),
    }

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
Stick-slip statistics from the particle trajectory at integrator resolution (pure).

A slip is a stretch of the trajectory y_p(t) where the particle moves faster than a
velocity threshold (default :data:`THRESHOLD_FACTOR` times the stage speed: the particle
creeps at far less than the stage while it sticks, and slips at ~1e-2 m/s); velocities are
the mean velocities over each integrator step (dy/dt between consecutive points), so a slip
is found however it falls between control ticks. Stretches closer than :data:`MERGE_GAP`
are one slip (the particle rings for a few ns after a slip). Statistics are taken over the
pushing window, from first contact to the end of the run.
"""
from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Mapping

import numpy as np

from afm_ros.model import dynamics
from afm_ros.report.timeline import Timeline
from afm_ros.runrecord import RunRecord

#: Default slip threshold as a multiple of the largest stage speed of the run.
THRESHOLD_FACTOR = 20.0
#: Threshold used when the stage never moves [m/s].
FALLBACK_THRESHOLD = 1e-3
#: Faster stretches separated by less than this are one slip [s].
MERGE_GAP = 10e-9

#: Keys of :func:`statistics`, with units.
STATISTICS = (
    ('slip_count', ''), ('slips_per_nm', '1/nm'), ('mean_slip_size', 'm'),
    ('slip_size_std', 'm'), ('mean_slip_duration', 's'), ('stuck_fraction', '1'),
    ('window_start', 's'), ('push_distance', 'm'), ('stage_travel', 'm'),
    ('velocity_threshold', 'm/s'),
    ('motion_onset_time', 's'), ('motion_onset_separation', 'm'),
    ('push_onset_time', 's'), ('push_onset_separation', 'm'),
    ('mean_separation_contact', 'm'), ('separation_min_contact', 'm'),
    ('separation_max_contact', 'm'),
)
#: The statistics of :func:`statistics`: a name of :data:`STATISTICS` -> its value.
Statistics = Mapping[str, float]


@dataclass(frozen=True)
class Slip:
    """One slip: start and end time [s], particle position there [m]."""

    start: float
    end: float
    y_start: float
    y_end: float

    @property
    def size(self) -> float:
        """Displacement during the slip [m] (signed, + along the push)."""
        return self.y_end - self.y_start

    @property
    def duration(self) -> float:
        """Length of the slip [s]."""
        return self.end - self.start


def unique_times(t: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """
    Return (t, y) sorted by time with one point per distinct time (the last one).

    Bag stamps are whole nanoseconds, so several integrator steps of a slip can share a
    stamp; the last of them is where the trajectory was when that nanosecond ended.
    """
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    order = np.argsort(t, kind='stable')
    t, y = t[order], y[order]
    keep = np.append(t[1:] != t[:-1], True)
    return t[keep], y[keep]


def detect_slips(t: np.ndarray, y: np.ndarray, threshold: float,
                 merge_gap: float = MERGE_GAP) -> list[Slip]:
    """Return the slips of the trajectory y(t) [m] at speeds above ``threshold`` [m/s]."""
    if threshold <= 0.0 or not math.isfinite(threshold):
        raise ValueError(f'slip velocity threshold must be positive, got {threshold!r}')
    t, y = unique_times(t, y)
    if len(t) < 2:
        return []
    fast = np.abs(np.diff(y) / np.diff(t)) > threshold
    edges = np.diff(np.concatenate(([0], fast.astype(np.int8), [0])))
    starts = np.flatnonzero(edges == 1)  # first fast interval
    ends = np.flatnonzero(edges == -1)   # one past the last fast interval = end point
    slips: list[Slip] = []
    for i0, i1 in zip(starts, ends):
        if slips and t[i0] - slips[-1].end < merge_gap:
            last = slips.pop()
            slips.append(Slip(last.start, float(t[i1]), last.y_start, float(y[i1])))
        else:
            slips.append(Slip(float(t[i0]), float(t[i1]), float(y[i0]), float(y[i1])))
    return slips


def default_threshold(record: RunRecord) -> float:
    """Return :data:`THRESHOLD_FACTOR` times the largest stage speed of ``record``."""
    speeds = np.abs(np.asarray(record.stage_velocity, dtype=float))
    speeds = speeds[np.isfinite(speeds)]
    top = float(speeds.max()) if len(speeds) else 0.0
    return THRESHOLD_FACTOR * top if top > 0.0 else FALLBACK_THRESHOLD


def _window_mean(t: np.ndarray, v: np.ndarray, start: float) -> tuple[float, float, float]:
    """Time-weighted mean (trapezoid), min and max of v(t) over [start, t_end]."""
    sel = t >= start
    ts, vs = t[sel], v[sel]
    if len(ts) < 2 or ts[-1] <= ts[0]:
        return math.nan, math.nan, math.nan
    mean = float(np.sum(0.5 * (vs[1:] + vs[:-1]) * np.diff(ts)) / (ts[-1] - ts[0]))
    return mean, float(vs.min()), float(vs.max())


Series = tuple[np.ndarray, np.ndarray]


def statistics(line: Timeline, record: RunRecord, contact_time: float,
               threshold: float | None = None, merge_gap: float = MERGE_GAP,
               trajectory: Series | None = None, separation: Series | None = None
               ) -> tuple[dict[str, float], list[Slip]]:
    """
    Return (the statistics of :data:`STATISTICS`, the slips of the pushing window).

    ``line`` is the run at integrator resolution (:func:`afm_ros.report.timeline.timeline`)
    and ``record`` its per-tick history; the pushing window runs from ``contact_time`` [s]
    (first sustained contact, :func:`afm_ros.metrics.summary_metrics`; or the end of the
    slip in progress then, the snap-in) to the end; without contact (nan) only the onset
    of motion is reported. ``slips_per_nm``: slips per nm the
    particle travelled in the window (the distance pushed); ``stuck_fraction``: the part
    of the window outside slips. The motion onset is the start of the first slip of the
    run in either direction (with adhesion: the snap-in that pulls the particle towards the
    tip); the push onset the first forward slip in the window; the separation there is h
    at that instant (before the particle has moved). ``trajectory`` (t, y_p) and
    ``separation`` (t, h) replace the timeline's where it does not reproduce the record
    (then: the recorded path and the per-tick separations).
    """
    threshold = default_threshold(record) if threshold is None else threshold
    t, y = trajectory if trajectory is not None else (line.t, line.x[:, dynamics.YP])
    t, y = unique_times(t, y)
    t_h, h = separation if separation is not None else (line.t, line.output('separation'))
    all_slips = detect_slips(t, y, threshold, merge_gap)
    nan = math.nan
    stats: dict[str, float] = {key: nan for key, _ in STATISTICS}
    stats['slip_count'] = 0
    stats['velocity_threshold'] = threshold
    if all_slips:
        first = all_slips[0]
        stats['motion_onset_time'] = first.start
        stats['motion_onset_separation'] = float(np.interp(first.start, t_h, h))
    if not math.isfinite(contact_time):
        return stats, []
    # A slip in progress at first contact is the snap-in: the window starts after it.
    start = max([s.end for s in all_slips if s.start < contact_time < s.end],
                default=contact_time)
    stats['window_start'] = start
    slips = [s for s in all_slips if s.start >= start]
    t_end = float(t[-1])
    y0 = float(np.interp(start, t, y))
    push = float(y[-1] - y0)
    stage = np.asarray(record.stage_position, dtype=float)
    stats['push_distance'] = push
    stats['stage_travel'] = float(stage[-1] - np.interp(start, record.t, stage))
    stats['slip_count'] = len(slips)
    if push > 0.0:
        stats['slips_per_nm'] = len(slips) / (push * 1e9)
    if slips:
        sizes = np.array([s.size for s in slips])
        stats['mean_slip_size'] = float(sizes.mean())
        stats['slip_size_std'] = float(sizes.std())
        stats['mean_slip_duration'] = float(np.mean([s.duration for s in slips]))
    window = t_end - start
    if window > 0.0:
        slipping = sum(min(s.end, t_end) - max(s.start, start) for s in slips)
        stats['stuck_fraction'] = float(1.0 - slipping / window)
    forward = [s for s in slips if s.size > 0.0]
    if forward:
        stats['push_onset_time'] = forward[0].start
        stats['push_onset_separation'] = float(np.interp(forward[0].start, t_h, h))
    mean, lo, hi = _window_mean(np.asarray(t_h), np.asarray(h), start)
    stats['mean_separation_contact'] = mean
    stats['separation_min_contact'] = lo
    stats['separation_max_contact'] = hi
    return stats, slips

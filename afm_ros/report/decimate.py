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
Long runs for the report: min/max envelopes per pixel column and the detail window (pure).

A run of 1e6 periods cannot be drawn point by point (nor held whole when spooled): every
curve of a long run is reduced, chunk by chunk, to the min and max of each of
:data:`COLUMNS` equal tick ranges (a pixel column of the figure, so no extreme is lost
to the decimation), and the period extremes (separation and particle speed over every
integrator step) widen the envelopes where they apply. The stick-slip detail at
integrator resolution comes from one window of periods that kept their steps
(:func:`detail_range`); when none did, it is re-integrated from the recorded tick
states (as a bag's is, :mod:`afm_ros.report.timeline`).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import Callable

import numpy as np

from afm_ros import runrecord
from afm_ros.model import dynamics
from afm_ros.runrecord import EXTREME_INDEX, EXTREME_KEYS, RunRecord

#: Envelope columns (about the figures' width in pixels).
COLUMNS = 1500
#: Ticks read at a time (~15 floats x 8 bytes x CHUNK held, plus temporaries).
CHUNK = 16384
#: Most periods in the detail window (its timeline is held in memory).
DETAIL_PERIODS = 2000
#: Periods re-integrated for the detail when no period kept its steps.
RESIMULATED_PERIODS = 200


@dataclass(frozen=True)
class Envelope:
    """Per column: ``t`` [s] (start of the column), ``lo`` and ``hi`` of the channel."""

    t: np.ndarray
    lo: np.ndarray
    hi: np.ndarray


def is_long(record: RunRecord) -> bool:
    """Whether the report draws ``record`` from envelopes (long, or not every step kept)."""
    n = max(0, len(record.t) - 1)
    log = getattr(record, 'substeps', None)
    partial = log is not None and 0 < log.n_kept < n
    return n >= runrecord.LONG_PERIODS or partial or bool(getattr(record, 'spooled', False))


#: A chunk of ticks: column name -> its rows (see :func:`envelopes`).
Chunk = dict[str, np.ndarray]
#: A channel: chunk of ticks -> (lo, hi) per tick.
Channel = Callable[[Chunk], tuple[np.ndarray, np.ndarray]]


def _tick(column: str, index: int | None = None, scale: float = 1.0) -> Channel:
    def channel(chunk: Chunk) -> tuple[np.ndarray, np.ndarray]:
        v = chunk[column] if index is None else chunk[column][:, index]
        return v * scale, v * scale
    return channel


def _with_extremes(column: str, index: int, lo_key: str, hi_key: str) -> Channel:
    """Return a tick channel widened by the extremes of the period starting at the tick."""
    lo, hi = EXTREME_INDEX[lo_key], EXTREME_INDEX[hi_key]

    def channel(chunk: Chunk) -> tuple[np.ndarray, np.ndarray]:
        v = chunk[column][:, index]
        ext = chunk['extremes']
        return np.fmin(v, ext[:, lo]), np.fmax(v, ext[:, hi])
    return channel


def _particle_speed(chunk: Chunk) -> tuple[np.ndarray, np.ndarray]:
    """|y_p'| at the ticks, widened up by the fastest step of each period."""
    speed = np.abs(chunk['state'][:, dynamics.YP_DOT])
    return speed, np.fmax(speed, chunk['extremes'][:, EXTREME_INDEX['particle_velocity_max']])


#: The channels the long figures draw.
CHANNELS: dict[str, Channel] = {
    'apex_height': _tick('outputs', dynamics.O_ZA),
    'set_height': _tick('set_height'),
    'force': _tick('force'),
    'y_p': _tick('state', dynamics.YP),
    'stage': _tick('stage_position'),
    'separation': _with_extremes('outputs', dynamics.O_H, 'separation_min',
                                 'separation_max'),
    'particle_speed': _particle_speed,
    'jkr_depth_tp': _tick('outputs', dynamics.OUTPUT_NAMES.index('jkr_depth_tp')),
    'jkr_depth_ps': _tick('outputs', dynamics.OUTPUT_NAMES.index('jkr_depth_ps')),
}


def _edge_times(t: np.ndarray, edges: np.ndarray, a: int, out: np.ndarray) -> None:
    """Set ``out[i]`` to the time of tick ``edges[i]`` for the column starts in chunk ``t``."""
    i0, i1 = np.searchsorted(edges[:-1], [a, a + len(t)])
    out[i0:i1] = t[edges[i0:i1] - a]


def envelopes(record: RunRecord, names: tuple[str, ...] = tuple(CHANNELS),
              columns: int = COLUMNS) -> dict[str, Envelope]:
    """Return the min/max envelope of each channel ``names`` over ``columns`` tick ranges."""
    n = len(record.t)
    columns = max(1, min(columns, n))
    edges = np.linspace(0, n, columns + 1).astype(np.int64)
    lo = {name: np.full(columns, np.inf) for name in names}
    hi = {name: np.full(columns, -np.inf) for name in names}
    starts = np.empty(columns)
    n_ext = len(record.extremes)
    for a in range(0, n, CHUNK):
        z = min(a + CHUNK, n)
        ext = np.full((z - a, len(EXTREME_KEYS)), np.nan)
        if n_ext > a:
            got = record.extremes.read(a, z)
            ext[:len(got)] = got
        chunk = {name: getattr(record, name).read(a, z) for name in
                 ('t', 'state', 'stage_position', 'outputs', 'set_height', 'force')}
        chunk['extremes'] = ext
        col = np.searchsorted(edges, np.arange(a, z), side='right') - 1
        _edge_times(chunk['t'], edges, a, starts)
        for name in names:
            v_lo, v_hi = CHANNELS[name](chunk)
            np.fmin.at(lo[name], col, v_lo)
            np.fmax.at(hi[name], col, v_hi)
    out = {}
    for name in names:
        bad = ~np.isfinite(lo[name])
        lo[name][bad] = np.nan
        hi[name][~np.isfinite(hi[name])] = np.nan
        out[name] = Envelope(starts, lo[name], hi[name])
    return out


def diagnostics_envelope(record: RunRecord, key: str, columns: int = COLUMNS) -> Envelope:
    """Return the min/max envelope of diagnostics channel ``key`` over the periods."""
    n = len(record.diagnostics)
    columns = max(1, min(columns, n))
    edges = np.linspace(0, n, columns + 1).astype(np.int64)
    lo, hi = np.full(columns, np.inf), np.full(columns, -np.inf)
    t = np.full(columns, np.nan)
    for a in range(0, n, CHUNK):
        v = record.diagnostics.column(key, a, a + CHUNK)
        col = np.searchsorted(edges, np.arange(a, a + len(v)), side='right') - 1
        np.fmin.at(lo, col, v)
        np.fmax.at(hi, col, v)
        _edge_times(record.t.read(a, a + len(v)), edges, a, t)
    return Envelope(t, np.where(np.isfinite(lo), lo, np.nan),
                    np.where(np.isfinite(hi), hi, np.nan))


def detail_range(record: RunRecord, contact_time: float) -> tuple[int, int, str]:
    """
    Return (k0, k1, how): the periods [k0, k1) of the stick-slip detail.

    The last run of kept periods (the end of the push), or the longest one after first
    contact when the last has none after it; at most :data:`DETAIL_PERIODS` (its last
    ones). Without kept periods: the last :data:`RESIMULATED_PERIODS`, to re-integrate.
    """
    n = max(0, len(record.t) - 1)
    ranges = record.substeps.kept_ranges() if getattr(record, 'substeps', None) else []
    if not ranges:
        return max(0, n - RESIMULATED_PERIODS), n, 'resimulated'
    period = (record.t[1] - record.t[0]) if n else 0.0
    after = [(k0, k1) for k0, k1 in ranges if np.isfinite(contact_time)
             and k1 * period > contact_time]
    k0, k1 = ranges[-1] if not after or after[-1] == ranges[-1] else max(
        after, key=lambda r: r[1] - r[0])
    return max(k0, k1 - DETAIL_PERIODS), k1, 'kept'


def window_record(record: RunRecord, k0: int, k1: int) -> RunRecord:
    """Return an in-memory record of ticks k0..k1 and the steps of periods k0..k1-1."""
    sub = RunRecord()
    cols = {name: getattr(record, name).read(k0, k1 + 1) for name in
            ('t', 'state', 'stage_position', 'outputs', 'set_height', 'force',
             'stage_velocity')}
    ext = record.extremes.read(k0, k1)
    log = getattr(record, 'substeps', None)
    periods = log.periods(k0, k1) if log is not None and log.n_periods >= k1 else None
    for j in range(k1 - k0 + 1):
        sub.add_tick(cols['t'][j], cols['state'][j], cols['stage_position'][j],
                     cols['outputs'][j], cols['set_height'][j])
        if j == k1 - k0:
            break
        steps = next(periods) if periods is not None else (None, None)
        sub.add_period(cols['force'][j], cols['stage_velocity'][j], None,
                       dict(zip(EXTREME_KEYS, ext[j])) if j < len(ext) else None,
                       *steps)
    sub.end()
    return sub

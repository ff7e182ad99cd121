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
The paper's Figs. 7-9 and a stick-slip detail, drawn from a run (pure: matplotlib, Agg).

Every curve that can change within a control period (particle position and velocity,
separation, forces, JKR depths) is drawn from the run at integrator resolution
(:mod:`afm_ros.report.timeline`): a slip lasts ~3.5 ns and a period is 1 us, so per-tick
samples would alias the stick-slip into a pattern of their own. The control force is a
zero-order hold and is drawn as steps. Axes in nm, nN, Angstrom, us (ns in the zooms).
Figures are plain :class:`matplotlib.figure.Figure` objects saved to PNG (rendered by
Agg), never pyplot: no global backend is switched and no GUI is needed.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any, Sequence, TYPE_CHECKING

from matplotlib.axes import Axes
from matplotlib.figure import Figure
from matplotlib.ticker import ScalarFormatter
import numpy as np

from afm_ros.model import dynamics
from afm_ros.report.stickslip import Slip, Statistics
from afm_ros.report.timeline import Timeline
from afm_ros.runrecord import RunRecord

if TYPE_CHECKING:  # annotations only
    from afm_ros.metrics import Metrics

NM, NN, ANGSTROM, US, NS = 1e9, 1e9, 1e10, 1e6, 1e9
DPI = 100
#: File names of the figures, in the order :func:`write_figures` writes them.
FILES = ('fig7_tracking.png', 'fig8_klq.png', 'fig9_jkr_depths.png', 'stickslip_detail.png')
#: Width of the single-slip zoom on each side of the slip [s].
SLIP_ZOOM = 6e-9


def _num(value: Any, scale: float, fmt: str, unit: str = '') -> str:
    """Format ``value * scale``; 'n/a' for a missing value (no contact, no slips)."""
    if value is None or not np.isfinite(value):
        return 'n/a'
    return f'{value * scale:{fmt}}{unit}'


def _plain(ax: Axes) -> None:
    """Plain tick labels (no offset): 76.8000 nm, not 1e-4 + 7.68e1."""
    fmt = ScalarFormatter(useOffset=False)
    fmt.set_scientific(False)
    ax.yaxis.set_major_formatter(fmt)


def _contact_line(ax: Axes, contact_time: float) -> None:
    if np.isfinite(contact_time):
        ax.axvline(contact_time * US, color='0.6', lw=0.8, ls=':', label='first contact')


def _settled(stats: Statistics, contact_time: float) -> float:
    """Return the start of the pushing window (after the snap-in), else first contact."""
    start = stats.get('window_start')
    return start if start is not None and np.isfinite(start) else contact_time


def _contact_inset(ax: Axes, t: np.ndarray, v: np.ndarray, contact_time: float,
                   scale: float, color: str) -> None:
    """Add an inset on the pushing phase (after the snap-in), where the ripple is."""
    if not np.isfinite(contact_time):
        return
    sel = t >= contact_time
    if np.count_nonzero(sel) < 2:
        return
    inset = ax.inset_axes((0.48, 0.12, 0.48, 0.42))
    inset.plot(t[sel] * US, v[sel] * scale, color=color, lw=0.6)
    inset.tick_params(labelsize=7)
    inset.set_title('pushing, after the snap-in (zoom)', fontsize=7)
    _plain(inset)


#: A particle trajectory (t [s], y_p [m], y_p_dot [m/s]).
Particle = tuple[np.ndarray, np.ndarray, np.ndarray]


def particle(line: Timeline) -> Particle:
    """Return the particle trajectory of ``line``."""
    return line.t, line.x[:, dynamics.YP], line.x[:, dynamics.YP_DOT]


def fig7(line: Timeline, record: RunRecord, metrics: Metrics, stats: Statistics,
         part: Particle | None = None) -> Figure:
    """Draw Fig. 7: (a) apex height, (b) control force, (c) particle, (d) separation."""
    t = line.t
    ticks = np.asarray(record.t)
    contact = metrics.get('contact_time', np.nan)
    fig = Figure(figsize=(11, 8), dpi=DPI, layout='constrained')
    (a, b), (c, d) = fig.subplots(2, 2)
    a.plot(t * US, line.output('apex_height') * NM, lw=0.8, label='apex height $z_a$')
    a.step(ticks * US, np.asarray(record.set_height) * NM, where='post', color='k', ls='--',
           lw=0.8, label='set height $h_{ref}$')
    a.set_title(f'(a) tip apex height (max undershoot '
                f'{_num(metrics.get("height_undershoot_max"), ANGSTROM, ".3f", " Å")})')
    a.set_ylabel('height [nm]')
    _plain(a)
    force = np.asarray(record.force, dtype=float)
    b.step(ticks * US, force * NN, where='post', lw=0.8, label='u (zero-order hold)')
    b.set_title(f'(b) control force (peak {_num(metrics.get("force_peak"), NN, ".3f", " nN")})')
    b.set_ylabel('force [nN]')
    t_p, y, _ = particle(line) if part is None else part
    c.plot(t_p * US, y * NM, lw=0.8, label='particle $y_p$ (integrator steps)')
    start = _settled(stats, contact)
    if np.isfinite(start):
        stage = np.asarray(record.stage_position, dtype=float)
        y0 = np.interp(start, t_p, y)
        s0 = np.interp(start, ticks, stage)
        after = ticks >= start
        c.plot(ticks[after] * US, (stage[after] - s0 + y0) * NM, 'k--', lw=0.8,
               label='stage, from the particle after the snap-in')
    c.set_title(f'(c) particle position ({stats.get("slip_count", 0)} slips, '
                f'{_num(stats.get("slips_per_nm"), 1.0, ".1f")} per nm)')
    c.set_ylabel('y [nm]')
    h = line.output('separation')
    d.plot(t * US, h * ANGSTROM, lw=0.8, label='separation h')
    d.axhline(3.75, color='r', lw=0.8, ls='--', label='$a_0$ = 3.75 Å (repulsive below)')
    d.axhline(21.0, color='0.5', lw=0.8, ls=':', label='paper: ~21 Å')
    _contact_inset(d, t, h, _settled(stats, contact), ANGSTROM, 'C0')
    d.set_title(f'(d) tip-particle separation (mean in contact '
                f'{_num(stats.get("mean_separation_contact"), ANGSTROM, ".2f", " Å")})')
    d.set_ylabel('h [Å]')
    for ax, where in ((a, 'upper left'), (b, 'lower right'), (c, 'upper left'),
                      (d, 'upper right')):
        _contact_line(ax, contact)
        ax.set_xlabel('time [us]')
        ax.legend(fontsize=7, loc=where)
        ax.grid(alpha=0.3)
    fig.suptitle('Fig. 7: nanoparticle pushing under height control')
    return fig


def klq_keys(names: Sequence[str]) -> tuple[list[str], list[str]]:
    """Return the (SI, scaled) K_LQ keys among the diagnostics keys ``names``, in order."""
    keys = sorted({k for k in names if k.startswith('K_LQ')},
                  key=lambda k: (k.startswith('K_LQ_scaled'), int(k.rsplit('_', 1)[-1])
                                 if k.rsplit('_', 1)[-1].isdigit() else 0, k))
    return ([k for k in keys if not k.startswith('K_LQ_scaled')],
            [k for k in keys if k.startswith('K_LQ_scaled')])


def klq_grid(si: list[str], scaled: list[str]
             ) -> tuple[Figure, np.ndarray, list[list[str]], int]:
    """Return (figure, axes, columns, rows) of Fig. 8: a column per non-empty key list."""
    columns = [col for col in (si, scaled) if col]
    rows = max(len(col) for col in columns)
    fig = Figure(figsize=(5.5 * len(columns), 2.3 * rows + 0.8), dpi=DPI,
                 layout='constrained')
    axes = np.atleast_2d(fig.subplots(rows, len(columns), sharex=True, squeeze=False))
    return fig, axes, columns, rows


def fig8(record: RunRecord, controller: str) -> Figure:
    """Draw Fig. 8: the K_LQ coefficients over time (or say that there are none)."""
    diags = record.diagnostics
    si, scaled = klq_keys(diags.keys)
    if not si and not scaled:
        fig = Figure(figsize=(7, 3), dpi=DPI)
        fig.text(0.5, 0.5, f'Fig. 8: controller "{controller}" has no K_LQ coefficients\n'
                 '(no K_LQ_* keys on /controller/diagnostics;\n'
                 'record a run with --controller smc for this figure)',
                 ha='center', va='center')
        return fig
    t = np.asarray(record.t[:len(diags)]) * US
    fig, axes, columns, rows = klq_grid(si, scaled)
    for j, col in enumerate(columns):
        for i, key in enumerate(col):
            ax = axes[i, j]
            values = diags.column(key)
            ax.step(t, values, where='post', lw=0.9, color=f'C{i}', label=key)
            ax.set_title(f'{key} (final {values[-1]:.4g})', fontsize=9)
            ax.legend(fontsize=7, loc='best')
            ax.grid(alpha=0.3)
        axes[rows - 1, j].set_xlabel('time [us]')
        for i in range(len(col), rows):
            axes[i, j].set_visible(False)
    axes[0, 0].set_ylabel('SI units')
    if len(columns) > 1:
        axes[0, 1].set_ylabel('scaled coordinates')
    fig.suptitle(f'Fig. 8: optimal sliding-surface slopes $K_{{LQ}}$ ({controller})')
    return fig


def fig9(line: Timeline, metrics: Metrics, stats: Statistics) -> Figure:
    """Draw Fig. 9: (a) tip-particle and (b) particle-substrate JKR depths."""
    t = line.t
    contact = metrics.get('contact_time', np.nan)
    fig = Figure(figsize=(11, 4.5), dpi=DPI, layout='constrained')
    a, b = fig.subplots(1, 2)
    for ax, name, label, title, color in (
            (a, 'jkr_depth_tp', r'$\delta_{tp}$', '(a) tip-particle penetration depth', 'C0'),
            (b, 'jkr_depth_ps', r'$\delta_{ps}$', '(b) particle-substrate penetration depth',
             'C1')):
        values = line.output(name)
        ax.plot(t * US, values * NM, lw=0.8, color=color, label=label)
        _contact_inset(ax, t, values, _settled(stats, contact), NM, color)
        _contact_line(ax, contact)
        ax.set_title(title)
        ax.set_xlabel('time [us]')
        ax.set_ylabel('depth [nm]')
        _plain(ax)
        ax.legend(fontsize=7, loc='upper left')
        ax.grid(alpha=0.3)
    fig.suptitle('Fig. 9: JKR contact deformations (integrator resolution)')
    return fig


def _detail_column(axes: Sequence[Axes], line: Timeline, part: Particle, t0: float,
                   t1: float, origin: float, scale: float, unit: str,
                   ticks: np.ndarray) -> None:
    sel = (line.t >= t0) & (line.t <= t1)
    ts = (line.t[sel] - origin) * scale
    t_p, y_p, v_p = part
    sel_p = (t_p >= t0) & (t_p <= t1)
    ts_p = (t_p[sel_p] - origin) * scale
    pos, force, vel = axes
    pos.plot(ts_p, y_p[sel_p] * NM, '.-', ms=1.5, lw=0.8, label='$y_p$ (integrator steps)')
    inside = ticks[(ticks >= t0) & (ticks <= t1)]
    if len(inside):
        y_ticks = np.interp(inside, t_p, y_p)
        pos.plot((inside - origin) * scale, y_ticks * NM, 'ks', ms=4,
                 label='per-tick samples (1 us)')
    pos.set_ylabel('y_p [nm]')
    _plain(pos)
    force.plot(ts, line.output('push_force_y')[sel] * NN, lw=2.5, alpha=0.5,
               label='pushing force $F n_y$')
    force.plot(ts, line.output('friction_force')[sel] * NN, lw=0.9, label='LuGre friction')
    force.set_ylabel('force [nN]')
    vel.plot(ts_p, v_p[sel_p] * 1e3, lw=0.9, color='C2', label='particle velocity')
    vel.set_ylabel('velocity [mm/s]')
    vel.set_xlabel(f'time [{unit}]' + (f' from {origin * US:.4f} us' if origin else ''))
    for ax in axes:
        for tick in inside:
            ax.axvline((tick - origin) * scale, color='k', alpha=0.5, lw=0.8, ls='--')
        ax.legend(fontsize=7, loc='best')
        ax.grid(alpha=0.3)


def stickslip_detail(line: Timeline, record: RunRecord, slips: list[Slip],
                     part: Particle | None = None, window: str | None = None) -> Figure:
    """
    Draw the stick-slip detail: three slips (us) and one slip (ns), forces, velocity.

    ``window``: which part of a long run ``line`` covers (said in the title).
    """
    where = f' ({window})' if window else ''
    if not slips:
        fig = Figure(figsize=(7, 3), dpi=DPI)
        fig.text(0.5, 0.5, f'Stick-slip detail: no slips detected in the pushing '
                 f'window{where}', ha='center', va='center', wrap=True)
        return fig
    part = particle(line) if part is None else part
    i = max(0, min(len(slips) // 2, len(slips) - 3))
    group = slips[i:i + 3]
    one = slips[i]
    fig = Figure(figsize=(12, 8), dpi=DPI, layout='constrained')
    axes = fig.subplots(3, 2)
    ticks = np.asarray(record.t)
    span = group[-1].end - group[0].start
    pad = max(0.15 * span, 50e-9)
    _detail_column(axes[:, 0], line, part, group[0].start - pad, group[-1].end + pad, 0.0, US,
                   'us', ticks)
    axes[0, 0].set_title(f'slips {i + 1}-{i + len(group)} of {len(slips)} '
                         '(dashed: control ticks)')
    _detail_column(axes[:, 1], line, part, one.start - SLIP_ZOOM, one.end + SLIP_ZOOM, one.start,
                   NS, 'ns', ticks)
    axes[0, 1].set_title(f'slip {i + 1}: {one.size * NM * 10:.3f} Å in '
                         f'{one.duration * NS:.2f} ns')
    fig.suptitle(f'Stick-slip detail at integrator resolution{where}')
    return fig


def write_figures(line: Timeline, record: RunRecord, controller: str, metrics: Metrics,
                  stats: Statistics, slips: list[Slip], out_dir: Path, warning: str | None = None,
                  part: Particle | None = None) -> list[Path]:
    """
    Write every figure of :data:`FILES` into ``out_dir``; return their paths.

    ``part``: the particle trajectory to draw (default: the timeline's); ``warning``: a
    watermark on every figure.
    """
    out_dir = Path(out_dir)
    figures = [fig7(line, record, metrics, stats, part), fig8(record, controller),
               fig9(line, metrics, stats), stickslip_detail(line, record, slips, part)]
    paths = []
    for fig, name in zip(figures, FILES):
        if warning:
            fig.text(0.5, 0.5, warning, color='red', alpha=0.4, fontsize=20, ha='center',
                     va='center', rotation=20)
        fig.savefig(out_dir / name)
        paths.append(out_dir / name)
    return paths

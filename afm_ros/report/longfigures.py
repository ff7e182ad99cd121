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
Figs. 7-9 of a long run, drawn from min/max envelopes (pure: matplotlib, Agg).

The same panels as :mod:`afm_ros.report.figures`, each curve a band between the min and
the max of every pixel column (:mod:`afm_ros.report.decimate`): bounded memory and time
at 1e6 periods, and no slip or undershoot hidden by the decimation. The separation band
includes the period extremes over every integrator step. The stick-slip detail is drawn
at integrator resolution from one window (:func:`afm_ros.report.figures.stickslip_detail`,
its title says which).
"""
from __future__ import annotations

from typing import TYPE_CHECKING

from matplotlib.axes import Axes
from matplotlib.figure import Figure
import numpy as np

from afm_ros.report.decimate import diagnostics_envelope, Envelope
from afm_ros.report.figures import _num, _plain, ANGSTROM, DPI, klq_grid, klq_keys, NM, NN
from afm_ros.runrecord import RunRecord

if TYPE_CHECKING:  # annotations only
    from afm_ros.metrics import Metrics
    from afm_ros.report.stickslip import Statistics

MS = 1e3


def _band(ax: Axes, env: Envelope, scale: float, label: str, color: str = 'C0',
          time_scale: float = MS) -> None:
    t = env.t * time_scale
    ax.fill_between(t, env.lo * scale, env.hi * scale, step='post', color=color, alpha=0.5,
                    lw=0, label=f'{label} (min-max per pixel)')
    ax.plot(t, 0.5 * (env.lo + env.hi) * scale, color=color, lw=0.5, drawstyle='steps-post')


def _finish(fig: Figure, axes: list[Axes], contact: float, title: str, note: str) -> Figure:
    for ax in axes:
        if np.isfinite(contact):
            ax.axvline(contact * MS, color='0.6', lw=0.8, ls=':', label='first contact')
        ax.set_xlabel('time [ms]')
        ax.legend(fontsize=7, loc='best')
        ax.grid(alpha=0.3)
    fig.suptitle(f'{title}\n{note}', fontsize=10)
    return fig


def fig7(env: dict[str, Envelope], metrics: Metrics, stats: Statistics, note: str) -> Figure:
    """Draw Fig. 7 of a long run: apex height, control force, particle, separation."""
    fig = Figure(figsize=(11, 8), dpi=DPI, layout='constrained')
    (a, b), (c, d) = fig.subplots(2, 2)
    _band(a, env['apex_height'], NM, 'apex height $z_a$')
    _band(a, env['set_height'], NM, 'set height $h_{ref}$', 'k')
    a.set_title(f'(a) tip apex height (max undershoot '
                f'{_num(metrics.get("height_undershoot_max"), ANGSTROM, ".3f", " Å")})')
    a.set_ylabel('height [nm]')
    _plain(a)
    _band(b, env['force'], NN, 'u (zero-order hold)')
    b.set_title(f'(b) control force (peak {_num(metrics.get("force_peak"), NN, ".3f", " nN")})')
    b.set_ylabel('force [nN]')
    _band(c, env['y_p'], NM, 'particle $y_p$ (ticks)')
    _band(c, env['stage'], NM, 'stage $y_c$', 'k')
    c.set_title(f'(c) particle position (travel '
                f'{_num(metrics.get("particle_travel"), NM, ".2f", " nm")}, velocity ratio '
                f'{_num(metrics.get("mean_velocity_ratio"), 1.0, ".4f")})')
    c.set_ylabel('y [nm]')
    _band(d, env['separation'], ANGSTROM, 'separation h (every step)')
    d.axhline(3.75, color='r', lw=0.8, ls='--', label='$a_0$ = 3.75 Å (repulsive below)')
    d.set_title(f'(d) tip-particle separation (detail window mean '
                f'{_num(stats.get("mean_separation_contact"), ANGSTROM, ".2f", " Å")})')
    d.set_ylabel('h [Å]')
    return _finish(fig, [a, b, c, d], metrics.get('contact_time', np.nan),
                   'Fig. 7: nanoparticle pushing under height control', note)


def fig9(env: dict[str, Envelope], metrics: Metrics, note: str) -> Figure:
    """Draw Fig. 9 of a long run: the JKR depths (at the ticks)."""
    fig = Figure(figsize=(11, 4.5), dpi=DPI, layout='constrained')
    a, b = fig.subplots(1, 2)
    _band(a, env['jkr_depth_tp'], NM, r'$\delta_{tp}$ (ticks)')
    a.set_title('(a) tip-particle penetration depth')
    _band(b, env['jkr_depth_ps'], NM, r'$\delta_{ps}$ (ticks)', 'C1')
    b.set_title('(b) particle-substrate penetration depth')
    for ax in (a, b):
        ax.set_ylabel('depth [nm]')
        _plain(ax)
    return _finish(fig, [a, b], metrics.get('contact_time', np.nan),
                   'Fig. 9: JKR contact deformations', note)


def fig8(record: RunRecord, controller: str) -> Figure:
    """Draw Fig. 8 of a long run: the K_LQ coefficients' envelopes (or say there are none)."""
    si, scaled = klq_keys(record.diagnostics.keys)
    if not si and not scaled:
        fig = Figure(figsize=(7, 3), dpi=DPI)
        fig.text(0.5, 0.5, f'Fig. 8: controller "{controller}" has no K_LQ coefficients\n'
                 '(no K_LQ_* keys on /controller/diagnostics)', ha='center', va='center')
        return fig
    fig, axes, columns, rows = klq_grid(si, scaled)
    for j, col in enumerate(columns):
        for i, key in enumerate(col):
            env = diagnostics_envelope(record, key)
            _band(axes[i, j], env, 1.0, key, f'C{i}')
            final = record.diagnostics[-1][key]
            axes[i, j].set_title(f'{key} (final {final:.4g})', fontsize=9)
            axes[i, j].legend(fontsize=7, loc='best')
            axes[i, j].grid(alpha=0.3)
        axes[rows - 1, j].set_xlabel('time [ms]')
        for i in range(len(col), rows):
            axes[i, j].set_visible(False)
    fig.suptitle(f'Fig. 8: optimal sliding-surface slopes $K_{{LQ}}$ ({controller}), '
                 f'min-max per pixel')
    return fig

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
Figures of a study's table: metric vs each swept parameter per controller, histograms.

Pure matplotlib (:class:`matplotlib.figure.Figure`, no pyplot state, rendered by Agg when
saved). Written to ``<out>/figures/``:

- ``sweep_<path>.png`` per swept path: for each metric of :data:`FIGURE_METRICS`, the
  mean over the samples and the other swept paths (bars: min to max) against the swept
  value, one line per controller, and the success rate;
- ``histograms.png`` when the study has uncertainty: per metric, one histogram per
  controller over every finished run.
"""
from __future__ import annotations

from pathlib import Path
import re
from typing import Any, Mapping, Sequence

from matplotlib.figure import Figure
import numpy as np

from afm_ros.study.spec import Study

#: (metric, axis label, display factor).
FIGURE_METRICS = (('height_error_rms', 'height error RMS [pm]', 1e12),
                  ('height_error_max', 'height error max [pm]', 1e12),
                  ('force_peak', 'force peak [nN]', 1e9),
                  ('force_rms', 'force RMS [nN]', 1e9))


def _finished(rows: Sequence[Mapping[str, Any]]) -> list[Mapping[str, Any]]:
    return [r for r in rows if not r['error']]


def sweep_figure(rows: Sequence[Mapping[str, Any]], path: str,
                 controllers: Sequence[str]) -> Figure:
    """Return the metrics and success rate vs swept ``path``, a line per controller."""
    fig = Figure(figsize=(10, 7), layout='constrained')
    axes = fig.subplots(2, 3).ravel()
    numeric = all(isinstance(r[path], (int, float)) for r in rows)
    levels = sorted({r[path] for r in rows}) if numeric else list(dict.fromkeys(
        r[path] for r in rows))
    x = np.array(levels, dtype=float) if numeric else np.arange(len(levels))
    for name in controllers:
        mine = [r for r in rows if r['controller'] == name]
        for ax, (key, label, factor) in zip(axes, FIGURE_METRICS):
            stats = []
            for level in levels:
                v = np.array([r[key] for r in _finished(mine) if r[path] == level], float)
                stats.append((v.mean(), v.min(), v.max()) if len(v) else (np.nan,) * 3)
            mean, low, high = (np.array(s) * factor for s in zip(*stats))
            ax.errorbar(x, mean, yerr=[mean - low, high - mean], marker='o', capsize=3,
                        label=name)
            ax.set_ylabel(label)
        rate = [np.mean([bool(r['success']) for r in mine if r[path] == level])
                for level in levels]
        axes[len(FIGURE_METRICS)].plot(x, rate, marker='o', label=name)
    axes[len(FIGURE_METRICS)].set_ylabel('success rate')
    axes[len(FIGURE_METRICS)].set_ylim(-0.05, 1.05)
    axes[-1].set_axis_off()
    for ax in axes[:-1]:
        ax.set_xlabel(path)
        if numeric and min(levels) > 0 and max(levels) / min(levels) > 20:
            ax.set_xscale('log')
        if not numeric:
            ax.set_xticks(x, [str(v) for v in levels], rotation=30, fontsize=7)
    axes[0].legend(fontsize=8)
    fig.suptitle(f'mean over samples (bars: min to max) vs {path}')
    return fig


def histogram_figure(rows: Sequence[Mapping[str, Any]], controllers: Sequence[str]) -> Figure:
    """Return histograms of the :data:`FIGURE_METRICS` per controller (Monte Carlo)."""
    fig = Figure(figsize=(10, 7), layout='constrained')
    axes = fig.subplots(2, 2).ravel()
    done = _finished(rows)
    for ax, (key, label, factor) in zip(axes, FIGURE_METRICS):
        values = np.array([r[key] for r in done], dtype=float) * factor
        if not len(values):
            continue
        bins = np.histogram_bin_edges(values, bins=20)
        for name in controllers:
            v = np.array([r[key] for r in done if r['controller'] == name], float) * factor
            ax.hist(v, bins=bins, histtype='step', linewidth=1.5, label=name)
        ax.set_xlabel(label)
        ax.set_ylabel('runs')
    axes[0].legend(fontsize=8)
    fig.suptitle(f'{len(done)} finished runs')
    return fig


def write_figures(study: Study, rows: Sequence[Mapping[str, Any]],
                  out_dir: str | Path) -> list[Path]:
    """Write the figures of ``study`` from its table ``rows``; return their paths."""
    folder = Path(out_dir) / 'figures'
    folder.mkdir(parents=True, exist_ok=True)
    written = []
    for path in study.sweep_paths:
        name = re.sub(r'[^A-Za-z0-9_.-]+', '_', path)
        target = folder / f'sweep_{name}.png'
        fig = sweep_figure(rows, study.sweep_column(path), study.controllers)
        fig.savefig(target, dpi=100)
        written.append(target)
    if study.uncertain:
        target = folder / 'histograms.png'
        histogram_figure(rows, study.controllers).savefig(target, dpi=100)
        written.append(target)
    return written

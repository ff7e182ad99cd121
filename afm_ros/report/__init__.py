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
Reproduce the paper's figures and metrics from a run (pure: no ROS imports).

:func:`write_report` takes a :class:`~afm_ros.embedded.RunRecord` (embedded, or decoded
from a bag by :func:`afm_ros.nodes.bagrecord.record_from_bag`) and the configuration it
ran, and writes the figures of :data:`afm_ros.report.figures.FILES` and ``metrics.json``
(:data:`METRICS_FILE`): the launcher's summary metrics plus the stick-slip statistics.
"""
from __future__ import annotations

from dataclasses import dataclass
import json
import math
from pathlib import Path
from typing import Any, TYPE_CHECKING

import numpy as np

from afm_ros.metrics import METRICS, Metrics, summary_metrics
from afm_ros.report import decimate, longfigures, stickslip
from afm_ros.report.figures import FILES, stickslip_detail, write_figures
from afm_ros.report.stickslip import Statistics
from afm_ros.report.timeline import (
    full_record,
    has_full_substeps,
    recorded_path,
    Timeline,
    timeline,
)
from afm_ros.runrecord import RunRecord

if TYPE_CHECKING:  # annotations only
    from afm_ros.config import WorkcellConfig

METRICS_FILE = 'metrics.json'


@dataclass(frozen=True)
class Report:
    """What :func:`write_report` wrote and measured."""

    files: list[Path]
    summary: dict[str, float | bool]
    stick_slip: dict[str, float]
    warnings: list[str]


def _json_value(value: Any) -> Any:
    """JSON has no nan: write null."""
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    value = float(value)
    return value if math.isfinite(value) else None


def _slips_in(t: np.ndarray, y: np.ndarray, threshold: float, contact_time: float) -> int:
    slips = stickslip.detect_slips(t, y, threshold)
    return sum(1 for s in slips if s.start >= contact_time)


def write_report(record: RunRecord, config: WorkcellConfig, out_dir: str | Path) -> Report:
    """
    Write the figures and ``metrics.json`` for ``record`` (ran with ``config``).

    Statistics come from the run at integrator resolution; when a bag's re-integration
    does not reproduce its recorded ticks (a bag not made by this plant), from what was
    recorded instead (``/particle_path`` and the per-tick separations), and the report
    says so (:attr:`Report.warnings`).
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    if decimate.is_long(record):
        return _write_long_report(record, config, out)
    line = timeline(record, config)
    # A bag's sub-steps hold only y_p: judge contact on the re-integrated steps instead.
    summary = summary_metrics(full_record(record, line) if line.source == 'resimulated'
                              and line.reproduces_record else record, config)
    contact = summary['contact_time']
    path = None if has_full_substeps(record) else recorded_path(record)
    warnings = []
    if line.reproduces_record:
        stats, slips = stickslip.statistics(line, record, contact)
        source = 'timeline'
    else:
        warnings.append(f're-integrating the recorded ticks does not reproduce them (max '
                        f'|dy_p| {line.max_deviation:.3g} m): the statistics use the '
                        f'recorded path and ticks, the sub-period curves are not the run')
        ticks = (np.asarray(record.t), np.asarray(record.outputs)[:, 0])
        stats, slips = stickslip.statistics(line, record, contact, trajectory=path,
                                            separation=ticks)
        source = 'recorded path'
    part = None
    if warnings and path is not None:
        t_u, y_u = stickslip.unique_times(*path)
        part = (t_u, y_u, np.gradient(y_u, t_u) if len(t_u) > 1 else np.zeros_like(y_u))
    name = config.controller.name
    files = write_figures(line, record, name, summary, stats, slips, out,
                          warning='NOT THE RECORDED RUN: see metrics.json' if warnings
                          else None, part=part)
    threshold = stats['velocity_threshold']
    doc = _document(name, summary, stats, source, line, contact, warnings)
    doc['recorded_path_slip_count'] = (None if path is None or not math.isfinite(contact)
                                       else _slips_in(*path, threshold, contact))
    return _finish(out, files, doc, summary, stats, warnings)


def _document(name: str, summary: Metrics, stats: Statistics, source: str, line: Timeline,
              contact: float, warnings: list[str]) -> dict[str, Any]:
    """Return the body of ``metrics.json``."""
    threshold = stats['velocity_threshold']
    return {
        'controller': name,
        'summary': {key: _json_value(summary[key]) for key, _ in METRICS},
        'stick_slip': {key: _json_value(stats[key]) for key, _ in stickslip.STATISTICS},
        'units': {**dict(METRICS), **dict(stickslip.STATISTICS)},
        'statistics_from': source,
        'timeline': {'source': line.source, 'points': int(len(line.t)),
                     'max_resimulation_deviation_m': line.max_deviation,
                     'reproduces_record': line.reproduces_record,
                     'slip_count': _slips_in(line.t, line.x[:, 1], threshold, contact)},
        'recorded_path_slip_count': None,
        'warnings': warnings,
        'notes': {
            'slips_per_nm': 'slips per nm the particle travelled from first contact',
            'stuck_fraction': 'time outside slips / time from first contact to the end',
            'velocity_threshold': 'slip: |dy_p/dt| over an integrator step above this',
            'motion_onset': 'first slip of the run, either direction (snap-in)',
            'push_onset': 'first forward slip after first contact',
            'timeline': 'resimulated: sub-steps re-integrated from the recorded tick states '
                        'and commands (a bag records only y_p between ticks, at ns stamps)',
        },
    }


def _finish(out: Path, files: list[Path], doc: dict[str, Any], summary: dict[str, float | bool],
            stats: dict[str, float], warnings: list[str]) -> Report:
    metrics_path = out / METRICS_FILE
    metrics_path.write_text(json.dumps(doc, indent=2) + '\n')
    return Report(files=[*files, metrics_path], summary=summary, stick_slip=stats,
                  warnings=warnings)


def _write_long_report(record: RunRecord, config: WorkcellConfig, out: Path) -> Report:
    """
    Report a long run: envelopes for Figs. 7-9, the statistics of one detail window.

    The summary metrics cover the whole run (:func:`summary_metrics` reads it by chunks);
    the stick-slip statistics and detail figure the window of
    :func:`decimate.detail_range`, at integrator resolution.
    """
    summary = summary_metrics(record, config)
    contact = summary['contact_time']
    k0, k1, how = decimate.detail_range(record, contact)
    window = decimate.window_record(record, k0, k1)
    line = timeline(window, config)
    stats, slips = stickslip.statistics(line, window, contact,
                                        threshold=stickslip.default_threshold(window))
    t0, t1 = window.t[0], window.t[-1]
    where = (f'{"kept" if how == "kept" else "re-integrated"} window '
             f'{t0 * 1e3:.4f}-{t1 * 1e3:.4f} ms, periods {k0}-{k1}')
    note = (f'{record.n_periods} periods drawn as min-max per pixel column; stick-slip '
            f'statistics from the {where}')
    env = decimate.envelopes(record)
    name = config.controller.name
    figures = [longfigures.fig7(env, summary, stats, note), longfigures.fig8(record, name),
               longfigures.fig9(env, summary, note),
               stickslip_detail(line, window, slips, window=where)]
    files = []
    for fig, fname in zip(figures, FILES):
        fig.savefig(out / fname)
        files.append(out / fname)
    doc = _document(name, summary, stats, f'detail window ({where})', line, contact, [])
    doc['detail_window'] = {'first_period': k0, 'end_period': k1, 'start_s': t0,
                            'end_s': t1, 'steps': 'kept' if how == 'kept' else how}
    doc['notes']['long_run'] = ('figures 7-9 are min-max envelopes per pixel column over '
                                'the ticks and the per-period extremes; the stick-slip '
                                'statistics cover the detail window only')
    return _finish(out, files, doc, summary, stats, [])

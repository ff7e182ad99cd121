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
from typing import Any

import numpy as np

from afm_ros.metrics import METRICS, summary_metrics
from afm_ros.report import stickslip
from afm_ros.report.figures import write_figures
from afm_ros.report.timeline import has_full_substeps, timeline

METRICS_FILE = 'metrics.json'


@dataclass(frozen=True)
class Report:
    """What :func:`write_report` wrote and measured."""

    files: list[Path]
    summary: dict[str, Any]
    stick_slip: dict[str, Any]


def _json_value(value: Any) -> Any:
    """JSON has no nan: write null."""
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    value = float(value)
    return value if math.isfinite(value) else None


def _recorded_path_slips(record: Any, threshold: float, contact_time: float) -> int | None:
    """Slips in the record's own sub-step y_p (a bag's /particle_path), as a cross-check."""
    if not record.substep_t or has_full_substeps(record):
        return None
    t = np.concatenate([np.asarray(ts, dtype=float) for ts in record.substep_t])
    y = np.concatenate([np.asarray(xs, dtype=float)[:, 1] for xs in record.substep_x])
    slips = stickslip.detect_slips(t, y, threshold)
    return sum(1 for s in slips if s.start >= contact_time)


def write_report(record: Any, config: Any, out_dir: str | Path) -> Report:
    """Write the figures and ``metrics.json`` for ``record`` (ran with ``config``)."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    line = timeline(record, config)
    summary = summary_metrics(record, config)
    stats, slips = stickslip.statistics(line, record, summary['contact_time'])
    name = config.controller.name
    files = write_figures(line, record, name, summary, stats, slips, out)
    doc = {
        'controller': name,
        'summary': {key: _json_value(summary[key]) for key, _ in METRICS},
        'stick_slip': {key: _json_value(stats[key]) for key, _ in stickslip.STATISTICS},
        'units': {**dict(METRICS), **dict(stickslip.STATISTICS)},
        'timeline': {'source': line.source, 'points': int(len(line.t)),
                     'max_resimulation_deviation_m': line.max_deviation},
        'recorded_path_slip_count': _recorded_path_slips(
            record, stats['velocity_threshold'], summary['contact_time']),
        'notes': {
            'slips_per_nm': 'slips per nm the particle travelled from first contact',
            'stuck_fraction': 'time outside slips / time from first contact to the end',
            'velocity_threshold': 'slip: |dy_p/dt| over an integrator step above this',
            'motion_onset': 'first slip of the run, either direction (snap-in)',
            'push_onset': 'first forward slip after first contact',
            'timeline': 'resimulated: sub-steps re-integrated from the recorded tick states '
                        'and commands (a bag records only y_p between ticks)',
        },
    }
    metrics_path = out / METRICS_FILE
    metrics_path.write_text(json.dumps(doc, indent=2) + '\n')
    return Report(files=[*files, metrics_path], summary=summary, stick_slip=stats)

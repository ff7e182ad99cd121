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
The tidy results of a study: a row per run, summaries per controller and per sweep point.

Files written to the study's folder (Parquet via pyarrow, and the same tables as CSV):

- ``table.parquet`` / ``table.csv``: one row per run, in study order: ``run``, ``key``
  (configuration hash), ``point`` (sweep point), ``controller``, ``sample``, ``seed``,
  one column per swept path (a list value as JSON text; ``<path> (nominal)``
  when the path is also uncertain), one per uncertain parameter (its
  drawn value), every metric of :data:`afm_ros.metrics.METRICS` (None for a failed run),
  ``physics_time`` and ``wall_time`` [s] (the only columns that differ between two
  invocations), ``error`` (empty when the run finished), ``code`` (the hash of the
  afm_ros sources that computed it, :func:`afm_ros.study.engine.code_fingerprint`).
- ``summary_controller.*`` and ``summary_point.*`` (per sweep point and controller):
  ``n`` runs, ``failed``, ``success`` with ``success_rate`` over all n (a failed run is
  not a success) and its 95 % Wilson interval ``success_low`` / ``success_high``,
  ``jumped_over``, ``lost_contact``, and mean / std / max of the error and effort
  metrics of :data:`STAT_METRICS` over the runs that finished.
"""
from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any, Iterable, Mapping, Sequence

import numpy as np

from afm_ros.metrics import METRICS
from afm_ros.study.engine import RUN_FIELDS
from afm_ros.study.spec import Study

#: Metrics summarized by mean, std and max.
STAT_METRICS = ('height_error_rms', 'height_error_max', 'height_undershoot_max',
                'force_rms', 'force_peak', 'u_tv_per_ms', 'u_tv_per_ms_contact', 'du_rms',
                'chattering_per_ms')
#: Two-sided 95 % normal quantile, scipy.stats.norm.ppf(0.975).
Z95 = 1.959963984540054
#: Columns that are timings: excluded when tables are compared bit for bit.
TIMING_COLUMNS = ('physics_time', 'wall_time')


def wilson_interval(successes: int, n: int, z: float = Z95) -> tuple[float, float]:
    """
    Return the Wilson score interval of a binomial proportion (Wilson 1927).

    ``(p + z^2/2n -+ z sqrt(p (1 - p)/n + z^2/4n^2)) / (1 + z^2/n)``, p = successes / n;
    (nan, nan) for n = 0. Unlike the Wald interval it stays inside [0, 1] and is not
    empty at p = 0 or 1, the usual case of a robust controller.
    """
    if n == 0:
        return math.nan, math.nan
    p = successes / n
    denom = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / denom
    half = z * math.sqrt(p * (1.0 - p) / n + z * z / (4 * n * n)) / denom
    # At p = 0 (p = 1) the bound is exactly 0 (1); the formula leaves a rounding residue.
    low = 0.0 if successes == 0 else max(0.0, centre - half)
    high = 1.0 if successes == n else min(1.0, centre + half)
    return low, high


def _cell(value: Any) -> Any:
    return json.dumps(value) if isinstance(value, (list, tuple)) else value


def table_rows(study: Study, rows: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """Return the tidy rows: run identity, swept and drawn values, metrics, timings."""
    out = []
    for run, row in zip(study.runs, rows):
        cells: dict[str, Any] = {'run': run.index, 'key': run.key, 'point': run.point,
                                 'controller': run.controller, 'sample': run.sample,
                                 'seed': study.seed}
        cells.update({study.sweep_column(path): _cell(run.swept[path])
                      for path in study.sweep_paths})
        cells.update({u.column: run.drawn[u.column] for u in study.uncertain})
        cells.update({key: row.get(key) for key, _ in METRICS})
        cells.update({key: row.get(key) for key in RUN_FIELDS})
        out.append(cells)
    return out


def summarize(rows: Iterable[Mapping[str, Any]],
              by: Sequence[str]) -> list[dict[str, Any]]:
    """Return one summary row per distinct value of the ``by`` columns (first-seen order)."""
    groups: dict[tuple[Any, ...], list[Mapping[str, Any]]] = {}
    for row in rows:
        groups.setdefault(tuple(row[c] for c in by), []).append(row)
    out = []
    for values, members in groups.items():
        ok = [r for r in members if not r['error']]
        wins = sum(bool(r['success']) for r in ok)
        low, high = wilson_interval(wins, len(members))
        cells: dict[str, Any] = dict(zip(by, values))
        cells.update(n=len(members), failed=len(members) - len(ok), success=wins,
                     success_rate=wins / len(members), success_low=low, success_high=high,
                     jumped_over=sum(bool(r['jumped_over']) for r in ok),
                     lost_contact=sum(bool(r['lost_contact']) for r in ok))
        for key in STAT_METRICS:
            x = np.array([r[key] for r in ok], dtype=float)
            cells[f'{key}_mean'] = float(x.mean()) if len(x) else math.nan
            cells[f'{key}_std'] = float(x.std(ddof=1)) if len(x) > 1 else math.nan
            cells[f'{key}_max'] = float(x.max()) if len(x) else math.nan
        out.append(cells)
    return out


def write_table(rows: Sequence[Mapping[str, Any]], path_stem: Path) -> None:
    """Write ``rows`` as ``<stem>.parquet`` and ``<stem>.csv`` (one pyarrow table)."""
    import pyarrow as pa
    import pyarrow.csv as pacsv
    import pyarrow.parquet as pq

    table = pa.Table.from_pylist(list(rows))
    pq.write_table(table, path_stem.with_suffix('.parquet'))
    pacsv.write_csv(table, path_stem.with_suffix('.csv'))


def read_table(path: str | Path) -> list[dict[str, Any]]:
    """Return the rows of a Parquet table written by :func:`write_table`."""
    import pyarrow.parquet as pq

    return pq.read_table(path).to_pylist()


def write_results(study: Study, runs_rows: Sequence[Mapping[str, Any]],
                  out_dir: str | Path) -> dict[str, Any]:
    """Write the run table and both summaries; return the all-runs summary row."""
    out_dir = Path(out_dir)
    rows = table_rows(study, runs_rows)
    write_table(rows, out_dir / 'table')
    write_table(summarize(rows, ['controller']), out_dir / 'summary_controller')
    by_point = ['point', *map(study.sweep_column, study.sweep_paths), 'controller']
    write_table(summarize(rows, by_point), out_dir / 'summary_point')
    for row in rows:
        row['all'] = 'all'
    return summarize(rows, ['all'])[0]


def summary_line(study: Study, total: Mapping[str, Any], n_run: int, n_reused: int,
                 elapsed: float, out_dir: Path) -> str:
    """Return the final one-line summary of an invocation."""
    return (f'study {study.name}: {total["n"]} runs ({n_run} run now, {n_reused} reused), '
            f'{total["failed"]} failed, success {100 * total["success_rate"]:.1f} % '
            f'[{100 * total["success_low"]:.1f}, {100 * total["success_high"]:.1f}] (95 %), '
            f'{total["jumped_over"]} jumped over, {total["lost_contact"]} lost contact; '
            f'{elapsed:.1f} s; results in {out_dir}')

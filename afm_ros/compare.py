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
Compare controllers: run each registered controller embedded on one scenario, print a table.

Usage::

    python -m afm_ros.compare [--config FILE] [--scenario NAME] [--controllers a,b]

Every controller runs the same scenario of the parameters file (default: the shipped one;
``--scenario``: a shipped overlay of :func:`afm_ros.config.available_scenarios` over it)
with its own gain group ``controller.<name>``, in-process (:func:`afm_ros.embedded.
run_embedded`, the reference the ROS workcell must equal). Metrics:
:func:`afm_ros.metrics.summary_metrics`. A controller whose run fails (the plant cannot
be integrated, a non-finite command) gets a row saying why, and the exit status is 1.
"""

from __future__ import annotations

import argparse
import math
import sys
from typing import Any, Sequence

from afm_ros.config import available_scenarios, load_config, WorkcellConfig
from afm_ros.control.base import ControllerError
from afm_ros.control.registry import available, check_names
from afm_ros.embedded import run_embedded
from afm_ros.metrics import summary_metrics
from afm_ros.model.plant import IntegrationError
from afm_ros.params import ParameterError

#: Table columns: (metric key, header, display factor).
COLUMNS = (
    ('height_error_rms', 'e_rms[pm]', 1e12),
    ('height_error_max', 'e_max[pm]', 1e12),
    ('height_undershoot_max', 'under[pm]', 1e12),
    ('force_peak', 'u_pk[nN]', 1e9),
    ('force_rms', 'u_rms[nN]', 1e9),
    ('u_tv_per_ms', 'TV_u[nN/ms]', 1e9),
    ('u_tv_per_ms_contact', 'TV_c[nN/ms]', 1e9),
    ('du_rms', 'du_rms[pN]', 1e12),
    ('particle_travel', 'travel[nm]', 1e9),
    ('mean_velocity_ratio', 'v_p/v_st', 1.0),
    ('success', 'success', None),
)


def run_one(config: WorkcellConfig, name: str) -> dict[str, Any]:
    """Run controller ``name`` on the scenario of ``config``; return its metrics."""
    controller = config.create_controller(name)
    record = run_embedded(config, controller)
    metrics = summary_metrics(record, config)
    metrics['wall_time'] = record.wall_time
    return metrics


def format_table(rows: Sequence[tuple[str, dict[str, Any] | str]]) -> str:
    """Return the comparison table; a row is (name, metrics) or (name, failure reason)."""
    headers = ['controller'] + [header for _, header, _ in COLUMNS]
    lines = []
    for name, metrics in rows:
        if isinstance(metrics, str):
            lines.append([name, f'FAILED: {metrics}'])
            continue
        cells = [name]
        for key, _, factor in COLUMNS:
            value = metrics[key]
            if factor is None:
                cells.append('yes' if value else 'no' + _why(metrics))
            elif isinstance(value, float) and math.isnan(value):
                cells.append('-')
            else:
                cells.append(f'{value * factor:.4g}')
        lines.append(cells)
    widths = [max(len(headers[i]), *(len(r[i]) for r in lines if len(r) > i))
              for i in range(len(headers))]
    out = ['  '.join(h.rjust(w) for h, w in zip(headers, widths))]
    for cells in lines:
        if len(cells) == 2 and cells[1].startswith('FAILED'):
            out.append(cells[0].rjust(widths[0]) + '  ' + cells[1])
        else:
            out.append('  '.join(c.rjust(w) for c, w in zip(cells, widths)))
    return '\n'.join(out)


def _why(metrics: dict[str, Any]) -> str:
    reasons = [text for key, text in (('lost_contact', 'lost contact'),
                                      ('jumped_over', 'jumped over')) if metrics[key]]
    if math.isnan(metrics['contact_time']):
        reasons.append('no contact')
    return f' ({", ".join(reasons)})' if reasons else ''


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point; see the module docstring. Return the exit status."""
    parser = argparse.ArgumentParser(
        prog='python -m afm_ros.compare',
        description='Run every registered controller on one scenario and compare them.')
    parser.add_argument('--config', help='ROS parameters file (default: the shipped one)')
    parser.add_argument('--controllers', help='comma-separated names (default: all '
                        'registered)')
    parser.add_argument('--scenario', help='a shipped scenario merged over the file (one of '
                        f'{", ".join(available_scenarios())})')
    args = parser.parse_args(argv)
    try:
        config = load_config(args.config, scenario=args.scenario)
        names = available()
        if args.controllers:
            chosen = [n.strip() for n in args.controllers.split(',') if n.strip()]
            check_names(chosen)
            names = chosen
        missing = [n for n in names if n not in config.controller.gains]
        if missing:
            raise ParameterError(f'no gain group controller.{missing[0]} in the parameters '
                                 f'file (needed to compare {", ".join(missing)})')
    except (ParameterError, FileNotFoundError) as exc:
        print(f'error: {exc}', file=sys.stderr)
        return 1
    sc = config.scenario
    print(f'scenario: {sc.duration * 1e6:.4g} us, segments '
          f'{", ".join(sc.segment_names)}, control period {sc.control_period * 1e6:.4g} us')
    rows: list[tuple[str, dict[str, Any] | str]] = []
    for name in names:
        try:
            rows.append((name, run_one(config, name)))
        except (IntegrationError, ControllerError, ParameterError, RuntimeError) as exc:
            rows.append((name, str(exc)))
    print(format_table(rows))
    return 1 if any(isinstance(m, str) for _, m in rows) else 0


if __name__ == '__main__':
    sys.exit(main())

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
Robustness to model error, per controller: a table and a figure (issue 13, item 4).

``python -m afm_ros.robustness [PARAMS] [--controllers a,b] [--samples N] [--seed S]
[--out DIR]`` runs the configured scenario (embedded, serial) for every controller:

- ``nominal``: the controller's model equals the plant;
- one at a time: the controller's model has one of :data:`UNCERTAIN` off by
  +-``--error`` (20 %), the plant nominal (``controller.model`` overrides);
- Monte Carlo: ``--samples`` plants with every parameter of :data:`UNCERTAIN` drawn
  uniform in [1 - error, 1 + error] times nominal (numpy ``default_rng(seed)``, the same
  plants for every controller), the controller's model pinned to the nominal values.

Per run: height error RMS and max (:func:`afm_ros.metrics.summary_metrics`), success, and
the effort of :mod:`afm_ros.effort` (total variation of u per ms, approach and contact).
Writes ``robustness.csv`` (one row per run), ``robustness.png`` and prints the summary
table. Same seed, same parameters file: the same plants and the same numbers.
"""

from __future__ import annotations

import argparse
import copy
import csv
import math
from pathlib import Path
import sys
from typing import Any, Iterable, Mapping

from matplotlib.figure import Figure
import numpy as np

from afm_ros.config import from_parameters, load_config, WorkcellConfig
from afm_ros.control.registry import check_names
from afm_ros.embedded import run_embedded
from afm_ros.metrics import summary_metrics
from afm_ros.params import ParameterError

#: Uncertain plant parameters: (label, group, key) of ``plant`` (issue 13's five).
UNCERTAIN = (
    ('E', 'cantilever', 'youngs_modulus'),
    ('m_t', 'cantilever', 'tip_mass'),
    ('H_tp', 'interaction', 'hamaker_tp'),
    ('F_s', 'friction', 'static_force'),
    ('F_c', 'friction', 'coulomb_force'),
)
CONTROLLERS = ('smc', 'discrete_smc', 'lqr')
COLUMNS = ('controller', 'case', 'factors', 'height_error_rms', 'height_error_max',
           'success', 'u_tv_per_ms', 'u_tv_per_ms_approach', 'u_tv_per_ms_contact')


def cases(samples: int, seed: int, error: float) -> list[tuple[str, str, dict[str, float]]]:
    """
    Return (case, where, factors) of every run: ``where`` is 'model' or 'plant'.

    ``factors`` maps a label of :data:`UNCERTAIN` to its multiplier of the nominal value.
    """
    out: list[tuple[str, str, dict[str, float]]] = [('nominal', 'model', {})]
    for label, _, _ in UNCERTAIN:
        for sign in (-1, 1):
            out.append((f'{label} {sign * error:+.0%}', 'model', {label: 1 + sign * error}))
    draws = np.random.default_rng(seed).uniform(1 - error, 1 + error,
                                                size=(samples, len(UNCERTAIN)))
    for i, row in enumerate(draws):
        out.append((f'mc {i}', 'plant', {lb: float(f) for (lb, _, _), f in zip(UNCERTAIN, row)}))
    return out


def case_config(base: Mapping[str, Any], controller: str, where: str,
                factors: Mapping[str, float]) -> WorkcellConfig:
    """Return the validated configuration of one run (see :func:`cases`)."""
    raw = copy.deepcopy(dict(base))
    raw['controller']['name'] = controller
    model = raw['controller'].setdefault('model', {}) or {}
    raw['controller']['model'] = model
    for label, group, key in UNCERTAIN:
        if label not in factors:
            continue
        nominal = base['plant'][group][key]
        if where == 'model':
            model.setdefault(group, {})[key] = nominal * factors[label]
        else:
            raw['plant'][group][key] = nominal * factors[label]
            model.setdefault(group, {})[key] = nominal    # the controller keeps nominal
    return from_parameters(raw)


def run_case(config: WorkcellConfig) -> dict[str, Any]:
    """Run one configuration; return its row's metrics (the summary holds the effort)."""
    m = summary_metrics(run_embedded(config), config)
    return {k: m[k] for k in COLUMNS[3:]}


def study(base: Mapping[str, Any], controllers: Iterable[str], samples: int, seed: int,
          error: float) -> list[dict[str, Any]]:
    """Return one row (:data:`COLUMNS`) per controller and case."""
    rows = []
    for name in controllers:
        for case, where, factors in cases(samples, seed, error):
            result = run_case(case_config(base, name, where, factors))
            rows.append({'controller': name, 'case': case, 'factors': ' '.join(
                f'{k}={v:.4f}' for k, v in factors.items()), **result})
    return rows


def summarize(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per controller: nominal, worst one-at-a-time, and Monte Carlo figures."""
    out = []
    for name in dict.fromkeys(r['controller'] for r in rows):
        mine = [r for r in rows if r['controller'] == name]
        nominal = next(r for r in mine if r['case'] == 'nominal')
        single = [r for r in mine if r['case'] not in ('nominal',) and
                  not r['case'].startswith('mc ')]
        htp = [r for r in single if r['case'].startswith('H_tp')]
        mc = [r for r in mine if r['case'].startswith('mc ')]
        worst = max(single, key=lambda r: r['height_error_rms'])
        out.append({
            'controller': name,
            'nominal_rms': nominal['height_error_rms'], 'nominal_max':
            nominal['height_error_max'], 'nominal_tv': nominal['u_tv_per_ms'],
            'htp_rms': max(r['height_error_rms'] for r in htp) if htp else math.nan,
            'worst_single': worst['case'], 'worst_single_rms': worst['height_error_rms'],
            'mc_n': len(mc),
            'mc_mean_rms': float(np.mean([r['height_error_rms'] for r in mc])) if mc
            else math.nan,
            'mc_worst_rms': max((r['height_error_rms'] for r in mc), default=math.nan),
            'mc_worst_max': max((r['height_error_max'] for r in mc), default=math.nan),
            'mc_success': (sum(bool(r['success']) for r in mc) / len(mc)) if mc else math.nan,
            'mc_mean_tv': float(np.mean([r['u_tv_per_ms'] for r in mc])) if mc else math.nan,
            'worst_tv': max(r['u_tv_per_ms'] for r in mine),
        })
    return out


def format_summary(summary: list[dict[str, Any]]) -> str:
    """Return the summary as a Markdown table (pm, nN/ms)."""
    head = ('| controller | nominal e RMS / max [pm] | TV of u [nN/ms] | H_tp +-20 % worst '
            'e RMS [pm] | worst one-at-a-time (e RMS [pm]) | MC mean e RMS [pm] | '
            'MC worst e RMS / max [pm] | MC success | MC mean / worst-case TV of u [nN/ms] |')
    lines = [head, '|' + '---|' * 9]
    for s in summary:
        lines.append(
            f'| {s["controller"]} | {s["nominal_rms"] * 1e12:.2f} / '
            f'{s["nominal_max"] * 1e12:.2f} | {s["nominal_tv"] * 1e9:.0f} | '
            f'{s["htp_rms"] * 1e12:.2f} | {s["worst_single"]} '
            f'({s["worst_single_rms"] * 1e12:.2f}) | {s["mc_mean_rms"] * 1e12:.2f} | '
            f'{s["mc_worst_rms"] * 1e12:.2f} / {s["mc_worst_max"] * 1e12:.2f} | '
            f'{s["mc_success"]:.0%} ({s["mc_n"]}) | {s["mc_mean_tv"] * 1e9:.0f} / '
            f'{s["worst_tv"] * 1e9:.0f} |')
    return '\n'.join(lines)


def figure(rows: list[dict[str, Any]]) -> Figure:
    """One-at-a-time e RMS per case (left) and the Monte Carlo e RMS spread (right)."""
    fig = Figure(figsize=(11, 4.2), layout='constrained')
    left, right = fig.subplots(1, 2, width_ratios=(3, 1))
    names = list(dict.fromkeys(r['controller'] for r in rows))
    single = list(dict.fromkeys(r['case'] for r in rows if not r['case'].startswith('mc ')))
    width = 0.8 / len(names)
    for i, name in enumerate(names):
        by_case = {r['case']: r for r in rows if r['controller'] == name}
        xs = np.arange(len(single)) + (i - (len(names) - 1) / 2) * width
        left.bar(xs, [by_case[c]['height_error_rms'] * 1e12 for c in single], width,
                 label=name)
        mc = [r['height_error_rms'] * 1e12 for r in rows
              if r['controller'] == name and r['case'].startswith('mc ')]
        if mc:
            right.boxplot(mc, positions=[i], widths=0.6)
    left.set_xticks(np.arange(len(single)), single, rotation=45, ha='right')
    left.set_yscale('log')     # 0.5 to 50 pm: the robust and the fragile on one axis
    left.set_ylabel('height error RMS [pm]')
    left.set_title("one model error at a time (controller's model)")
    left.legend(ncols=3, fontsize='small')
    right.set_xticks(range(len(names)), names, rotation=45, ha='right')
    right.set_yscale('log')
    right.set_title('Monte Carlo (plants)')
    right.set_ylabel('height error RMS [pm]')
    return fig


def main(argv: list[str] | None = None) -> int:
    """Run the study, write the CSV and the figure, print the summary."""
    ap = argparse.ArgumentParser(prog='python -m afm_ros.robustness', description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('params', nargs='?', help='parameters file (default: the shipped one)')
    ap.add_argument('--scenario', help='shipped scenario overlay')
    ap.add_argument('--controllers', default=','.join(CONTROLLERS),
                    help='comma-separated (default: %(default)s)')
    ap.add_argument('--samples', type=int, default=30, help='Monte Carlo plants')
    ap.add_argument('--seed', type=int, default=13)
    ap.add_argument('--error', type=float, default=0.2, help='relative error (0.2: +-20 %%)')
    ap.add_argument('--out', default='robustness', help='output folder')
    args = ap.parse_args(argv)
    names = [c.strip() for c in args.controllers.split(',') if c.strip()]
    try:
        # Before anything runs: a misspelled controller would fail only after the runs of
        # the ones before it (minutes).
        check_names(names)
        base = load_config(args.params, args.scenario).raw
    except ParameterError as exc:
        print(f'error: {exc}', file=sys.stderr)
        return 2
    rows = study(base, names, args.samples, args.seed, args.error)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    with open(out / 'robustness.csv', 'w', newline='') as fh:
        writer = csv.DictWriter(fh, fieldnames=COLUMNS)
        writer.writeheader()
        writer.writerows(rows)
    figure(rows).savefig(out / 'robustness.png', dpi=120)
    print(format_summary(summarize(rows)))
    print(f'wrote {out / "robustness.csv"} and {out / "robustness.png"}')
    return 0


if __name__ == '__main__':
    raise SystemExit(main())

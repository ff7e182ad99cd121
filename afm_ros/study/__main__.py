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
Run a batch study: ``afm_study STUDY.yaml`` (also ``python -m afm_ros.study``).

Usage::

    afm_study STUDY.yaml [--out DIR] [--workers N | --scheduler tcp://HOST:8786]
              [--fresh] [--no-figures] [--quiet]

Reads and validates the whole study first (nothing starts on an error, exit status 2),
runs what is not stored yet under ``DIR/<study name>/`` (default ``DIR``: ``studies``),
then writes the table, the summaries and the figures and prints one summary line. Exit
status 1 when a run failed, 130 when interrupted (finished runs are kept: run the same
command again to resume). ``--list`` prints the shipped studies.
"""
from __future__ import annotations

import argparse
from pathlib import Path
import sys
from typing import Sequence

from afm_ros.config import shipped_config_dirs
from afm_ros.params import ParameterError
from afm_ros.study.engine import code_fingerprint, run_study
from afm_ros.study.figures import write_figures
from afm_ros.study.results import summary_line, table_rows, write_results
from afm_ros.study.spec import load_study, StudyError


def shipped_studies_dir() -> Path | None:
    """Return the folder of the shipped studies (source tree, else share/afm_ros)."""
    return next((d for d in shipped_config_dirs('studies') if d.is_dir()), None)


def resolve_study_path(name: str) -> Path:
    """Return ``name`` as a path, or the shipped study of that name."""
    path = Path(name)
    folder = shipped_studies_dir()
    if not path.exists() and folder is not None and (folder / f'{name}.yaml').is_file():
        return folder / f'{name}.yaml'
    return path


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point; see the module docstring. Return the exit status."""
    parser = argparse.ArgumentParser(prog='afm_study', description='Run a batch study '
                                     '(sweeps, Monte Carlo) of embedded runs on Dask.')
    parser.add_argument('study', nargs='?', help='study file, or the name of a shipped one')
    parser.add_argument('--out', default='studies', help='results root (default: studies)')
    where = parser.add_mutually_exclusive_group()
    where.add_argument('--workers', type=int, help='LocalCluster workers (default: one '
                       'per core; 0: in this process, without Dask)')
    where.add_argument('--scheduler', help='address of a running Dask scheduler, '
                       'e.g. tcp://HOST:8786')
    parser.add_argument('--fresh', action='store_true', help='ignore finished runs')
    parser.add_argument('--no-figures', action='store_true', help='skip the figures')
    parser.add_argument('--quiet', action='store_true', help='no progress line')
    parser.add_argument('--list', action='store_true', help='list the shipped studies')
    args = parser.parse_args(argv)
    if args.list or not args.study:
        folder = shipped_studies_dir()
        names = sorted(p.stem for p in folder.glob('*.yaml')) if folder else []
        print('\n'.join(names) or 'no shipped studies found')
        return 0 if args.list else 2
    if args.workers is not None and args.workers < 0:
        parser.error('--workers must be >= 0')
    try:
        study = load_study(resolve_study_path(args.study))
    except (StudyError, ParameterError, FileNotFoundError) as exc:
        print(f'error: {exc}', file=sys.stderr)
        return 2
    out_dir = Path(args.out) / study.name
    print(f'study {study.name}: {len(study.runs)} runs ({len(study.controllers)} '
          f'controllers, {len(study.runs) // max(1, len(study.controllers) * study.samples)}'
          f' sweep points, {study.samples} samples, seed {study.seed}) -> {out_dir}',
          flush=True)
    try:
        outcome = run_study(study, out_dir, workers=args.workers, scheduler=args.scheduler,
                            fresh=args.fresh, progress=not args.quiet)
    except KeyboardInterrupt:
        print(f'\ninterrupted: finished runs are kept in {out_dir / "runs"}; run the same '
              f'command again to resume', file=sys.stderr)
        return 130
    if outcome.n_stale:
        print(f'warning: {outcome.n_stale} reused runs were computed by other afm_ros code '
              f'than this ({code_fingerprint()}; see the code column of the table); --fresh '
              f'runs them again', file=sys.stderr)
    total = write_results(study, outcome.rows, out_dir)
    if not args.no_figures:
        write_figures(study, table_rows(study, outcome.rows), out_dir)
    print(summary_line(study, total, outcome.n_run, outcome.n_reused, outcome.elapsed,
                       out_dir))
    return 1 if total['failed'] else 0


if __name__ == '__main__':
    sys.exit(main())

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
Throughput of the batch-study engine: the same study on 1 and 2 Dask workers.

Usage (from the repository root)::

    .venv/bin/python benchmarks/study_throughput.py [--samples 12] [--repeats 2]

The study: the default scenario (60 us, 60 control periods) for PID, SMC and LQR over
``--samples`` Monte Carlo plants (tip mass +-10 %), every run fresh. For each worker
count, interleaved ``--repeats`` times (1, 2, 1, 2, ...), it prints the steady-state
throughput (runs per second from the moment the warm workers are handed the runs to the
last result; cluster start and kernel loading excluded, printed apart) and the ratio 2/1
(target >= 1.8 on a quiet 2-core machine). Then the engine's own cost per run: the same
number of empty tasks on one worker (submit, schedule, ship the configuration and the
row, store it), next to the physics time (the lockstep loop) and the whole task (also
validation, controller set-up and metrics) of a real run.
"""
from __future__ import annotations

import argparse
from pathlib import Path
import statistics
import sys
import tempfile
import time

from afm_ros.study.engine import empty_run, execute_run, run_study
from afm_ros.study.spec import load_study

STUDY = """\
name: throughput
controllers: [pid, smc, lqr]
seed: 7
samples: {samples}
uncertainty:
  plant:
    cantilever.tip_mass: {{distribution: uniform, low: -0.1, high: 0.1}}
"""


def timed_study(study, out: Path, workers: int, task=execute_run) -> dict:
    """Run ``study`` fresh; return total and steady-state times and the rows."""
    marks: dict[str, float] = {}

    def ready(client) -> None:
        marks['ready'] = time.perf_counter()

    def result(run, row) -> None:
        marks['last'] = time.perf_counter()

    start = time.perf_counter()
    outcome = run_study(study, out, workers=workers, fresh=True, progress=False, task=task,
                        on_client=ready, on_result=result)
    assert outcome.n_failed == 0, 'a run failed'
    return {'total': time.perf_counter() - start, 'startup': marks['ready'] - start,
            'steady': marks['last'] - marks['ready'], 'rows': outcome.rows}


def main(argv: list[str] | None = None) -> int:
    """Entry point; see the module docstring."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--samples', type=int, default=12, help='plants (runs = 3 x this)')
    parser.add_argument('--repeats', type=int, default=2, help='interleaved repeats')
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / 'throughput.yaml'
        path.write_text(STUDY.format(samples=args.samples))
        study = load_study(path)
        n = len(study.runs)
        print(f'study: {n} runs (default scenario, pid/smc/lqr x {args.samples} plants)')
        rates: dict[int, list[float]] = {1: [], 2: []}
        rows = []
        for rep in range(args.repeats):
            for workers in (1, 2):
                got = timed_study(study, Path(tmp) / f'w{workers}r{rep}', workers)
                rates[workers].append(n / got['steady'])
                rows = got['rows']
                print(f'  repeat {rep} workers {workers}: {n / got["steady"]:.2f} runs/s '
                      f'steady ({got["steady"]:.2f} s), start-up + warm-up '
                      f'{got["startup"]:.2f} s, total {got["total"]:.2f} s', flush=True)
        best = {w: max(r) for w, r in rates.items()}
        ratios = [b / a for a, b in zip(rates[1], rates[2])]
        print(f'throughput 1 worker {statistics.median(rates[1]):.2f} runs/s, 2 workers '
              f'{statistics.median(rates[2]):.2f} runs/s (medians); ratio 2/1 per repeat '
              f'{", ".join(f"{r:.2f}" for r in ratios)}, of the best {best[2] / best[1]:.2f}'
              f' (target >= 1.8)')
        physics = statistics.mean(r['physics_time'] for r in rows)
        task = statistics.mean(r['wall_time'] for r in rows)
        empty = timed_study(study, Path(tmp) / 'empty', 1, task=empty_run)
        print(f'per run: engine overhead {1e3 * empty["steady"] / n:.2f} ms (an empty task, '
              f'1 worker, {n} tasks), physics {1e3 * physics:.1f} ms, whole task '
              f'{1e3 * task:.1f} ms (validation + controller set-up + run + metrics)')
    return 0


if __name__ == '__main__':
    sys.exit(main())

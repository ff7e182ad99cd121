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
Execution of a study: every run an independent Dask task, results stored as they arrive.

By default a ``LocalCluster`` of one single-threaded worker process per core is started
and stopped here; ``scheduler='tcp://HOST:8786'`` submits to a running cluster instead
(workers need afm_ros importable; a run's task carries its whole parameter mapping, so no
file has to be shared). ``workers=0`` runs in this process, without Dask (the reference
a cluster run must equal bit for bit).

Every worker loads the numba kernels once, when it starts (:class:`WarmUp`, a worker
plugin the scheduler also gives to replacement workers). A worker that dies has its runs
rescheduled on the others by the scheduler; a run that still cannot finish (the task lost
on too many workers, a lost connection) is a row with the error, kept for this table only
(the next invocation retries it). A run whose physics fails (an integration error, a
non-finite command, ...) is a row with the error too, stored like any finished run.

Finished runs are kept in ``<out>/runs/<key>.json`` (key: :func:`afm_ros.study.spec.
run_key`, the hash of the full configuration), written by the client as each result
arrives, atomically; a later invocation reuses them unless ``fresh``.
"""
from __future__ import annotations

import copy
from dataclasses import dataclass
import functools
import hashlib
import json
import logging
import math
import os
from pathlib import Path
import sys
import time
from typing import Any, Callable, Iterable, Mapping, TextIO, TYPE_CHECKING

from afm_ros.config import from_parameters
from afm_ros.embedded import run_embedded
from afm_ros.metrics import METRICS, summary_metrics
from afm_ros.model.plant import warm_up
from afm_ros.study.spec import Run, Study

if TYPE_CHECKING:  # dask is imported when a study runs on it
    from distributed import Client, Future, Worker
    from distributed.diagnostics.plugin import WorkerPlugin

#: Columns every run returns besides the metrics.
RUN_FIELDS = ('physics_time', 'wall_time', 'error', 'code')
#: Parts of the package that cannot change a run's result (ROS edge, output, this package).
_NOT_PHYSICS = ('study', 'nodes', 'report', 'bag', 'launcher.py', 'compare.py')


@functools.lru_cache(maxsize=1)
def code_fingerprint() -> str:
    """
    Return a hash of the afm_ros sources a run executes (model, control, embedded, ...).

    Stored with every row: the configuration hash keys a run, and this tells which code
    computed it (a run stored before an edit of the integrator is not today's result).
    """
    root = Path(__file__).resolve().parents[1]
    digest = hashlib.sha256()
    for path in sorted(root.rglob('*.py')):
        rel = path.relative_to(root)
        if rel.parts[0] not in _NOT_PHYSICS:
            digest.update(str(rel).encode() + b'\0' + path.read_bytes())
    return digest.hexdigest()[:12]


def execute_run(raw: Mapping[str, Any], controller: str) -> dict[str, Any]:
    """
    Run one configuration embedded and return its metrics row (the task a worker runs).

    Returns
    -------
    dict
        :data:`afm_ros.metrics.METRICS` keys, ``physics_time`` (the lockstep loop) and
        ``wall_time`` (validation, controller set-up, run and metrics) [s], ``error``
        (empty, or the exception's type and message; the metrics are then None).

    """
    start = time.perf_counter()
    physics = math.nan
    try:
        config = from_parameters(raw)
        ctrl = config.create_controller(controller)
        record = run_embedded(config, ctrl)
        physics = record.wall_time
        row: dict[str, Any] = dict(summary_metrics(record, config))
        row['error'] = ''
    except Exception as exc:  # noqa: BLE001 - any failure of the run is its result row
        row = failure_row(exc)
    row['physics_time'] = physics
    row['wall_time'] = time.perf_counter() - start
    row['code'] = code_fingerprint()
    return row


def empty_run(raw: Mapping[str, Any], controller: str) -> dict[str, Any]:
    """Return a metrics row of nothing: the task that measures the engine's own cost."""
    row = failure_row(None)
    row.update(physics_time=0.0, wall_time=0.0, error='', code='')
    return row


def failure_row(exc: BaseException | None) -> dict[str, Any]:
    """Return the row of a failed run: every metric None and the error message."""
    row: dict[str, Any] = {key: None for key, _ in METRICS}
    row.update(physics_time=math.nan, wall_time=math.nan,
               error='' if exc is None else f'{type(exc).__name__}: {exc}', code='')
    return row


def warm_up_worker(base: Mapping[str, Any], controllers: Iterable[str]) -> None:
    """Load every numba kernel: the plant's, then one period of each controller."""
    config = from_parameters(copy.deepcopy(dict(base)))
    warm_up(config.plant)
    for name in controllers:
        raw = copy.deepcopy(dict(base))
        raw['controller']['name'] = name
        raw['scenario'] = dict(raw['scenario'], segment_durations=[
            raw['scenario']['control_period']] * len(raw['scenario']['segment_durations']))
        execute_run(raw, name)  # a failure here is the run's business, not the warm-up's


def _worker_plugin(base: Mapping[str, Any], controllers: tuple[str, ...]) -> WorkerPlugin:
    from distributed.diagnostics.plugin import WorkerPlugin

    class WarmUp(WorkerPlugin):
        """Load the compiled kernels when a worker starts (also a replacement worker)."""

        idempotent = True

        def setup(self, worker: Worker) -> None:
            try:
                warm_up_worker(base, controllers)
            except Exception:  # noqa: BLE001 - each run then reports its own error row
                logging.getLogger(__name__).exception('afm_ros warm-up failed on %s',
                                                      worker.address)

    return WarmUp()


class RunStore:
    """The finished runs of a study: one JSON file per configuration hash."""

    def __init__(self, out_dir: str | Path) -> None:
        self.folder = Path(out_dir) / 'runs'
        self.folder.mkdir(parents=True, exist_ok=True)

    def get(self, key: str) -> dict[str, Any] | None:
        """Return the stored row of ``key``, or None."""
        path = self.folder / f'{key}.json'
        try:
            return json.loads(path.read_text())
        except (OSError, ValueError):
            return None  # absent, or cut short by a kill before the rename

    def put(self, key: str, row: Mapping[str, Any]) -> None:
        """Store ``row`` atomically (a reader sees the old file or the whole new one)."""
        tmp = self.folder / f'.{key}.{os.getpid()}.tmp'
        tmp.write_text(json.dumps(row, allow_nan=True))  # repr floats: exact round trip
        os.replace(tmp, self.folder / f'{key}.json')


@dataclass
class Outcome:
    """What :func:`run_study` did: a row per run (study order) and the counts."""

    rows: list[dict[str, Any]]
    n_reused: int
    n_stale: int         #: reused runs computed by other code (see code_fingerprint)
    n_run: int
    n_failed: int
    elapsed: float


class Progress:
    """A plain progress line: runs done of total, failed, ETA (a line per 10 % off a tty)."""

    def __init__(self, total: int, stream: TextIO | None = None) -> None:
        self.total, self.done, self.failed = total, 0, 0
        self.stream = stream or sys.stderr
        self.start = time.perf_counter()
        self.first: float | None = None  # the rate counts from the first result
        self.tty = bool(getattr(self.stream, 'isatty', lambda: False)())
        self._next = 0.0

    def update(self, failed: bool) -> None:
        """Count one finished run and redraw."""
        self.done += 1
        self.failed += int(failed)
        fraction = self.done / self.total
        if not self.tty and fraction < self._next and self.done < self.total:
            return
        self._next = fraction + 0.1
        now = time.perf_counter()
        elapsed = now - self.start
        if self.first is None:
            self.first = now
        rate = (self.done - 1) / (now - self.first) if now > self.first else 0.0
        eta = f'{(self.total - self.done) / rate:.0f} s' if rate > 0 else '?'
        text = (f'runs {self.done}/{self.total} ({100 * fraction:.0f} %), '
                f'{self.failed} failed, {elapsed:.0f} s, ETA {eta}')
        self.stream.write(('\r' + text + ' ' * 8) if self.tty else text + '\n')
        if self.tty and self.done == self.total:
            self.stream.write('\n')
        self.stream.flush()


def run_study(study: Study, out_dir: str | Path, workers: int | None = None,
              scheduler: str | None = None, fresh: bool = False, progress: bool = True,
              on_result: Callable[[Run, dict[str, Any]], None] | None = None,
              task: Callable[..., dict[str, Any]] = execute_run,
              on_client: Callable[[Client], None] | None = None) -> Outcome:
    """
    Run every run of ``study`` not stored yet and return every row, in study order.

    ``workers``: LocalCluster size (default: one per core; 0: in this process, no Dask);
    ``scheduler``: address of a running cluster (then ``workers`` is ignored); ``fresh``:
    run everything again; ``on_result(run, row)``: called as each result arrives;
    ``task``: what a worker calls with (raw, controller) (:func:`empty_run` to time the
    engine); ``on_client(client)``: called with the Dask client once the workers are
    warm (monitoring, tests). An interrupt (KeyboardInterrupt) stops the cluster and
    keeps what is stored.
    """
    start = time.perf_counter()
    store = RunStore(out_dir)
    results: dict[str, dict[str, Any]] = {}
    todo: dict[str, Run] = {}
    for run in study.runs:
        row = None if fresh else store.get(run.key)
        if row is not None:
            results[run.key] = row
        elif run.key not in todo:
            todo[run.key] = run  # identical configurations run once
    n_reused = len({r.key for r in study.runs} & set(results))
    bar = Progress(len(todo)) if progress and todo else None
    n_failed = 0

    def finished(run: Run, row: dict[str, Any], transient: bool = False) -> None:
        nonlocal n_failed
        if not transient:
            store.put(run.key, row)
        results[run.key] = row
        n_failed += bool(row['error'])
        if bar is not None:
            bar.update(bool(row['error']))
        if on_result is not None:
            on_result(run, row)

    if todo and (workers == 0 and scheduler is None):
        warm_up_worker(study.base, study.controllers)
        for run in todo.values():
            finished(run, task(run.raw, run.controller))
    elif todo:
        _run_on_dask(study, todo, workers, scheduler, task, finished, on_client)
    rows = [results[run.key] for run in study.runs]
    here = code_fingerprint()
    reused = {r.key for r in study.runs if r.key not in todo}
    n_stale = sum(results[key].get('code') not in ('', here) for key in reused)
    return Outcome(rows=rows, n_reused=n_reused, n_stale=n_stale, n_run=len(todo),
                   n_failed=n_failed, elapsed=time.perf_counter() - start)


def _run_on_dask(study: Study, todo: Mapping[str, Run], workers: int | None,
                 scheduler: str | None, task: Callable[..., dict[str, Any]],
                 finished: Callable[..., None], on_client: Callable[[Client], None] | None
                 ) -> None:
    from distributed import as_completed, Client, LocalCluster

    cluster = None
    if scheduler is None:
        cluster = LocalCluster(n_workers=workers or os.cpu_count() or 1, threads_per_worker=1,
                               processes=True, dashboard_address=None)
    client = Client(scheduler or cluster)
    futures: dict[Future[dict[str, Any]], Run] = {}
    try:
        client.register_plugin(_worker_plugin(study.base, study.controllers),
                               name='afm-ros-warm-up')
        if on_client is not None:
            on_client(client)
        for key, run in todo.items():
            # Earlier runs first (priority), so an interrupted study leaves a prefix done.
            fut = client.submit(task, dict(run.raw), run.controller, key=f'afm-run-{key}',
                                pure=False, priority=-run.index)
            futures[fut] = run
        for fut in as_completed(list(futures)):
            run = futures[fut]
            try:
                finished(run, fut.result())
            except Exception as exc:  # noqa: BLE001 - lost worker, lost connection
                finished(run, failure_row(exc), transient=True)
    finally:
        client.cancel(list(futures), force=True)
        client.close()
        if cluster is not None:
            cluster.close()

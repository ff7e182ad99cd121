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
A finished workcell run read back from its bag: summary, report, and the checks (pure).

What the launcher prints after the nodes stopped: the metrics and report of the recorded
run, whether the bag holds every message the plant published, and, for ``--from-bag`` and
``--replay``, whether the new run equals its source. Bags are decoded without rclpy
(:mod:`afm_ros.bag.decode`); each check prints ``error: ...`` to stderr and returns 1
when it fails, 0 otherwise.
"""
from __future__ import annotations

import functools
from pathlib import Path
import sys
import tempfile
from typing import Any, Callable

import numpy as np

from afm_ros.bag import BagError
from afm_ros.bag.decode import decode
from afm_ros.bag.names import bag_namespace, contract_name
from afm_ros.bag.reader import message_counts, read_config
from afm_ros.bag.record import load_run, record_from_bag, stored_config
from afm_ros.messages import stamp_ns
from afm_ros.metrics import METRICS, summary_metrics
from afm_ros.statuslines import status_lines


def _bag_errors_fail(check: Callable[..., int]) -> Callable[..., int]:
    """Turn a BagError of ``check`` into ``error: ...`` and 1 (the run is over: no traceback)."""
    @functools.wraps(check)
    def wrapper(*args: Any) -> int:
        try:
            return check(*args)
        except BagError as exc:
            print(f'error: {exc}', file=sys.stderr)
            return 1
    return wrapper


@_bag_errors_fail
def compare_commands(original: Path, new: Path) -> int:
    """Check one command per replayed tick; report whether they equal the recorded ones."""
    def forces(bag: Path) -> dict[int, float]:
        return {stamp_ns(m.header.stamp): m.wrench.force.z
                for _, m, _ in decode(bag, ('/piezo_force',))}

    ticks = [stamp_ns(m.header.stamp) for _, m, _ in decode(original, ('/tip_state',))]
    replayed = forces(new)
    missing = sorted(set(ticks) - set(replayed))
    if missing:
        print(f'error: the controller answered {len(replayed)} of {len(ticks)} replayed '
              f'ticks; first missing t={missing[0]} ns', file=sys.stderr)
        return 1
    recorded = forces(original)
    same = stored_config(read_config(original)).controller.name == \
        stored_config(read_config(new)).controller.name
    common = sorted(set(recorded) & set(replayed))
    diff = max((abs(recorded[t] - replayed[t]) for t in common), default=0.0)
    print(f'replay: {len(replayed)} commands for {len(ticks)} ticks; max |u - u_recorded| = '
          f'{diff:.3e} N' + (' (same controller: commands identical)' if same and diff == 0
                             else ''))
    if same and diff != 0.0:
        print('error: the recorded controller, replayed on its own inputs, commanded '
              'differently', file=sys.stderr)
        return 1
    return 0


@_bag_errors_fail
def check_recorded(bag: Path, plant_log: Path) -> int:
    """
    Check that the bag holds every message the plant published; 1 (and why) if not.

    A reliable writer keeps only its KEEP_LAST history (``afm_ros.topics.QOS``) for a
    reader that lags: a recorder starved of CPU for longer than that many ticks loses
    samples without any node failing.
    """
    lines = status_lines(plant_log.read_text(), 'published ', 'plant_node')
    if not lines:
        print(f'error: {plant_log} has no published counts to check the bag against',
              file=sys.stderr)
        return 1
    published = {k: int(v) for k, v in (item.split('=') for item in lines[-1].split()[1:])}
    # By contract name, as the plant counts them: a namespaced bag holds /cell1/tip_state.
    ns = bag_namespace(bag)
    # The summary's counts: the full checksum pass of bag_info took 5.2 s on a 100 nm push's
    # bag (930 209 messages); the summary before this check reads, and checks, every chunk.
    recorded = {contract_name(name, ns): n for name, n in message_counts(bag).items()}
    short = {name: (recorded.get(name, 0), n) for name, n in published.items()
             if recorded.get(name, 0) < n}
    if short:
        detail = ', '.join(f'{name} {have} of {n}' for name, (have, n) in sorted(short.items()))
        print(f'error: the bag lacks messages the plant published: {detail} (the recorder '
              f'fell behind the history the publishers keep: afm_ros.topics.QOS)',
              file=sys.stderr)
        return 1
    return 0


@_bag_errors_fail
def compare_runs(original: Path, new: Path) -> int:
    """Compare the per-tick states of two bags; 0 when identical."""
    a = np.asarray(record_from_bag(original)[0].state)
    b = np.asarray(record_from_bag(new)[0].state)
    if a.shape != b.shape:
        print(f'error: re-simulation has {len(b)} ticks, {original} has {len(a)}',
              file=sys.stderr)
        return 1
    diff = float(np.abs(a - b).max()) if a.size else 0.0
    if diff != 0.0:
        print(f'error: re-simulation differs from {original}: max |dx| = {diff:.3e}',
              file=sys.stderr)
        return 1
    print(f're-simulation matches {original}: {len(a)} ticks, states identical')
    return 0


#: Display units for the summary: SI unit -> (scale, shown unit).
HUMAN_UNITS = {'m': (1e12, 'pm'), 'N': (1e9, 'nN'), 'N/ms': (1e9, 'nN/ms'), 's': (1e6, 'us')}


def human(value: Any, unit: str) -> str:
    """Format a metric in the units people read AFM results in (pm, nN, us)."""
    if isinstance(value, bool) or not isinstance(value, float):
        return str(value)
    scale, shown = HUMAN_UNITS.get(unit, (1.0, unit if unit != '1' else ''))
    if unit == 'm' and abs(value) >= 1e-10:
        scale, shown = 1e9, 'nm'
    return f'{value * scale:.4g} {shown}'.rstrip()


def print_summary(bag: Path | None, log_dir: Path, wall: float, run_wall: float,
                  metrics: bool = True, report: bool = True, complete: bool = True) -> None:
    """
    Print the run's wall times and files, then (``metrics``) its metrics and report.

    ``complete`` False (the run stopped early): the metrics cover only the periods that
    ran, say so, and ``success`` is False whatever they show.
    """
    print(f'wall time: {wall:.2f} s (nodes running {run_wall:.2f} s)')
    print(f'logs: {log_dir}')
    if bag is None or not bag.exists():
        return
    print(f'bag: {bag}')
    if not metrics:
        return
    # A long run's record, read back from the bag, spools its blocks to a temporary
    # folder: a run of 1e6 periods is summarized and reported in bounded memory.
    with tempfile.TemporaryDirectory(prefix='afm_summary_') as spool:
        _summarize(bag, Path(spool), report, complete)


def _summarize(bag: Path, spool: Path, report: bool, complete: bool = True) -> None:
    try:
        # A strided bag (workcell.stream_stride > 1) too: the reader computes the
        # outputs of the ticks between the /interaction samples (afm_ros.bag.record).
        record, config = load_run(bag, spool_dir=spool)
        values = summary_metrics(record, config)
    except Exception as exc:  # the run is over; a summary failure must not hide the bag
        print(f'summary unavailable: {exc}')
        return
    if not complete:
        ran = max(len(record.t) - 1, 0)
        print(f'  partial run: metrics of the {ran} of {config.scenario.n_ticks} periods '
              f'recorded; success False (the run did not complete)')
        values['success'] = False
    for key, unit in METRICS:
        print(f'  {key:24s} {human(values[key], unit)}')
    if not report:
        return
    try:
        # Here, not at the top: the report loads matplotlib, which most runs never need.
        from afm_ros.report import write_report
        from afm_ros.report.cli import default_out_dir
        out = default_out_dir(bag)
        written = write_report(record, config, out)
    except Exception as exc:  # as above: the bag is the run's result, the report a view
        print(f'report unavailable: {exc}')
        return
    for warning in written.warnings:
        print(f'warning: {warning}')
    print(f'report: {out} (figures and metrics.json)')

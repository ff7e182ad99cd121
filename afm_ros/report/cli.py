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
``afm_report BAG [--out DIR]``: the paper's figures and metrics from a recorded run.

Writes the PNG figures of :data:`afm_ros.report.figures.FILES` and ``metrics.json`` into
``DIR`` (default ``<bag>.report/`` next to the bag) and prints where. Errors print
``error: ...`` to stderr and exit with status 1 (2 for bad usage), never a traceback; the
bag is only read.

This module is pure: the bag is decoded in plain Python (:func:`afm_ros.bag.record.load_run`,
the default loader); ``python -m afm_ros.report.cli BAG`` runs it from a source tree.
"""
from __future__ import annotations

import argparse
from pathlib import Path
import sys
from typing import Any, Callable, TYPE_CHECKING

from afm_ros.bag import BagError
from afm_ros.bag.record import load_run
from afm_ros.model.plant import IntegrationError
from afm_ros.params import ParameterError
from afm_ros.report import write_report
from afm_ros.runrecord import RunRecord

if TYPE_CHECKING:  # annotations only
    from afm_ros.config import WorkcellConfig

#: ``load(bag) -> (RunRecord, WorkcellConfig)``
Loader = Callable[[Path], 'tuple[RunRecord, WorkcellConfig]']


def default_out_dir(bag: Path) -> Path:
    """Return ``<bag>.report`` beside the bag folder (or bare ``.mcap`` file)."""
    bag = Path(bag)
    if bag.is_file() and (bag.parent / 'metadata.yaml').is_file():
        bag = bag.parent  # a file of a rosbag2 folder: write beside the folder, not in it
    return bag.parent / f'{bag.name}.report'


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    """Parse the command line (``argv`` without the program name)."""
    parser = argparse.ArgumentParser(
        prog='afm_report', description="Write the paper's Figs. 7-9, a stick-slip detail and "
        'metrics.json for a bag recorded by the workcell launcher.')
    parser.add_argument('bag', type=Path, help='bag folder (or its .mcap file)')
    parser.add_argument('--out', type=Path, default=None,
                        help='output folder (default: <bag>.report next to the bag)')
    return parser.parse_args(argv)


def _fmt(value: Any, scale: float, unit: str, digits: int = 3) -> str:
    if value is None or value != value:
        return 'n/a'
    return f'{value * scale:.{digits}g} {unit}'


def main(argv: list[str] | None = None, load: Loader = load_run) -> int:
    """Run the report command (``argv`` without the program name); return the exit status."""
    opts = parse_args(sys.argv[1:] if argv is None else argv)
    bag = opts.bag
    if not bag.exists():
        print(f'error: bag not found: {bag}', file=sys.stderr)
        return 1
    out = opts.out if opts.out is not None else default_out_dir(bag)
    try:
        if out.resolve() == bag.resolve() or bag.resolve() in out.resolve().parents:
            raise ValueError(f'--out {out} is inside the bag; choose another folder')
        record, config = load(bag)
        if len(record.t) < 2:
            raise ValueError(f'{bag}: fewer than two ticks recorded; nothing to report')
        report = write_report(record, config, out)
    except (BagError, ParameterError, IntegrationError, ValueError, OSError) as exc:
        print(f'error: {exc}', file=sys.stderr)
        return 1
    for warning in report.warnings:
        print(f'warning: {warning}', file=sys.stderr)
    s, m = report.stick_slip, report.summary
    print(f'report: {out}')
    for path in report.files:
        print(f'  {path.name}')
    print(f'  slips: {s["slip_count"]} ({_fmt(s["slips_per_nm"], 1, "per nm")}), mean size '
          f'{_fmt(s["mean_slip_size"], 1e10, "Å")}, stuck {_fmt(s["stuck_fraction"], 100, "%")}')
    print(f'  separation: {_fmt(s["motion_onset_separation"], 1e10, "Å")} at first motion, '
          f'mean in contact {_fmt(s["mean_separation_contact"], 1e10, "Å")}; '
          f'mean velocity ratio {_fmt(m["mean_velocity_ratio"], 1, "")}')
    return 0


if __name__ == '__main__':
    sys.exit(main())

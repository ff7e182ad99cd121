"""
``afm_report``: the report command's ROS edge (it decodes the bag with rclpy).

Everything else is pure, in :mod:`afm_ros.report.cli`; usage: ``afm_report BAG [--out DIR]``
or ``python -m afm_ros.nodes.report_cli BAG``.
"""
from __future__ import annotations

from pathlib import Path
import sys
import tempfile
from typing import Any

from afm_ros.bag.reader import read_config
from afm_ros.nodes.bagrecord import is_long_bag, record_from_bag, stored_config
from afm_ros.report import cli

#: Spool folders of the records loaded in this process, removed at exit.
_SPOOLS: list[tempfile.TemporaryDirectory] = []


def load(bag: Path) -> tuple[Any, Any]:
    """
    Return (RunRecord, WorkcellConfig) of the bag recorded by the launcher.

    A long run's record spools its blocks to a temporary folder that lives until the
    process exits, so a bag of 1e6 periods is read in bounded memory.
    """
    config = stored_config(read_config(bag))
    spool = None
    if is_long_bag(bag, config):
        _SPOOLS.append(tempfile.TemporaryDirectory(prefix='afm_report_'))
        spool = _SPOOLS[-1].name
    record, _ = record_from_bag(bag, spool_dir=spool)
    return record, config


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``afm_report``."""
    return cli.main(sys.argv[1:] if argv is None else argv, load)


if __name__ == '__main__':
    sys.exit(main())

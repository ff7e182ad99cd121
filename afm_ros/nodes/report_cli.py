"""
``afm_report``: the report command's ROS edge (it decodes the bag with rclpy).

Everything else is pure, in :mod:`afm_ros.report.cli`; usage: ``afm_report BAG [--out DIR]``
or ``python -m afm_ros.nodes.report_cli BAG``.
"""
from __future__ import annotations

from pathlib import Path
import sys
from typing import Any

from afm_ros.nodes.bagrecord import record_from_bag, stored_config
from afm_ros.report import cli


def load(bag: Path) -> tuple[Any, Any]:
    """Return (RunRecord, WorkcellConfig) of the bag recorded by the launcher."""
    record, stored = record_from_bag(bag)
    return record, stored_config(stored)


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``afm_report``."""
    return cli.main(sys.argv[1:] if argv is None else argv, load)


if __name__ == '__main__':
    sys.exit(main())

"""
ament_copyright, as ``colcon test`` runs it on a ROS 2 install (skipped without ament_lint).

It wants a copyright notice and a license header in every source file.
"""

from pathlib import Path

import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]
TARGETS = ('afm_ros', 'test', 'benchmarks', 'setup.py')


@pytest.mark.copyright
@pytest.mark.linter
def test_copyright():
    ament_copyright = pytest.importorskip('ament_copyright.main',
                                          reason='needs ament_copyright (ROS 2)')
    targets = [str(REPO_ROOT / name) for name in TARGETS if (REPO_ROOT / name).exists()]
    rc = ament_copyright.main(argv=targets)
    assert rc == 0, 'Found errors'

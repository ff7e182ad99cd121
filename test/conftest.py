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
Suite-wide setup: import ``afm_ros`` from this checkout, find the ROS packages.

ROS tests use the helpers in ``rosutil`` (``ros_test_env``, ``running``, ``executable``),
also available here as the ``ros_env`` fixture.
"""

import os
from pathlib import Path
import sys

import pytest

TEST_DIR = Path(__file__).resolve().parent
for _path in (TEST_DIR.parent, TEST_DIR):
    if str(_path) not in sys.path:
        sys.path.insert(0, str(_path))

import rosutil  # noqa: E402  (needs the sys.path entries above)

# ament_index_python (and so rclpy's message lookups) reads AMENT_PREFIX_PATH; the wheels'
# packages are registered in the venv prefix and this package in install/afm_ros. A plain
# `pytest` in a shell that never sourced scripts/env.sh still finds both.
os.environ['AMENT_PREFIX_PATH'] = rosutil.ament_prefix_path(os.environ.get('AMENT_PREFIX_PATH'))


@pytest.fixture
def ros_env():
    """Return :func:`rosutil.ros_test_env`: call it with the test's own ROS domain id."""
    return rosutil.ros_test_env


@pytest.fixture(scope='session')
def shipped_reference():
    """
    Return (config, arrays) of the in-process run of ``config/default.yaml``.

    The independent reference the ROS views are checked against, tick by tick: ``state``,
    ``stage``, ``outputs``, ``force`` and ``set_height`` as numpy arrays, one row per tick.
    """
    import numpy as np

    from afm_ros.config import load_config
    from afm_ros.embedded import run_embedded
    config = load_config(rosutil.REPO_ROOT / 'config' / 'default.yaml')
    rec = run_embedded(config)
    return config, {
        'state': np.asarray(rec.state), 'stage': np.asarray(rec.stage_position),
        'outputs': np.asarray(rec.outputs), 'force': np.asarray(rec.force),
        'set_height': np.asarray(rec.set_height)}

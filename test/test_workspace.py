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
The package builds and tests in an ordinary colcon workspace.

A ROS user clones afm_ros into ``ws/src/afm_ros`` and runs ``colcon build`` and
``colcon test`` from ``ws``: the install lands in ``ws/install/afm_ros``, not in the
checkout, and the tests must find it there (through the ament index,
``test/rosutil.py``). This test makes such a workspace from this checkout's tracked files,
with the ROS 2 wheels of this environment standing in for ``/opt/ros/<distro>``, builds
it, and runs a ROS test and the install checks through ``colcon test``.
"""

import os
from pathlib import Path
import shutil
import subprocess
import sys
import xml.etree.ElementTree as ET

import pytest
from rosutil import REPO_ROOT, run_domain

pytestmark = [pytest.mark.ros, pytest.mark.slow]

COLCON = Path(sys.prefix) / 'bin' / 'colcon'
#: What the workspace's ``colcon test`` runs: the install checks and one real node.
TESTS = ['test/test_install.py', 'test/test_trajectory_node.py']


def _tracked_files() -> list[str]:
    result = subprocess.run(['git', 'ls-files', '-z'], cwd=REPO_ROOT, capture_output=True,
                            check=False)
    if result.returncode != 0:
        pytest.skip('not a git checkout: cannot list the package files')
    return [name for name in result.stdout.decode().split('\0') if name]


def _workspace_env(ws: Path) -> dict[str, str]:
    """Return a shell of a ROS user: the distro's prefix only, nothing of this checkout."""
    env = {key: value for key, value in os.environ.items()
           if not key.startswith(('AMENT_', 'COLCON_', 'AFM_ROS_', 'PYTHONPATH'))}
    env['PATH'] = os.pathsep.join([str(Path(sys.prefix) / 'bin'), env.get('PATH', '')])
    env['AMENT_PREFIX_PATH'] = sys.prefix
    env['RMW_IMPLEMENTATION'] = 'rmw_fastrtps_cpp'
    env['ROS_DOMAIN_ID'] = str(run_domain(90))
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    env['HOME'] = str(ws)  # colcon and rcl write nothing into the caller's home
    return env


def test_colcon_build_and_test_in_an_ordinary_workspace(tmp_path):
    if not os.access(COLCON, os.X_OK):
        pytest.skip(f'{COLCON} is missing (colcon-common-extensions not installed)')
    source = tmp_path / 'ws' / 'src' / 'afm_ros'
    for name in _tracked_files():
        target = source / name
        target.parent.mkdir(parents=True, exist_ok=True)
        shutil.copy2(REPO_ROOT / name, target)
    ws = tmp_path / 'ws'
    env = _workspace_env(ws)
    build = subprocess.run([str(COLCON), 'build', '--symlink-install'], cwd=ws, env=env,
                           capture_output=True, text=True, timeout=600, check=False)
    assert build.returncode == 0, build.stdout + build.stderr
    install = ws / 'install' / 'afm_ros'
    assert (install / 'lib' / 'afm_ros' / 'plant_node').is_file()
    # What `source install/setup.bash` gives colcon test: the install on the ament path.
    test_env = dict(env, AMENT_PREFIX_PATH=os.pathsep.join([str(install), sys.prefix]))
    test = subprocess.run(
        [str(COLCON), 'test', '--packages-select', 'afm_ros', '--event-handlers',
         'console_direct+', '--pytest-args', *TESTS],
        cwd=ws, env=test_env, capture_output=True, text=True, timeout=900, check=False)
    result = subprocess.run([str(COLCON), 'test-result', '--all', '--verbose'], cwd=ws,
                            env=test_env, capture_output=True, text=True, timeout=60,
                            check=False)
    report = test.stdout[-4000:] + test.stderr[-2000:] + result.stdout
    assert test.returncode == 0, report
    assert result.returncode == 0, report
    junit = ET.parse(ws / 'build' / 'afm_ros' / 'pytest.xml').getroot()
    suite = junit if junit.tag == 'testsuite' else junit.find('testsuite')
    keys = ('tests', 'failures', 'errors', 'skipped')
    counts = {key: int(suite.get(key, '0')) for key in keys}
    assert counts['failures'] == counts['errors'] == 0, (counts, report)
    # The install checks and the node test ran (only the two env.sh checks may skip).
    assert counts['tests'] - counts['skipped'] >= 20, (counts, report)
    # And against the workspace's install, not this checkout's.
    probe = subprocess.run(
        [sys.executable, '-c', 'import rosutil; print(rosutil.INSTALL_PREFIX)'],
        cwd=source / 'test', env=test_env, capture_output=True, text=True, timeout=60,
        check=False)
    assert Path(probe.stdout.strip()) == install.resolve(), probe.stdout + probe.stderr

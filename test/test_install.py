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
The colcon install is where ROS 2 tools look for it.

``ros2 run afm_ros <name>`` finds ``<prefix>/lib/afm_ros/<name>`` through the ament index
(``share/ament_index/resource_index/packages/afm_ros``); parameter files are installed
under ``share/afm_ros/config``. scripts/setup.sh builds this install (colcon build
--symlink-install into install/).
"""

import ast
import os
from pathlib import Path
import subprocess
import sys

import pytest
from rosutil import EXECUTABLE_DIR, INSTALL_PREFIX, REPO_ROOT

SHARE = INSTALL_PREFIX / 'share' / 'afm_ros'
HINT = 'run `bash scripts/setup.sh` (or `colcon build` in your workspace) to build the install'


def declared_executables() -> dict[str, str]:
    """Return setup.py's EXECUTABLES (name -> 'module:function'), read without running it."""
    tree = ast.parse((REPO_ROOT / 'setup.py').read_text(encoding='utf-8'))
    for node in tree.body:
        if isinstance(node, ast.Assign) and any(
                isinstance(target, ast.Name) and target.id == 'EXECUTABLES'
                for target in node.targets):
            return ast.literal_eval(node.value)
    raise AssertionError('setup.py defines no EXECUTABLES dict')


#: The quick start (scripts/setup.sh: .venv and install/ in the checkout); otherwise an
#: ordinary colcon workspace, whose install rosutil found through AMENT_PREFIX_PATH.
QUICK_START = (REPO_ROOT / '.venv').is_dir()
quick_start_only = pytest.mark.skipif(
    not QUICK_START, reason='checks scripts/env.sh of the quick start (no .venv here)')


@pytest.fixture(scope='module', autouse=True)
def _built():
    if not (INSTALL_PREFIX.parent / 'setup.bash').is_file():
        pytest.fail(f'{INSTALL_PREFIX.parent} holds no colcon install; {HINT}')


def test_setup_declares_the_workcell_executables():
    names = set(declared_executables())
    assert {'plant_node', 'controller_node', 'trajectory_node', 'workcell'} <= names


@pytest.mark.parametrize('name', sorted(declared_executables()))
def test_executable_installed_where_ros2_run_looks(name):
    path = EXECUTABLE_DIR / name
    assert path.is_file(), f'{path} is missing; {HINT}'
    assert os.access(path, os.X_OK), f'{path} is not executable'
    # Its #! interpreter must exist, or the script cannot start at all.
    shebang = path.read_text(encoding='utf-8').splitlines()[0]
    assert shebang.startswith('#!'), f'{path} has no #! line'
    interpreter = shebang[2:].split()[0]
    assert os.access(interpreter, os.X_OK), f'{path} runs {interpreter}, which does not exist'


def test_package_manifest_and_index_marker_installed():
    assert (SHARE / 'package.xml').is_file()
    marker = INSTALL_PREFIX / 'share' / 'ament_index' / 'resource_index' / 'packages' / 'afm_ros'
    assert marker.is_file(), f'{marker} is missing: ament (and ros2 run) cannot find afm_ros'


def test_config_files_installed():
    shipped = sorted(path.name for path in (REPO_ROOT / 'config').glob('*.yaml'))
    assert shipped, 'config/ ships no *.yaml parameter file'
    installed = sorted(path.name for path in (SHARE / 'config').glob('*.yaml'))
    assert installed == shipped, f'share/afm_ros/config holds {installed}; {HINT}'
    for name in installed:
        assert (SHARE / 'config' / name).read_bytes() == \
            (REPO_ROOT / 'config' / name).read_bytes(), f'installed {name} is stale; {HINT}'


@quick_start_only
def test_ament_index_resolves_the_install():
    # What `ros2 run afm_ros <name>` does: the package prefix from the ament index, then
    # lib/afm_ros. Run in a child so AMENT_PREFIX_PATH is exactly what env.sh sets.
    script = (
        'from ament_index_python.packages import get_package_prefix\n'
        'from ament_index_python.packages import get_package_share_directory\n'
        'print(get_package_prefix("afm_ros"))\n'
        'print(get_package_share_directory("std_msgs"))\n')
    result = subprocess.run(
        ['bash', '-c', f'source scripts/env.sh && exec "{sys.executable}" -c \'{script}\''],
        cwd=REPO_ROOT, capture_output=True, text=True, timeout=60,
        env={'PATH': os.environ.get('PATH', '/usr/bin:/bin'), 'HOME': str(Path.home())})
    assert result.returncode == 0, result.stderr
    prefix, std_msgs_share = result.stdout.split()
    assert Path(prefix) == INSTALL_PREFIX
    assert Path(std_msgs_share).is_relative_to(REPO_ROOT / '.venv') or \
        Path(std_msgs_share).is_relative_to(Path(sys.prefix))


@quick_start_only
def test_env_sh_gives_a_working_rclpy_without_a_ros_install():
    # A shell with nothing ROS in it (no /opt/ros sourced): env.sh alone must be enough.
    script = ('import os, rclpy, std_msgs.msg, afm_ros, tf2_msgs.msg\n'
              'print(os.environ["RMW_IMPLEMENTATION"])\n'
              'print(os.path.dirname(afm_ros.__file__))\n'
              'print(os.path.dirname(tf2_msgs.__file__))\n')
    result = subprocess.run(
        ['bash', '-c', f'set -u; source scripts/env.sh; source scripts/env.sh; '
                       f'echo "$AMENT_PREFIX_PATH"; exec python -c \'{script}\''],
        cwd=REPO_ROOT, capture_output=True, text=True, timeout=60,
        env={'PATH': '/usr/bin:/bin', 'HOME': str(Path.home())})
    assert result.returncode == 0, result.stderr
    ament_prefix_path, rmw, package_dir, tf2_dir = result.stdout.split()
    # Sourced twice, still each prefix once; setup.sh's tf2_msgs (the wheels lack it).
    tf2_prefix = REPO_ROOT / '.venv' / 'opt' / 'tf2_msgs'
    assert ament_prefix_path.split(':') == [str(INSTALL_PREFIX), str(tf2_prefix),
                                            str(REPO_ROOT / '.venv')]
    assert rmw == 'rmw_fastrtps_cpp'
    assert Path(package_dir) == REPO_ROOT / 'afm_ros'
    assert Path(tf2_dir) == tf2_prefix / 'tf2_msgs'


@pytest.mark.parametrize('name', ['plant_node', 'trajectory_node', 'controller_node',
                                  'recorder_node', 'player_node', 'viz_node', 'live_node',
                                  'workcell_composed'])
def test_without_an_install_the_launcher_runs_the_entry_points_module(name, monkeypatch):
    """``python -m afm_ros.launcher`` in a bare checkout: the node's module, setup.py's."""
    from afm_ros import launcher
    monkeypatch.setattr(sys, 'argv', [str(REPO_ROOT / 'afm_ros' / 'launcher.py')])
    monkeypatch.setattr(sys, 'prefix', str(REPO_ROOT / 'no-such-prefix'))
    command = launcher.executable(name)
    assert command[:2] == [sys.executable, '-m']
    module = declared_executables()[name].split(':')[0]
    assert command[2] == module
    source = (REPO_ROOT / (module.replace('.', '/') + '.py')).read_text(encoding='utf-8')
    assert "if __name__ == '__main__':" in source, f'{module} does not run with -m'

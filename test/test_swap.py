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
Swapping controllers.

A controller executable joining a waiting graph, and a controller that is not part of
afm_ros, written against the documented topic contract alone.
"""
from pathlib import Path
import subprocess
import sys
import time

import pytest
from rosutil import executable, REPO_ROOT, ros_test_env, run_plant_against, running

pytestmark = [pytest.mark.ros, pytest.mark.timeout(300)]
PARAMS = ['--ros-args', '--params-file', str(REPO_ROOT / 'config' / 'default.yaml')]


def _run_graph(tmp_path: Path, domain: int, controller_cmd: list[str], delay: float) -> str:
    """Start plant + trajectory, then (after ``delay``) the controller; return plant log."""
    env = ros_test_env(domain)
    plant_log = open(tmp_path / 'plant.log', 'w+')
    with running([str(executable('trajectory_node'))] + PARAMS, env,
                 stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL), \
            running([str(executable('plant_node'))] + PARAMS, env, stdout=plant_log,
                    stderr=subprocess.STDOUT) as plant:
        time.sleep(delay)  # the plant is up and waiting for a controller
        assert plant.poll() is None, 'the plant must wait for a controller'
        with running(controller_cmd, env, stdout=subprocess.DEVNULL,
                     stderr=subprocess.DEVNULL):
            rc = plant.wait(timeout=200)
    plant_log.seek(0)
    text = plant_log.read()
    assert rc == 0, text
    return text


def test_controller_executable_joins_a_waiting_plant(tmp_path):
    text = _run_graph(tmp_path, 71, [str(executable('lqr_controller'))] + PARAMS, 3.0)
    assert 'scenario complete' in text
    assert 'completed 60 of 60 periods' in text


def test_external_controller_from_the_contract_alone(tmp_path):
    script = Path(__file__).parent / 'fixtures' / 'external_controller.py'
    assert 'afm_ros' not in script.read_text().split('"""')[2]  # no afm_ros import
    text = _run_graph(tmp_path, 72, [sys.executable, str(script)], 1.0)
    assert 'scenario complete' in text
    assert 'completed 60 of 60 periods' in text


def test_readme_recipe_with_rclpy_default_qos_connects(tmp_path):
    """
    The README's outside controller with rclpy's default QoS (reliable, volatile) runs.

    ``create_publisher(WrenchStamped, '/piezo_force', 10)`` and subscriptions alike:
    before, the plant's transient-local reader never matched a volatile writer.
    """
    source = (Path(__file__).parent / 'fixtures' / 'external_controller.py').read_text()
    contract = ('    qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE,\n'
                '                     durability=DurabilityPolicy.TRANSIENT_LOCAL)\n')
    assert contract in source
    script = tmp_path / 'default_qos_controller.py'
    script.write_text(source.replace(contract, '    qos = 10  # rclpy default\n'))
    text = _run_graph(tmp_path, 97, [sys.executable, str(script)], 1.0)
    assert 'peers matched: controller /external_controller' in text
    assert 'completed 60 of 60 periods' in text


def test_nan_command_stops_the_plant_with_a_clear_error(tmp_path):
    script = Path(__file__).parent / 'fixtures' / 'nan_controller.py'
    rc, text = run_plant_against([sys.executable, str(script)], ros_test_env(73), PARAMS,
                                 tmp_path / 'plant.log')
    assert rc == 4, text
    assert '/piezo_force at t=0 ns carries a non-finite value nan' in text
    assert 'Traceback' not in text

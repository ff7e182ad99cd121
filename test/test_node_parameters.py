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

"""The shipped YAML reaches the nodes: every value, read back over the parameter services."""
import contextlib
import subprocess

import pytest
from rcl_interfaces.srv import GetParameters
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import parameter_value_to_python
from rosutil import executable, REPO_ROOT, ros_test_env, run_domain, running

from afm_ros.config import read_parameters_file
from afm_ros.params import flatten

pytestmark = [pytest.mark.ros, pytest.mark.timeout(180)]
DOMAIN = 75
SHIPPED = REPO_ROOT / 'config' / 'default.yaml'


def _get(node: Node, executor, target: str, names: list[str]) -> dict:
    client = node.create_client(GetParameters, f'/{target}/get_parameters')
    assert client.wait_for_service(timeout_sec=60.0), f'{target} offers no parameters'
    future = client.call_async(GetParameters.Request(names=names))
    executor.spin_until_future_complete(future, timeout_sec=30.0)
    assert future.done(), f'{target} did not answer'
    return {n: parameter_value_to_python(v) for n, v in zip(names, future.result().values)}


def test_every_shipped_value_reaches_every_node(monkeypatch):
    env = ros_test_env(DOMAIN)
    monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    expected = flatten(read_parameters_file(SHIPPED))
    names = sorted(expected)
    args = ['--ros-args', '--params-file', str(SHIPPED)]
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=run_domain(DOMAIN))
    try:
        node = Node('parameter_probe', context=context)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        # Plant and trajectory without a controller wait (the graph is incomplete); the
        # controller alone waits for ticks. Each stays up to be asked.
        for group in (('plant_node', 'trajectory_node'), ('controller_node',)):
            with contextlib.ExitStack() as stack:
                for name in group:
                    stack.enter_context(running([str(executable(name))] + args, env,
                                                stdout=subprocess.DEVNULL,
                                                stderr=subprocess.DEVNULL))
                for target in group:
                    got = _get(node, executor, target, names)
                    for name in names:
                        value = got[name]
                        value = list(value) if isinstance(expected[name], list) else value
                        assert value == expected[name], (target, name, value)
        executor.shutdown()
        node.destroy_node()
    finally:
        rclpy.shutdown(context=context)


def test_a_node_started_without_parameters_runs_the_shipped_default(monkeypatch):
    """`ros2 run afm_ros controller_node` alone: the shipped values, visible over ROS."""
    env = ros_test_env(DOMAIN + 1)
    monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    expected = flatten(read_parameters_file(SHIPPED))
    names = sorted(expected)
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=run_domain(DOMAIN + 1))
    try:
        node = Node('parameter_probe', context=context)
        executor = SingleThreadedExecutor(context=context)
        executor.add_node(node)
        with running([str(executable('controller_node'))], env, stdout=subprocess.DEVNULL,
                     stderr=subprocess.DEVNULL):
            got = _get(node, executor, 'controller_node', names)
        for name in names:
            value = list(got[name]) if isinstance(expected[name], list) else got[name]
            assert value == expected[name], (name, value)
        executor.shutdown()
        node.destroy_node()
    finally:
        rclpy.shutdown(context=context)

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
Honest parameters, over the real parameter services of running node processes.

Each node declares only the parameters it uses, with the shipped values, descriptors
(description with the SI unit, ranges, read-only), and refuses every ``set`` with a reason
naming the parameter (issue 15, item 3).
"""
import contextlib
import subprocess
import sys

import pytest
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import DescribeParameters, GetParameters, ListParameters, SetParameters
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import parameter_value_to_python
from rosutil import executable, REPO_ROOT, ros_test_env, run_domain, running

from afm_ros.config import read_parameters_file
from afm_ros.params import flatten

pytestmark = [pytest.mark.ros, pytest.mark.timeout(240)]
DOMAIN = 75
SHIPPED = REPO_ROOT / 'config' / 'default.yaml'
#: The shipped default controller (controller.name): the controller node runs it.
DEFAULT = read_parameters_file(SHIPPED)['controller']['name']
BUILTIN = {'use_sim_time', 'start_type_description_service'}


def _own(keys, prefixes, exact=()):
    return {k for k in keys if k.startswith(prefixes) or k in exact}


def expected_names(flat: dict) -> dict[str, set[str]]:
    """Return what each node uses, written out here independently of nodes/parameters.py."""
    keys = set(flat)
    return {
        'plant_node': _own(keys, ('plant.', 'scenario.', 'workcell.')),
        'trajectory_node': _own(keys, ('scenario.',),
                                ('workcell.startup_timeout', 'workcell.record')),
        # The shipped controller's gains, not the other controllers'.
        'controller_node': _own(keys, ('plant.', f'controller.{DEFAULT}.'), (
            'scenario.control_period', 'controller.name', 'controller.saturation',
            'workcell.startup_timeout', 'workcell.record')),
    }


def _double(x: float) -> ParameterValue:
    return ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=x)


class Probe:
    """A node in the test process calling other nodes' parameter services."""

    def __init__(self, domain: int) -> None:
        self.context = rclpy.Context()
        rclpy.init(context=self.context, domain_id=run_domain(domain))
        self.node = Node('parameter_probe', context=self.context)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def call(self, target: str, srv_type, service: str, request):
        client = self.node.create_client(srv_type, f'/{target}/{service}')
        assert client.wait_for_service(timeout_sec=90.0), f'{target} offers no {service}'
        future = client.call_async(request)
        self.executor.spin_until_future_complete(future, timeout_sec=30.0)
        assert future.done(), f'{target} did not answer {service}'
        self.node.destroy_client(client)
        return future.result()

    def names(self, target: str) -> set[str]:
        result = self.call(target, ListParameters, 'list_parameters',
                           ListParameters.Request(depth=0))
        return set(result.result.names) - BUILTIN

    def get(self, target: str, names: list[str]) -> dict:
        result = self.call(target, GetParameters, 'get_parameters',
                           GetParameters.Request(names=names))
        return {n: (v.type, parameter_value_to_python(v)) for n, v in zip(names, result.values)}

    def describe(self, target: str, names: list[str]) -> dict:
        result = self.call(target, DescribeParameters, 'describe_parameters',
                           DescribeParameters.Request(names=names))
        return {d.name: d for d in result.descriptors}

    def set_one(self, target: str, name: str, value: ParameterValue):
        result = self.call(target, SetParameters, 'set_parameters', SetParameters.Request(
            parameters=[Parameter(name=name, value=value)]))
        return result.results[0]

    def close(self) -> None:
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)


@contextlib.contextmanager
def probe(domain: int, monkeypatch):
    monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    p = Probe(domain)
    try:
        yield p
    finally:
        p.close()


def _values_match(got: dict, expected: dict) -> None:
    for name, (_, value) in got.items():
        value = list(value) if isinstance(expected[name], list) else value
        assert value == expected[name], (name, value, expected[name])


def test_each_node_declares_only_what_it_uses_with_the_shipped_values(monkeypatch):
    env = ros_test_env(DOMAIN)
    expected = flatten(read_parameters_file(SHIPPED))
    own = expected_names(expected)
    args = ['--ros-args', '--params-file', str(SHIPPED)]
    with probe(DOMAIN, monkeypatch) as p:
        # Plant and trajectory without a controller wait (the graph is incomplete); the
        # controller alone waits for ticks. Each stays up to be asked.
        for group in (('plant_node', 'trajectory_node'), ('controller_node',)):
            with contextlib.ExitStack() as stack:
                for name in group:
                    stack.enter_context(running([str(executable(name))] + args, env,
                                                stdout=subprocess.DEVNULL,
                                                stderr=subprocess.DEVNULL))
                for target in group:
                    names = p.names(target)
                    assert names == own[target], (target, names ^ own[target])
                    _values_match(p.get(target, sorted(names)), expected)
                if 'trajectory_node' in group:
                    result = p.set_one('trajectory_node', 'workcell.watchdog_timeout',
                                       _double(1.0))
                    assert not result.successful
                    assert result.reason.startswith(
                        'workcell.watchdog_timeout is not a parameter of trajectory_node: it '
                        'does not use it (its parameters: scenario.*, '
                        'workcell.startup_timeout, workcell.record)'), result.reason
    # The complaint of issue 15.3: the plant declared all 22 controller.* parameters.
    assert not any(k.startswith('controller.') for k in own['plant_node'])


def test_a_node_started_without_parameters_runs_the_shipped_default(monkeypatch):
    """`ros2 run afm_ros controller_node` alone: the shipped values, visible over ROS."""
    env = ros_test_env(DOMAIN + 1)
    expected = flatten(read_parameters_file(SHIPPED))
    with probe(DOMAIN + 1, monkeypatch) as p, \
            running([str(executable('controller_node'))], env, stdout=subprocess.DEVNULL,
                    stderr=subprocess.DEVNULL):
        names = p.names('controller_node')
        assert names == expected_names(expected)['controller_node']
        _values_match(p.get('controller_node', sorted(names)), expected)


def test_descriptors_and_every_set_refused_with_its_reason(tmp_path, monkeypatch):
    domain = 81
    # Spelled as a user may (16.14): an exponent without a point, an integer double.
    text = SHIPPED.read_text().replace('control_period: 1.0e-6', 'control_period: 1e-6')
    text = text.replace('density: 2330.0 ', 'density: 2330 ')
    assert 'control_period: 1e-6' in text and 'density: 2330 ' in text
    params = tmp_path / 'params.yaml'
    params.write_text(text)
    env = ros_test_env(domain)
    log = open(tmp_path / 'controller.log', 'w')
    with probe(domain, monkeypatch) as p, \
            running([str(executable('controller_node')), '--ros-args', '--params-file',
                     str(params)], env, stdout=log, stderr=subprocess.STDOUT):
        got = p.get('controller_node', ['scenario.control_period', 'plant.cantilever.density'])
        assert got['scenario.control_period'] == (ParameterType.PARAMETER_DOUBLE, 1e-6)
        assert got['plant.cantilever.density'] == (ParameterType.PARAMETER_DOUBLE, 2330.0)

        d = p.describe('controller_node', [
            'plant.cantilever.length', 'plant.cantilever.poisson_ratio',
            'plant.integrator.max_steps', 'controller.name', f'controller.{DEFAULT}.q1',
            'plant.friction.bristle_damping', 'scenario.control_period'])
        assert all(x.read_only for x in d.values())
        length = d['plant.cantilever.length']
        assert '[m]' in length.description and length.type == ParameterType.PARAMETER_DOUBLE
        rng = length.floating_point_range[0]
        assert (rng.from_value, rng.to_value) == (5e-324, sys.float_info.max)  # > 0
        rng = d['plant.cantilever.poisson_ratio'].floating_point_range[0]
        assert -1.0 < rng.from_value < -1.0 + 1e-15 and 0.5 - 1e-15 < rng.to_value < 0.5
        rng = d['plant.friction.bristle_damping'].floating_point_range[0]
        assert rng.from_value == 0.0 and '[N s/m]' in d['plant.friction.bristle_damping'] \
            .description
        steps = d['plant.integrator.max_steps']
        assert steps.type == ParameterType.PARAMETER_INTEGER
        assert (steps.integer_range[0].from_value, steps.integer_range[0].to_value) == \
            (1, 2 ** 63 - 1)
        assert 'one of:' in d['controller.name'].additional_constraints and \
            'smc' in d['controller.name'].additional_constraints
        assert d[f'controller.{DEFAULT}.q1'].type == ParameterType.PARAMETER_DOUBLE_ARRAY
        assert 'whole number of nanoseconds' in \
            d['scenario.control_period'].additional_constraints

        # `ros2 param set`: nothing is accepted, and each refusal says why, naming it.
        cases = {
            'workcell.startup_timeout': (_double(5.0), 'read-only'),
            'plant.cantilever.length': (_double(-1.0), 'read-only'),
            f'controller.{DEFAULT}.r1': (_double(1.0), 'read-only'),
            'controller.pid.kp': (_double(0.0), 'not a parameter of controller_node: it '
                                                'does not use it'),
            'scenario.segment_durations': (_double(1.0), 'not a parameter of '
                                                         'controller_node'),
            'plant.cantilever.lenght': (_double(1.0), 'unknown parameter '
                                                      'plant.cantilever.lenght (known in '
                                                      'plant.cantilever:'),
            'frobnicate': (_double(1.0), "unknown parameter group 'frobnicate'"),
            'use_sim_time': (ParameterValue(type=ParameterType.PARAMETER_BOOL,
                                            bool_value=True), 'never reads its clock'),
        }
        for name, (value, reason) in cases.items():
            result = p.set_one('controller_node', name, value)
            assert not result.successful, name
            assert name in result.reason and reason in result.reason, (name, result.reason)
        # Nothing changed, nothing was added.
        after = p.get('controller_node', ['workcell.startup_timeout',
                                          f'controller.{DEFAULT}.r1',
                                          'plant.cantilever.length'])
        assert after == {'workcell.startup_timeout': (ParameterType.PARAMETER_DOUBLE, 60.0),
                         f'controller.{DEFAULT}.r1': (ParameterType.PARAMETER_DOUBLE, 25.0),
                         'plant.cantilever.length': (ParameterType.PARAMETER_DOUBLE,
                                                     225.0e-6)}
        names = p.names('controller_node')
        assert not names & {'controller.pid.kp', 'plant.cantilever.lenght', 'frobnicate'}
    log.close()


def test_pid_controller_declares_the_gains_of_the_controller_it_runs(monkeypatch):
    domain = 82
    env = ros_test_env(domain)
    expected = flatten(read_parameters_file(SHIPPED))
    with probe(domain, monkeypatch) as p, \
            running([str(executable('pid_controller')), '--ros-args', '--params-file',
                     str(SHIPPED)], env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL):
        # pid_controller runs pid whatever controller.name says (DEFAULT): pid's gains are
        # its parameters, the default's are not.
        names = p.names('controller_node')
        gains = {n for n in names if n.startswith('controller.') and n.count('.') == 2}
        assert gains == {k for k in expected if k.startswith('controller.pid.')}, gains
        _values_match(p.get('controller_node', sorted(names)), expected)

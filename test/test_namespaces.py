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
Relative topic names: workcells in different namespaces share one domain (issue 12 item 3).

The pure part checks the name mapping against the ROS name rules and that a namespaced
bag reads as the contract; the ROS part runs two workcells at once in one domain, with
different controllers, and checks each bag against its own embedded run.
"""
from pathlib import Path
import subprocess

import numpy as np
import pytest
from rosutil import executable, REPO_ROOT, ros_test_env, run_domain

from afm_ros.bag.decode import decode
from afm_ros.bag.names import bag_namespace
from afm_ros.bag.reader import bag_info, read_config
from afm_ros.bag.record import record_from_bag
from afm_ros.bag.writer import BagWriter
from afm_ros.config import default_config_path, from_parameters, read_parameters_file
from afm_ros.embedded import run_embedded
from afm_ros.topics import (
    contract_name,
    namespace,
    namespace_args,
    resolve,
    ros_name,
    TOPICS,
)

DOMAIN = 110


def test_contract_names_are_relative_and_resolve_in_a_namespace():
    # Every contract topic is created relative, so __ns moves it (clock included).
    assert all(not ros_name(t.name).startswith('/') for t in TOPICS)
    assert ros_name('/plant/substeps') == 'plant/substeps'
    assert resolve('/tip_state', 'cell1') == '/cell1/tip_state'
    assert resolve('/plant/substeps', '/a/b/') == '/a/b/plant/substeps'
    assert resolve('/clock') == '/clock' and resolve('/clock', '/') == '/clock'
    assert contract_name('/cell1/tip_state', '/cell1') == '/tip_state'
    # Another workcell's topic, or one outside the contract, is not the contract's.
    assert contract_name('/cell2/tip_state', '/cell1') == '/cell2/tip_state'
    assert contract_name('/cell1/other', '/cell1') == '/cell1/other'
    assert contract_name('/tip_state', '/') == '/tip_state'


@pytest.mark.parametrize('bad', ['1cell', 'a-b', 'a//b x', 'é'])
def test_namespace_rejects_what_ros_rejects(bad):
    with pytest.raises(ValueError, match='not a ROS name token'):
        namespace(bad)


def test_namespace_args_move_every_contract_topic():
    args = namespace_args('cell1')
    assert args[:2] == ['-r', '__ns:=/cell1']
    rules = {args[i + 1] for i in range(2, len(args), 2)}
    assert rules == {f'{t.name}:={t.name[1:]}' for t in TOPICS}
    assert namespace_args('/') == [] and namespace_args('') == []


def _bag(path: Path, prefix: str, config: str | None) -> None:
    """Write a two-message bag whose contract topics carry ``prefix``."""
    # CDR (little endian): stamp 7 s 5 ns, frame_id '' (length 1: the NUL), pad, point.
    cdr = bytes([0, 1, 0, 0]) + (7).to_bytes(4, 'little') + (5).to_bytes(4, 'little') + \
        bytes([1, 0, 0, 0, 0, 0, 0, 0]) + bytes(24)
    with BagWriter(path, config=config) as writer:
        writer.add_topic(f'{prefix}/height_setpoint', 'geometry_msgs/msg/PointStamped', [])
        writer.add_topic('/elsewhere/height_setpoint', 'geometry_msgs/msg/PointStamped', [])
        writer.write(f'{prefix}/height_setpoint', cdr, 10, 10)
        writer.write('/elsewhere/height_setpoint', cdr, 11, 11)


@pytest.mark.parametrize('config', ['namespace: /cell1\n', None])
def test_a_namespaced_bag_reads_by_contract_names(tmp_path, config):
    # The stored namespace, or (a bag without one) the prefix of its one tip_state.
    bag = tmp_path / 'b'
    if config is None:
        with BagWriter(bag) as writer:
            writer.add_topic('/cell1/tip_state', 'sensor_msgs/msg/JointState', [])
        assert bag_namespace(bag) == '/cell1'
        return
    _bag(bag, '/cell1', config)
    assert bag_namespace(bag) == '/cell1'
    got = [(t, m.header.stamp.sec, m.header.stamp.nanosec) for t, m, _ in
           decode(bag, ['/height_setpoint'])]
    assert got == [('/height_setpoint', 7, 5)]
    # The other namespace's topic is not taken for the contract's.
    assert [t for t, _, _ in decode(bag)] == ['/height_setpoint', '/elsewhere/height_setpoint']


def _config(controller: str):
    raw = read_parameters_file(default_config_path())
    raw.setdefault('controller', {})['name'] = controller
    return from_parameters(raw)


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.timeout(900)
def test_two_workcells_share_a_domain_in_two_namespaces(tmp_path):
    domain = run_domain(DOMAIN)
    env = ros_test_env(DOMAIN)
    cells = {'a': 'pid', 'b': 'discrete_smc'}
    procs = {}
    logs = {}
    try:
        for ns, controller in cells.items():
            logs[ns] = open(tmp_path / f'{ns}.out', 'w')
            procs[ns] = subprocess.Popen(
                [str(executable('workcell')), '--bag-dir', str(tmp_path), '--name', ns,
                 '--quiet', '--no-report', '--namespace', ns, '--controller', controller,
                 '--domain-id', str(domain)],
                env=env, cwd=REPO_ROOT, stdout=logs[ns], stderr=subprocess.STDOUT,
                start_new_session=True)
        for ns, proc in procs.items():
            proc.wait(timeout=800)
    finally:
        for proc in procs.values():
            if proc.poll() is None:
                proc.kill()
                proc.wait()
        for log in logs.values():
            log.close()
    for ns, proc in procs.items():
        assert proc.returncode == 0, (tmp_path / f'{ns}.out').read_text()
    n = _config('pid').scenario.n_ticks
    for ns, controller in cells.items():
        bag = tmp_path / ns
        counts = {t: i.message_count for t, i in bag_info(bag).topics.items()}
        # Only this workcell's topics, each tick once: nothing of the other was recorded.
        assert set(counts) == {resolve(t.name, ns) for t in TOPICS}, counts
        assert counts[f'/{ns}/tip_state'] == n + 1, counts
        assert counts[f'/{ns}/clock'] == n + 1, counts
        assert read_config(bag)['namespace'] == f'/{ns}'
        assert read_config(bag)['controller'] == controller
        # Each equals its own embedded run bit for bit: its controller saw its plant only.
        record, _ = record_from_bag(bag)
        embedded = run_embedded(_config(controller))
        got, want = np.asarray(record.state), np.asarray(embedded.state)
        assert got.shape == want.shape
        assert np.array_equal(got, want), (ns, np.abs(got - want).max(axis=0))
        assert np.array_equal(np.asarray(record.force), np.asarray(embedded.force),
                              equal_nan=True), ns
    # The two controllers differ, so two equal records would mean one run recorded twice.
    a, _ = record_from_bag(tmp_path / 'a')
    b, _ = record_from_bag(tmp_path / 'b')
    assert not np.array_equal(np.asarray(a.force), np.asarray(b.force), equal_nan=True)


def test_launcher_options_for_namespaces_and_hosts(tmp_path, capsys):
    from afm_ros import launcher
    from afm_ros.processes import RUN_CONFIG
    opts = launcher.parse_args(['--namespace', 'cell1/', '--nodes', 'plant,recorder_node'])
    assert opts.namespace == '/cell1' and opts.nodes == {'plant_node', 'recorder_node'}
    assert launcher.parse_args([]).namespace == '/'
    for bad in (['--namespace', '9x'], ['--nodes', 'plant,viewer']):
        with pytest.raises(SystemExit):
            launcher.parse_args(bad)
    # Two hosts must meet in one domain: a picked one is each machine's own.
    assert launcher.main(['--nodes', 'plant', '--bag-dir', str(tmp_path)]) == RUN_CONFIG
    assert '--nodes needs --domain-id' in capsys.readouterr().err
    assert not any(tmp_path.iterdir())  # failed before anything was written


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.timeout(300)
def test_ros2_run_with_only_a_namespace_remap(tmp_path):
    # What a user types: ros2 run afm_ros <node> --ros-args -r __ns:=/cell1, no other rule.
    params = tmp_path / 'fast_start.yaml'
    params.write_text('/**:\n  ros__parameters:\n    workcell:\n      record: false\n'
                      '      startup_timeout: 20.0\n')
    args = ['--ros-args', '--params-file', str(default_config_path()), '--params-file',
            str(params), '-r', '__ns:=/cell1']
    env = ros_test_env(DOMAIN + 1)
    procs = []
    try:
        for node in ('trajectory_node', 'controller_node', 'plant_node'):
            log = open(tmp_path / f'{node}.log', 'w')
            procs.append((subprocess.Popen([str(executable(node)), *args], env=env,
                                           stdout=log, stderr=subprocess.STDOUT,
                                           start_new_session=True), log))
        plant = procs[-1][0]
        plant.wait(timeout=200)
    finally:
        for proc, log in procs:
            if proc.poll() is None:
                from rosutil import stop_process_group
                stop_process_group(proc)
            log.close()
    out = (tmp_path / 'plant_node.log').read_text()
    assert plant.returncode == 0, out[-2000:]
    assert 'completed' in out, out[-2000:]

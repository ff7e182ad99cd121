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
``workcell --compose``: the three lockstep nodes in one process, through the launcher.

The composed run and the multi-process run of the default scenario, each recording, equal
the embedded run in every per-tick array (bit for bit); the launcher's own checks (every
message the plant published is in the bag) pass on the composed bag; the recorder, an
outside process, sees every topic of the composed nodes; the process holds the three
nodes under their own names; a SIGINT mid-run stops it as it stops the plant process.
"""
from pathlib import Path
import re
import signal
import subprocess
import sys

import numpy as np
import pytest
from rosutil import executable, REPO_ROOT, ros_test_env, running, wait_until
import yaml

from afm_ros.config import from_parameters, load_config, read_parameters_file
from afm_ros.embedded import run_embedded

pytestmark = [pytest.mark.ros, pytest.mark.timeout(400)]


def _launch(out: Path, domain: int, name: str, *extra: str) -> subprocess.CompletedProcess:
    return subprocess.run([str(executable('workcell')), '--bag-dir', str(out), '--name', name,
                           '--quiet', '--no-report', *extra], env=ros_test_env(domain),
                          cwd=REPO_ROOT, capture_output=True, text=True, timeout=300)


def _counts(bag: Path) -> dict[str, int]:
    from afm_ros.bag.reader import bag_info
    return {name: t.message_count for name, t in bag_info(bag).topics.items()}


@pytest.fixture(scope='module')
def runs(tmp_path_factory):
    """Run the default scenario composed and as separate processes, in their own domains."""
    out = tmp_path_factory.mktemp('composed')
    return out, {'composed': _launch(out, 91, 'composed', '--compose'),
                 'processes': _launch(out, 92, 'processes')}


def test_composed_run_passes_the_launchers_checks(runs):
    out, procs = runs
    proc = procs['composed']
    # Exit 0 includes runsummary.check_recorded: the bag holds what the plant published.
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert 'run: complete (60 of 60 periods)' in proc.stdout, proc.stdout
    logs = out / 'composed.logs'
    # One node process (the recorder is the other): no trajectory or controller log.
    assert not (logs / 'controller_node.log').exists()
    assert not (logs / 'trajectory_node.log').exists()
    text = (logs / 'plant_node.log').read_text()
    # The plant found its peers by name in the graph, as it does across processes.
    assert 'peers matched: controller /controller_node, trajectory node /trajectory_node' \
        in text, text
    assert '[controller_node]: controller ' in text and 'ready (composed)' in text, text


def test_composed_nodes_hand_their_messages_over_in_process(runs):
    """
    Fast DDS kept the process's writers from its readers; every message came in process.

    The count is the bag's: each lockstep message once per composed node that subscribes
    it (/tip_state: controller and trajectory; the others one each). No DDS copy of a
    local message arrived (the property took effect), and the recorder got everything.
    """
    out, procs = runs
    assert procs['composed'].returncode == 0, procs['composed'].stderr
    text = (out / 'composed.logs' / 'plant_node.log').read_text()
    profile = out / 'composed.logs' / 'fastdds_composed.xml'
    assert ('in-process delivery: on (fastdds.ignore_local_endpoints added to '
            f'{REPO_ROOT / "config" / "fastdds.xml"}: {profile})') in text, text
    assert 'fastdds.ignore_local_endpoints' in profile.read_text()  # kept with the run
    handed = re.search(r'in-process delivery: (\d+) messages handed over'
                       r'(?:, (\d+) queued when the run ended)?(.*)$', text, re.M)
    assert handed is not None, text
    assert handed.group(3) == '', handed.group(0)  # no DDS copies dropped
    counts = _counts(out / 'composed')
    want = 2 * counts['/tip_state'] + sum(counts[t] for t in (
        '/particle_state', '/height_setpoint', '/stage_velocity', '/piezo_force'))
    # The controller's answer to the final state is recorded but not taken: the plant's
    # run is over (the composed process waits for the answer, not for its delivery).
    assert (int(handed.group(1)), int(handed.group(2) or 0)) == (want - 1, 1), \
        (handed.group(0), counts)


def test_recorder_sees_every_topic_of_the_composed_nodes(runs):
    out, procs = runs
    assert all(p.returncode == 0 for p in procs.values()), [p.stderr for p in procs.values()]
    composed, processes = _counts(out / 'composed'), _counts(out / 'processes')
    assert set(composed) == set(processes), (composed, processes)
    n = load_config().scenario.n_ticks
    for topic in ('/tip_state', '/particle_state', '/interaction', '/clock', '/particle_pose',
                  '/stage_velocity', '/height_setpoint'):
        assert composed[topic] == processes[topic] == n + 1, (topic, composed, processes)
    # The composed process waits for the answer to the final state before it ends; the
    # controller process of a multi-process run may be stopped before it is recorded.
    for topic in ('/piezo_force', '/controller/diagnostics'):
        assert composed[topic] == n + 1 and processes[topic] in (n, n + 1), topic
    assert composed['/plant/substeps'] == processes['/plant/substeps'] == n


def test_embedded_composed_and_processes_bit_identical(runs):
    from afm_ros.bag.record import record_from_bag
    out, procs = runs
    assert all(p.returncode == 0 for p in procs.values()), [p.stderr for p in procs.values()]
    embedded = run_embedded(load_config()).arrays()
    for name in ('composed', 'processes'):
        arrays = record_from_bag(out / name)[0].arrays()
        assert set(arrays) == set(embedded)
        for key, want in embedded.items():
            got = arrays[key]
            assert got.shape == want.shape, (name, key, got.shape, want.shape)
            assert np.array_equal(got, want, equal_nan=True), (name, key)


def test_sigint_midway_stops_the_composed_process_cleanly(tmp_path):
    """A Ctrl-C: exit 130 at the next wait, the periods done said, no traceback."""
    raw = read_parameters_file(REPO_ROOT / 'config' / 'default.yaml')
    raw['scenario']['segment_durations'] = [20.0e-6, 4.0e-3]  # 4020 periods: still running
    raw['workcell']['record'] = False
    from_parameters(raw)
    params = tmp_path / 'params.yaml'
    params.write_text(yaml.safe_dump({'/**': {'ros__parameters': raw}}))
    log = tmp_path / 'composed.log'
    with open(log, 'w+') as out, running(
            [str(executable('workcell_composed')), '--ros-args', '--params-file', str(params)],
            ros_test_env(91), stdout=out, stderr=subprocess.STDOUT) as proc:
        wait_until(lambda: 'progress ' in log.read_text(), 120, what='the first period')
        # In-process delivery leaves the graph as it is: an outside node sees the composed
        # nodes' subscriptions (and rclpy's count of matched readers is DDS's own).
        graph = subprocess.run([sys.executable, '-c', _GRAPH], env=ros_test_env(91),
                               capture_output=True, text=True, timeout=60)
        proc.send_signal(signal.SIGINT)
        rc = proc.wait(timeout=60)
    text = log.read_text()
    assert rc == 130, text
    assert 'Traceback' not in text, text
    done = int(re.search(r'completed (\d+) of 4020 periods', text).group(1))
    assert 0 < done < 4020, text
    assert '[plant_node]: stopped by SIGINT (exit 130)' in text, text
    assert 'in-process delivery: on' in text, text
    assert graph.returncode == 0, graph.stderr
    assert graph.stdout.split() == ['/controller_node', '/trajectory_node'], graph.stdout


#: Print the nodes subscribing /tip_state, once the plant's publisher is discovered.
_GRAPH = """
import time
import rclpy
rclpy.init()
node = rclpy.create_node('graph_probe')
deadline = time.monotonic() + 30
while time.monotonic() < deadline:
    if node.get_publishers_info_by_topic('/tip_state'):
        time.sleep(1.0)  # the subscriptions' announcements too
        break
    time.sleep(0.05)
print(' '.join(sorted(f'{i.node_namespace.rstrip("/")}/{i.node_name}'
                      for i in node.get_subscriptions_info_by_topic('/tip_state'))))
"""


def test_compose_with_replay_is_refused_before_anything_starts(tmp_path):
    proc = _launch(tmp_path, 91, 'x', '--compose', '--replay', str(tmp_path / 'bag'))
    assert proc.returncode == 2, proc.stdout + proc.stderr
    assert '--replay runs the controller alone' in proc.stderr, proc.stderr
    assert not (tmp_path / 'x').exists() and not (tmp_path / 'x.logs').exists()

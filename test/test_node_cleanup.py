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
Nodes leave no Fast DDS shared-memory segments behind when they stop.

A participant that is not destroyed before the process exits leaves its segment in
/dev/shm (0.5 MB each); every run leaked three until run_node destroyed the executor and
the context explicitly. Checked for a node that ends by itself (the plant's start-up
watchdog) and for one stopped with SIGINT (as the launcher stops them).
"""
import os
from pathlib import Path
import re
import signal
import subprocess
import time

import pytest
from rosutil import executable, REPO_ROOT, ros_test_env, run_domain, running
import yaml

pytestmark = [pytest.mark.ros, pytest.mark.timeout(120)]
SHM = Path('/dev/shm')
SEGMENT = re.compile(r'^fastdds_[0-9a-f]{16}$')


def _segments() -> set[str]:
    return {p.name for p in SHM.iterdir() if SEGMENT.match(p.name)}


def _stale(names: set[str]) -> set[str]:
    """Return the segments of ``names`` no live process holds (Fast DDS's owner lock)."""
    from afm_ros.processes import _held
    return {n for n in names if (SHM / f'{n}_el').exists() and not _held(SHM / f'{n}_el')}


@pytest.fixture
def params(tmp_path):
    raw = yaml.safe_load((REPO_ROOT / 'config' / 'default.yaml').read_text())
    raw['/**']['ros__parameters']['workcell']['startup_timeout'] = 1.0
    path = tmp_path / 'params.yaml'
    path.write_text(yaml.safe_dump(raw))
    return ['--ros-args', '--params-file', str(path)]


@pytest.mark.skipif(not SHM.is_dir(), reason='no /dev/shm: Fast DDS uses no shared memory')
def test_a_node_that_exits_by_itself_removes_its_segment(params):
    before = _segments()
    proc = subprocess.run([str(executable('plant_node'))] + params, env=ros_test_env(78),
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 3, proc.stderr  # nobody answered: the start-up watchdog
    # Segments other processes on the machine create meanwhile are held by them.
    assert _stale(_segments() - before) == set()


@pytest.mark.skipif(not SHM.is_dir(), reason='no /dev/shm: Fast DDS uses no shared memory')
def test_a_node_stopped_with_sigint_removes_its_segment(params):
    before = _segments()
    with running([str(executable('controller_node'))] + params, env=ros_test_env(79),
                 stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL) as proc:
        deadline = time.monotonic() + 60
        while _segments() == before:  # its participant exists
            assert time.monotonic() < deadline and proc.poll() is None
            time.sleep(0.05)
        time.sleep(1.0)
    assert proc.returncode == 128 + signal.SIGINT  # stopped by the signal (runtime.py)
    assert _stale(_segments() - before) == set()


def test_a_signal_stops_a_node_at_its_next_spin(monkeypatch):
    """SIGINT is only recorded; the node's next spin_once raises StopRequested: exit 130."""
    from types import SimpleNamespace

    from afm_ros.nodes.runtime import run_node, signal_exit_code, spin_once
    monkeypatch.setenv('ROS_DOMAIN_ID', str(run_domain(80)))
    monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    seen = []

    def body(node):
        os.kill(os.getpid(), signal.SIGINT)
        seen.append('after the signal')  # not interrupted here
        for _ in range(100):
            spin_once(node, timeout_sec=0.01)
        seen.append('spun 100 times')
        return 5

    handlers = {sig: signal.getsignal(sig) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        assert run_node('stop_probe', lambda node: SimpleNamespace(run=lambda: body(node)),
                        []) == signal_exit_code(signal.SIGINT) == 130
    finally:
        for sig, handler in handlers.items():
            signal.signal(sig, handler)
    assert seen == ['after the signal']

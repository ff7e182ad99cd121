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
Backpressure from the recorder to the plant (``workcell.record_lead``, issue 12).

Real launcher runs, as separate processes and ``--compose``, of a few thousand periods
whose recorder is stopped (SIGSTOP) for :data:`STOP_SECONDS` mid-run, long enough for the
plant to run more than its writers' history (1000 samples, ``afm_ros.topics.QOS``) ahead
of it without backpressure. With the default lead the run completes, the bag holds every
message the plant published (the launcher's check, ``runsummary.check_recorded``, and
the counts read here from the bag) and the plant's log says it waited for the recorder;
with ``record_lead`` 0 the same stop loses messages and the run fails.
"""
import os
from pathlib import Path
import signal
import subprocess
import sys
import time

import pytest
from rosutil import executable, REPO_ROOT, ros_test_env, running, wait_until
import yaml

from afm_ros.bag.reader import bag_info
from afm_ros.config import from_parameters, MAX_RECORD_LEAD, read_parameters_file
from afm_ros.params import ParameterError
from afm_ros.statuslines import status_lines
from afm_ros.topics import PROGRESS, progress_name, QOS, TOPICS

#: Periods of the run: 20 us approach, then the push.
DURATIONS = [20.0e-6, 3480.0e-6]
#: Seconds the recorder is stopped, once the plant has run START_TICK periods.
STOP_SECONDS = 4.0
START_TICK = 600
#: Periods the plant runs past a stopped recorder without backpressure: above the writers'
#: history, 1000 samples, and what the transports buffer.
AHEAD = 2000


def _raw(lead: int | None) -> dict:
    raw = read_parameters_file(REPO_ROOT / 'config' / 'default.yaml')
    raw['scenario']['segment_durations'] = list(DURATIONS)
    if lead is not None:
        raw['workcell']['record_lead'] = lead
    return raw


def _recorder_pid(bag: Path) -> int | None:
    """Return the pid of the recorder process writing ``bag`` (its ``--output``)."""
    for entry in Path('/proc').iterdir():
        if not entry.name.isdigit():
            continue
        try:
            argv = (entry / 'cmdline').read_bytes().split(b'\0')
        except OSError:
            continue
        if any(b'recorder_node' in a for a in argv) and os.fsencode(bag) in argv:
            return int(entry.name)
    return None


def _plant_tick(log: Path, n_ticks: int) -> int:
    """Return the tick the plant's newest ``progress`` line reached (0 before the first)."""
    if not log.exists():
        return 0
    lines = status_lines(log.read_text(), 'progress ', 'plant_node')
    if not lines:
        return 0
    now, end = (int(v) for v in lines[-1].split()[1:3])
    return round(n_ticks * now / end)


def _stopped_run(out: Path, domain: int, name: str, lead: int | None,
                 *extra: str) -> tuple[int, str, Path, int]:
    """Run the workcell, SIGSTOP its recorder mid-run for STOP_SECONDS; (code, output, logs)."""
    params = out / f'{name}.yaml'
    params.write_text(yaml.safe_dump({'/**': {'ros__parameters': _raw(lead)}}))
    n_ticks = from_parameters(_raw(lead)).scenario.n_ticks
    bag = out / name
    logs = out / f'{name}.logs'
    output = out / f'{name}.out'
    cmd = [executable('workcell'), '--params', params, '--bag-dir', out, '--name', name,
           '--quiet', '--no-report', *extra]
    with open(output, 'w') as sink, running(cmd, ros_test_env(domain), stdout=sink,
                                            stderr=subprocess.STDOUT) as proc:
        wait_until(lambda: _plant_tick(logs / 'plant_node.log', n_ticks) >= START_TICK
                   or proc.poll() is not None, 300, what='the plant to run')
        pid = _recorder_pid(bag)
        assert pid is not None and proc.poll() is None, output.read_text()
        os.kill(pid, signal.SIGSTOP)
        try:
            stopped_at = _plant_tick(logs / 'plant_node.log', n_ticks)
            # At least STOP_SECONDS; without backpressure, until the plant ran AHEAD
            # periods past the stopped recorder (whatever the machine's load).
            start = time.monotonic()
            while time.monotonic() - start < STOP_SECONDS or (
                    lead == 0 and proc.poll() is None
                    and _plant_tick(logs / 'plant_node.log', n_ticks) - stopped_at < AHEAD
                    and time.monotonic() - start < 120):
                time.sleep(0.1)
            ran = _plant_tick(logs / 'plant_node.log', n_ticks) - stopped_at
        finally:
            os.kill(pid, signal.SIGCONT)
        code = proc.wait(timeout=600)
    print(f'{name}: the plant ran {ran} periods while the recorder was stopped')
    return code, output.read_text(), logs, ran


def _published(logs: Path) -> dict[str, int]:
    line = status_lines((logs / 'plant_node.log').read_text(), 'published ', 'plant_node')[-1]
    return {k: int(v) for k, v in (item.split('=') for item in line.split()[1:])}


def test_the_lead_is_below_the_writers_history_and_the_readers_bound():
    from afm_ros.bag.record import MAX_PENDING
    assert MAX_RECORD_LEAD < MAX_PENDING
    assert all(MAX_RECORD_LEAD < QOS[t.qos][2] for t in TOPICS)
    shipped = from_parameters(_raw(None)).workcell
    assert 0 < shipped.record_lead <= MAX_RECORD_LEAD
    assert from_parameters(_raw(0)).workcell.record_lead == 0
    assert from_parameters(_raw(MAX_RECORD_LEAD)).workcell.record_lead == MAX_RECORD_LEAD
    with pytest.raises(ParameterError, match=r'^workcell\.record_lead: must be <= 999'):
        from_parameters(_raw(MAX_RECORD_LEAD + 1))
    # Not a topic of the run: neither recorded nor replayed; relative like the others.
    assert PROGRESS.name not in {t.name for t in TOPICS}
    assert progress_name('cell1') == '/cell1/recorder/progress'
    assert progress_name() == '/recorder/progress'


@pytest.mark.ros
@pytest.mark.timeout(1500)
@pytest.mark.parametrize('mode, domain, extra', [('processes', 109, ()),
                                                 ('composed', 110, ('--compose',))])
def test_a_stopped_recorder_holds_the_plant_and_loses_nothing(tmp_path, mode, domain, extra):
    code, output, logs, ran = _stopped_run(tmp_path, domain, mode, None, *extra)
    assert code == 0, output
    # Held within the writers' history (the lead, and the ticks before the stop took).
    assert ran < QOS['lockstep'][2], ran
    plant_log = (logs / 'plant_node.log').read_text()
    waited = [ln for ln in plant_log.splitlines() if 'waited for the recorder' in ln]
    assert waited, plant_log
    print(waited[-1])
    n_waits = int(waited[-1].split('waited for the recorder ')[1].split()[0])
    longest = float(waited[-1].split('(longest ')[1].split()[0])
    # Publishing to a stopped reader is slow in Fast DDS (the plant ran a tick in ~17 ms
    # during a stop in one composed run), so the hold may take only the stop's end.
    assert n_waits >= 1 and longest > 0.0, waited[-1]
    # Every message the plant published is in the bag (the launcher checked it too).
    published = _published(logs)
    recorded = {name: t.message_count for name, t in bag_info(tmp_path / mode).topics.items()}
    n_ticks = from_parameters(_raw(None)).scenario.n_ticks
    assert published['/tip_state'] == n_ticks + 1
    for topic, count in published.items():
        assert recorded[topic] == count, (topic, recorded[topic], count)
    # The peers' topics too: every answer (and the one to the final state).
    assert recorded['/piezo_force'] == n_ticks + 1
    assert recorded['/stage_velocity'] >= n_ticks + 1
    assert 'lacks messages' not in output


@pytest.mark.ros
@pytest.mark.timeout(1500)
@pytest.mark.parametrize('mode, domain, extra', [('processes', 111, ()),
                                                 ('composed', 112, ('--compose',))])
def test_without_the_lead_a_stopped_recorder_loses_messages(tmp_path, mode, domain, extra):
    code, output, logs, ran = _stopped_run(tmp_path, domain, mode, 0, *extra)
    assert ran >= AHEAD, ran
    # The run fails: the launcher's bag check names what the bag lacks, or (seen in a
    # composed run that recorded 650 of 3500 periods) the plant's final wait for the
    # readers' acknowledgements ends by the watchdog.
    assert code != 0, output
    assert 'error: the bag lacks messages the plant published' in output or (
        'not acknowledged by their subscribers' in output), output
    assert 'waited for the recorder' not in (logs / 'plant_node.log').read_text()


#: A stranger on the domain reporting recorder progress that never advances.
STRANGER = """
import rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy, DurabilityPolicy
from sensor_msgs.msg import JointState
from afm_ros.topics import TOPICS
rclpy.init()
node = rclpy.create_node('progress_stranger')
pub = node.create_publisher(JointState, '/recorder/progress', QoSProfile(
    depth=10, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE))
msg = JointState(name=[t.name for t in TOPICS], position=[0.0] * len(TOPICS))
node.create_timer(0.05, lambda: pub.publish(msg))
print('stranger ready', flush=True)
rclpy.spin(node)
"""


@pytest.mark.slow
def test_a_strangers_progress_reports_do_not_hold_the_plant(tmp_path):
    """
    Counts on recorder/progress from a node other than the recorder are ignored.

    The stranger reports 0 messages recorded on every topic, 20 times a second. Taken as a
    recorder's, they would hold the plant from its 200th tick until the watchdog (exit 3).
    """
    domain = 14
    raw = _raw(None)
    raw['scenario']['segment_durations'] = [20.0e-6, 980.0e-6]
    params = tmp_path / 'params.yaml'
    params.write_text(yaml.safe_dump({'/**': {'ros__parameters': raw}}))
    env = ros_test_env(domain)
    stranger_log = tmp_path / 'stranger.log'
    cmd = [executable('workcell'), '--params', params, '--bag-dir', tmp_path, '--name', 'run',
           '--quiet', '--no-report', '--domain-id', str(env['ROS_DOMAIN_ID'])]
    with open(stranger_log, 'w') as out, running(
            [sys.executable, '-c', STRANGER], env, stdout=out,
            stderr=subprocess.STDOUT) as stranger:
        wait_until(lambda: 'stranger ready' in stranger_log.read_text()
                   or stranger.poll() is not None, 60, what='the stranger to start')
        result = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=600)
        assert stranger.poll() is None, stranger_log.read_text()
    assert result.returncode == 0, result.stdout + result.stderr
    plant_log = (tmp_path / 'run.logs' / 'plant_node.log').read_text()
    assert '/recorder/progress from /progress_stranger, not the recorder: ignored' in plant_log
    published = _published(tmp_path / 'run.logs')
    counts = {name: t.message_count for name, t in bag_info(tmp_path / 'run').topics.items()}
    assert all(counts[name] == n for name, n in published.items()), (counts, published)

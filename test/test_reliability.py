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
A run that reports the truth, processes that stop, isolation by default (issue 16).

Real launcher and node processes: a signal to the plant mid-run is a non-zero exit that
names the node, the signal and the tick; a SIGKILLed launcher takes its nodes with it and
leaves a readable bag; nodes stop promptly on SIGINT, or are ended by their watcher with a
stack dump; the launcher runs on a domain of its own with localhost discovery whatever the
caller's environment says, keeps rcl logs in the run's folder, and removes the shared
memory of a node that was SIGKILLed.
"""
import contextlib
import os
from pathlib import Path
import re
import signal
import socket
import subprocess
import sys
import time

import pytest
from rosutil import executable, REPO_ROOT, ros_test_env, running, wait_until
import yaml

from afm_ros.config import read_parameters_file

pytestmark = [pytest.mark.ros, pytest.mark.timeout(300)]


def _params(tmp_path: Path, ticks: int = 600, **workcell) -> Path:
    raw = read_parameters_file(REPO_ROOT / 'config' / 'default.yaml')
    raw['scenario']['segment_durations'] = [20.0e-6, (ticks - 20) * 1.0e-6]
    raw['workcell'].update(workcell)
    path = tmp_path / 'params.yaml'
    path.write_text(yaml.safe_dump({'/**': {'ros__parameters': raw}}))
    return path


def _hostile_env(tmp_path: Path) -> dict[str, str]:
    """Return a caller's environment that, passed through, opens the run to the network."""
    env = ros_test_env(5)
    env.update(ROS_DOMAIN_ID='0', ROS_AUTOMATIC_DISCOVERY_RANGE='SUBNET',
               ROS_STATIC_PEERS='192.0.2.1', HOME=str(tmp_path / 'home'))
    return env


def _children(pid: int) -> dict[str, int]:
    """Return the node processes the launcher ``pid`` started, by node name."""
    found = {}
    for entry in Path('/proc').iterdir():
        if not entry.name.isdigit():
            continue
        try:
            stat = (entry / 'stat').read_text()
            cmd = (entry / 'cmdline').read_bytes().split(b'\0')
        except OSError:
            continue
        if int(stat.rsplit(')', 1)[1].split()[1]) != pid:
            continue
        for part in cmd:
            name = Path(part.decode(errors='replace')).name
            if name.endswith('_node'):
                found[name] = int(entry.name)
    return found


def _alive(pid: int) -> bool:
    try:
        state = Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[1].split()[0]
    except OSError:
        return False
    return state != 'Z'


def _launch_and_wait_progress(tmp_path, env, *extra):
    """Start the launcher; return its Popen and the log folder once the plant progressed."""
    out = open(tmp_path / 'launcher.out', 'w')
    cmd = [executable('workcell'), '--bag-dir', tmp_path / 'bags', '--name', 'run',
           '--no-report', '--params', _params(tmp_path, watchdog_timeout=3.0), *extra]
    ctx = running(cmd, env, stdout=out, stderr=subprocess.STDOUT, cwd=tmp_path)
    proc = ctx.__enter__()
    logs = tmp_path / 'bags' / 'run.logs'

    def progressed() -> bool:
        assert proc.poll() is None, (tmp_path / 'launcher.out').read_text()
        log = logs / 'plant_node.log'
        return log.is_file() and 'progress ' in log.read_text()
    try:
        wait_until(progressed, 180, what='the plant to make progress')
    except BaseException:
        ctx.__exit__(*sys.exc_info())
        raise
    return ctx, proc, logs


@pytest.mark.slow
@pytest.mark.parametrize('sig', [signal.SIGTERM, signal.SIGINT])
def test_a_signal_to_the_plant_midrun_is_a_stopped_run_naming_it(tmp_path, sig):
    """Issue 16 item 1 (exit 0 and "success True" before); item 8 on a real run."""
    env = _hostile_env(tmp_path)
    ctx, proc, logs = _launch_and_wait_progress(tmp_path, env)
    try:
        plant = _children(proc.pid)['plant_node']
        node_env = dict(item.split('=', 1) for item in
                        Path(f'/proc/{plant}/environ').read_text().split('\0') if '=' in item)
        os.kill(plant, sig)
        rc = proc.wait(timeout=120)
    finally:
        ctx.__exit__(None, None, None)
    text = (tmp_path / 'launcher.out').read_text()
    assert rc == 4, text  # RUN_STOPPED
    match = re.search(rf'run: stopped early: plant_node got {sig.name} after (\d+) of 600 '
                      r'periods \(exit (\d+); not sent by the launcher\)', text)
    assert match, text
    assert 0 < int(match.group(1)) < 600 and int(match.group(2)) == 128 + sig
    assert f'error: run not complete: stopped early: plant_node got {sig.name}' in text
    assert 'Traceback' not in text
    # The summary says its metrics are of a partial run, and no success.
    assert re.search(r'partial run: metrics of the \d+ of 600 periods recorded; success '
                     r'False', text), text
    assert re.search(r'^\s+success\s+False', text, re.MULTILINE), text
    # Isolation whatever the caller's environment said (item 8) ...
    picked = re.search(r'domain: ROS_DOMAIN_ID=(\d+) \(picked', text)
    assert picked and node_env['ROS_DOMAIN_ID'] == picked.group(1) != '0', text
    assert node_env['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST'
    assert 'ROS_STATIC_PEERS' not in node_env
    # ... and the rcl logs in the run's folder, none in the home directory (item 18).
    assert Path(node_env['ROS_LOG_DIR']) == logs.resolve()
    assert list(logs.glob('python_*.log')) or list(logs.glob('*_node_*.log'))
    assert not (tmp_path / 'home' / '.ros' / 'log').exists()


@pytest.mark.slow
def test_a_sigkilled_launcher_takes_its_nodes_and_leaves_a_readable_bag(tmp_path):
    """Issue 16 item 2: the nodes were reparented to PID 1 and kept running."""
    from afm_ros.bag.reader import bag_info, read_messages
    ctx, proc, logs = _launch_and_wait_progress(tmp_path, ros_test_env(6))
    try:
        nodes = _children(proc.pid)
        assert set(nodes) == {'recorder_node', 'trajectory_node', 'controller_node',
                              'plant_node'}, nodes
        proc.kill()
        proc.wait(timeout=10)
        wait_until(lambda: not any(_alive(pid) for pid in nodes.values()), 20,
                   what=f'the nodes {nodes} to stop after the launcher was killed')
    finally:
        for pid in nodes.values():  # only if the test failed: the nodes are ours
            if _alive(pid):
                os.kill(pid, signal.SIGKILL)
        ctx.__exit__(None, None, None)
    bag = tmp_path / 'bags' / 'run'
    counts = {name: t.message_count for name, t in bag_info(bag).topics.items()}
    ticks = list(read_messages(bag, ['/tip_state']))
    # Finalized: the recorder closed the bag on the SIGTERM (its metadata and the MCAP
    # summary written; its log ends earlier, the launcher's tee died with it).
    assert (bag / 'metadata.yaml').is_file()
    assert len(ticks) == counts['/tip_state'] > 1


@pytest.mark.slow
def test_a_sigkilled_node_leaves_no_shared_memory_and_is_named(tmp_path):
    """
    Issue 16 item 18: a SIGKILLed node's Fast DDS files stayed in /dev/shm.

    The files the killed controller owned are gone after the run. Who removes them is
    timing: the launcher (``remove_stale_shm``, tested on its own below) or, first, a
    surviving participant's Fast DDS that finds a dead owner's port. With the launcher's
    cleanup disabled this test passed on this machine, so it guards the outcome, not the
    launcher's part in it.
    """
    from afm_ros.processes import shm_files, SHM_LOCK
    before = shm_files()
    ctx, proc, logs = _launch_and_wait_progress(tmp_path, ros_test_env(7))
    try:
        controller = _children(proc.pid)['controller_node']
        # The files the controller owns: Fast DDS holds an flock on each lock file.
        owned = _flocked_by(controller, shm_files() - before)
        assert owned, 'the controller holds no Fast DDS shared-memory lock: nothing to test'
        os.kill(controller, signal.SIGKILL)
        rc = proc.wait(timeout=120)
    finally:
        ctx.__exit__(None, None, None)
    text = (tmp_path / 'launcher.out').read_text()
    assert rc == 1, text  # RUN_FAILED: the launcher saw the controller die first
    assert re.search(r'run: node failure: controller_node killed by SIGKILL after \d+ of '
                     r'600 periods \(exit -9\)', text), text
    # Gone: removed by the launcher ("removed N stale Fast DDS shared-memory files"), or
    # first by a surviving Fast DDS participant that found a dead owner's port (timing).
    # Each lock file with the segment or port it guards (and a port's mutex).
    bases = {SHM_LOCK.match(n).group(1) for n in owned if SHM_LOCK.match(n)}
    guarded = owned | bases | {f'sem.{b}_mutex' for b in bases if b.startswith('fastdds_port')}
    assert guarded & shm_files() == set(), (guarded & shm_files(), text)


def _flocked_by(pid: int, names: set[str], folder: Path = Path('/dev/shm')) -> set[str]:
    """Return the files of ``names`` in ``folder`` on which process ``pid`` holds an flock."""
    inodes = set()
    for line in Path('/proc/locks').read_text().splitlines():
        fields = line.split()
        if len(fields) > 5 and fields[1] == 'FLOCK' and fields[4] == str(pid):
            inodes.add(int(fields[5].split(':')[2]))
    owned = set()
    for name in names:
        try:
            if (folder / name).stat().st_ino in inodes:
                owned.add(name)
        except FileNotFoundError:
            pass
    return owned


def test_stale_shm_cleanup_removes_only_new_unheld_files(tmp_path):
    import fcntl

    from afm_ros.processes import remove_stale_shm
    names = ['fastdds_0123456789abcdef', 'fastdds_0123456789abcdef_el',
             'fastdds_port7411', 'fastdds_port7411_el', 'sem.fastdds_port7411_mutex',
             'fastdds_fedcba9876543210', 'fastdds_fedcba9876543210_el',
             'fastdds_aaaaaaaaaaaaaaaa', 'fastdds_aaaaaaaaaaaaaaaa_el']
    for name in names:
        (tmp_path / name).write_bytes(b'')
    before = {'fastdds_aaaaaaaaaaaaaaaa', 'fastdds_aaaaaaaaaaaaaaaa_el'}  # not this run's
    with open(tmp_path / 'fastdds_fedcba9876543210_el', 'ab') as held:
        fcntl.flock(held, fcntl.LOCK_EX)  # a live owner
        removed = remove_stale_shm(before, tmp_path)
    assert sorted(removed) == sorted(names[:5])
    assert sorted(p.name for p in tmp_path.iterdir()) == sorted(names[5:])


def test_a_node_stops_promptly_on_sigint_over_many_cycles(tmp_path):
    """Issue 16 item 3: a trajectory node sometimes did not stop within 10 s of SIGINT."""
    from afm_ros.isolation import domain_in_use
    cycles, latencies = 12, []
    env = ros_test_env(8)
    for i in range(cycles):
        log = tmp_path / f'trajectory_{i}.log'
        with open(log, 'w') as out, running(
                [executable('trajectory_node'), '--ros-args', '--params-file',
                 REPO_ROOT / 'config' / 'default.yaml'], env, stdout=out,
                stderr=subprocess.STDOUT) as proc:
            # Once its participant exists (imports done: a signal during them is Python's
            # KeyboardInterrupt), at times through discovery and the wait for peers.
            def joined() -> bool:
                assert proc.poll() is None, log.read_text()  # it must not end by itself
                return domain_in_use(int(env['ROS_DOMAIN_ID']))
            # Generous: a numba cache invalidated by an edit recompiles at import.
            wait_until(joined, 180, what='the node to join its domain')
            time.sleep(2.0 * i / cycles)
            start = time.monotonic()
            os.killpg(proc.pid, signal.SIGINT)
            rc = proc.wait(timeout=30)
            latencies.append(time.monotonic() - start)
        assert rc == 130, log.read_text()  # EXIT_SIGNAL + SIGINT
        assert 'Traceback' not in log.read_text()
    print(f'{cycles} SIGINT stops: max {max(latencies):.3f} s, mean '
          f'{sum(latencies) / cycles:.3f} s')
    assert max(latencies) < 5.0, latencies


def test_a_node_stopped_during_its_start_up_stops_even_if_the_launcher_ignored_sigint(
        tmp_path):
    """
    Issue 16 item 3: a node deaf to SIGINT, SIGKILLed after 10 s with an empty log.

    A launcher started in the background by a shell script inherits SIGINT ignored; its
    nodes inherited that too until their handlers were installed, and a stop during their
    start-up (imports: seconds) was lost (9 of 60 start/stop cycles, each a SIGKILL). The
    launcher's children now start with the default dispositions.
    """
    from afm_ros.processes import Process
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN)  # as a background job has it
    try:
        proc = Process('trajectory_node', [str(executable('trajectory_node')), '--ros-args',
                                           '--params-file',
                                           str(REPO_ROOT / 'config' / 'default.yaml')],
                       ros_test_env(12), tmp_path)
    finally:
        signal.signal(signal.SIGINT, previous)
    start = time.monotonic()
    rc = proc.stop(timeout=6.0)  # at once: the node is still importing
    took = time.monotonic() - start
    assert rc in (-signal.SIGINT, 128 + signal.SIGINT), (rc, proc.log_path.read_text())
    assert took < 3.0, took


BLOCKED = """
import sys, time
from afm_ros.nodes.runtime import run_node

class Blocked:
    def __init__(self, node):
        pass

    def run(self):
        print('blocked', flush=True)
        time.sleep(120)  # a signal handler runs, the sleep resumes: the stop goes unnoticed
        return 0

sys.exit(run_node('blocked_node', Blocked, sys.argv))
"""


def test_a_node_that_cannot_notice_a_stop_is_ended_with_its_stacks(tmp_path):
    """The stop watcher: an empty log and SIGKILL after 10 s were all one saw before."""
    from afm_ros.nodes.runtime import STOP_DEADLINE
    log = tmp_path / 'blocked.log'
    with open(log, 'w') as out, running([sys.executable, '-c', BLOCKED], ros_test_env(9),
                                        stdout=out, stderr=subprocess.STDOUT) as proc:
        wait_until(lambda: 'blocked' in log.read_text(), 60, what='the node to start')
        start = time.monotonic()
        os.killpg(proc.pid, signal.SIGTERM)
        rc = proc.wait(timeout=30)
        took = time.monotonic() - start
    text = log.read_text()
    assert rc == 128 + signal.SIGTERM, text
    assert STOP_DEADLINE <= took < STOP_DEADLINE + 3.0, took
    assert 'SIGTERM 8 s ago and the node is still noticing the request' in text, text
    assert 'in run' in text and 'Current thread' in text, text  # the main thread's stack


@contextlib.contextmanager
def _killed_at_exit(proc):
    """Yield; then SIGKILL ``proc``'s group if it still runs (also when the test fails)."""
    try:
        yield proc
    finally:
        if proc.poll() is None:
            os.killpg(proc.proc.pid, signal.SIGKILL)
            proc.proc.wait()


GIL_HELD = """
import ctypes, sys
from afm_ros.nodes.runtime import run_node

class Hung:
    def __init__(self, node):
        pass

    def run(self):
        libc, mutex = ctypes.PyDLL(None), ctypes.create_string_buffer(64)  # zero: unlocked
        libc.pthread_mutex_lock(mutex)
        print('hung', flush=True)
        libc.pthread_mutex_lock(mutex)  # a deadlock in C with the GIL held, as DDS's can be
        return 0

sys.exit(run_node('hung_node', Hung, sys.argv))
"""


def test_a_node_hung_with_the_gil_held_leaves_its_stacks_before_the_sigkill(tmp_path):
    """Issue 16 item 3: the trajectory node's log was empty when it was SIGKILLed."""
    from afm_ros.processes import Process, STACK_DUMP_WAIT
    proc = Process('hung_node', [sys.executable, '-c', GIL_HELD], ros_test_env(11), tmp_path)
    with _killed_at_exit(proc):
        wait_until(lambda: 'hung' in proc.log_path.read_text(), 60, what='the node to start')
        start = time.monotonic()
        rc = proc.stop(timeout=STACK_DUMP_WAIT + 2.0)
        took = time.monotonic() - start
    text = proc.log_path.read_text()
    assert rc == -signal.SIGKILL, text  # neither SIGINT nor the watcher could act
    assert took < STACK_DUMP_WAIT + 2.0 + 2.0, took
    # The stack faulthandler wrote from C on SIGUSR1, the blocked frame named.
    assert 'Current thread' in text and 'line 13 in run' in text, text


TEARDOWN_HUNG = """
import ctypes, sys
from rclpy.node import Node
from afm_ros.nodes.runtime import run_node

def hung_destroy(self):
    libc, mutex = ctypes.PyDLL(None), ctypes.create_string_buffer(64)
    libc.pthread_mutex_lock(mutex)
    libc.pthread_mutex_lock(mutex)  # as a Fast DDS writer's deletion hung, the GIL held

Node.destroy_node = hung_destroy

class Done:
    def __init__(self, node):
        pass

    def run(self):
        return 0

sys.exit(run_node('done_node', Done, sys.argv))
"""


def test_a_node_hung_in_its_dds_teardown_after_its_work_counts_its_reported_exit(tmp_path):
    """
    A workcell run failed once: trajectory_node, done and flushed, hung in destroy_publisher.

    Its work was done and acknowledged (``teardown: exit N``), so the launcher's monitor
    stops waiting for it STOP_TIMEOUT after that line, and the kill returns N, flagged; a
    node killed before the line still returns -SIGKILL (the test above).
    """
    import queue

    from afm_ros.processes import monitor, Process, STACK_DUMP_WAIT, STOP_TIMEOUT
    lines = queue.Queue()
    proc = Process('done_node', [sys.executable, '-c', TEARDOWN_HUNG], ros_test_env(13),
                   tmp_path, lines)
    with _killed_at_exit(proc):
        start = time.monotonic()
        failed = monitor({'done_node': proc}, lines, True, finisher='done_node')
        waited = time.monotonic() - proc.reported_at
        alive = proc.poll() is None
        rc = proc.stop(timeout=STACK_DUMP_WAIT + 2.0)
        took = time.monotonic() - start
    text = proc.log_path.read_text()
    assert 'teardown: exit 0' in text, text
    assert failed == [] and alive, text
    assert STOP_TIMEOUT <= waited < STOP_TIMEOUT + 2.0, waited
    assert proc.proc.returncode == -signal.SIGKILL, text
    assert rc == 0 and proc.exit_code == 0 and proc.killed_in_teardown, text
    assert 'in hung_destroy' in text, text  # the stacks of the SIGUSR1
    assert took < 60.0, took


def _executables() -> list[str]:
    source = (REPO_ROOT / 'setup.py').read_text()
    block = source[source.index('EXECUTABLES = {'):source.index('}', source.index(
        'EXECUTABLES = {'))]
    return re.findall(r"'(\w+)': 'afm_ros", block)


@pytest.mark.parametrize('name', _executables())
def test_every_executable_answers_help_without_starting_ros(name, tmp_path):
    """Issue 15 item 1: plant_node --help and trajectory_node --help started the node."""
    env = ros_test_env(10)
    env['ROS_LOG_DIR'] = str(tmp_path)
    proc = subprocess.run([str(executable(name)), '--help'], env=env, capture_output=True,
                          text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.lstrip().startswith('usage:'), proc.stdout
    assert list(tmp_path.iterdir()) == []  # rcl never initialised: no log file


@pytest.mark.parametrize('args, expected', [
    (['--ros-args', '--params-file', '/nonexistent.yaml'],
     'parameters file not found: /nonexistent.yaml'),
    (['--ros-args', '--params-file', '/bin/true'], 'parameters file /bin/true is not UTF-8'),
    (['--ros-args', '--params-file', 'BAD'], 'is not valid YAML at line 3'),
    (['--ros-args', '-p', 'oops'], 'ROS arguments rejected: Failed to parse ROS arguments: '
     "Couldn't parse parameter override rule: '-p oops'"),
    (['--frobnicate'], 'unrecognized arguments: --frobnicate'),
])
def test_bad_node_arguments_are_a_clean_error(tmp_path, args, expected):
    """Issue 16 item 13: an RCLError traceback, or an unknown argument silently ignored."""
    bad = tmp_path / 'bad.yaml'
    bad.write_text('/**:\n  ros__parameters: [1\n')
    args = [str(bad) if a == 'BAD' else a for a in args]
    for node in ('plant_node', 'trajectory_node'):
        proc = subprocess.run([str(executable(node))] + args, env=ros_test_env(10),
                              capture_output=True, text=True, timeout=60)
        assert proc.returncode == 2, (node, proc.stderr)
        assert expected.replace('BAD', str(bad)) in proc.stderr, (node, proc.stderr)
        assert 'Traceback' not in proc.stderr, proc.stderr


@pytest.mark.parametrize('args, expected', [
    (['--domain-id', '-1'], '-1 is out of range: ROS 2 domain IDs are 0-232'),
    (['--domain-id', '500'], '500 is out of range'),
    (['--name', '../../x'], "'../../x' is not a run name"),
    (['--name', '/abs/x'], "'/abs/x' is not a run name"),
    (['--discovery', 'everywhere'], "invalid choice: 'everywhere'"),
])
def test_bad_launcher_arguments_are_rejected_before_anything_starts(
        tmp_path, args, expected):
    """Issue 16 items 12 and 15: domain 0 or a half-started run; a bag outside --bag-dir."""
    bags = tmp_path / 'bags'
    proc = subprocess.run([str(executable('workcell')), '--bag-dir', str(bags), *args],
                          env=ros_test_env(10), capture_output=True, text=True, timeout=60,
                          cwd=tmp_path)
    assert proc.returncode == 2, proc.stderr
    assert expected in proc.stderr, proc.stderr
    assert 'Traceback' not in proc.stderr
    assert not bags.exists() and sorted(p.name for p in tmp_path.iterdir()) == []


def test_domains_beyond_101_warn_and_the_safe_ranges_pass():
    from afm_ros.isolation import check_domain_id
    assert check_domain_id(0) is None and check_domain_id(101) is None
    assert check_domain_id(215) is None and check_domain_id(232) is None
    assert 'ephemeral' in check_domain_id(150)
    for bad in (-1, 233, 500):
        with pytest.raises(ValueError, match='out of range'):
            check_domain_id(bad)


def test_run_environment_isolates_whatever_the_caller_set(monkeypatch, tmp_path):
    """Issue 16 item 8: the caller's SUBNET range and static peers passed through."""
    from afm_ros.launcher import run_environment
    monkeypatch.setenv('ROS_DOMAIN_ID', '0')
    monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'SUBNET')
    monkeypatch.setenv('ROS_STATIC_PEERS', '192.0.2.1')
    monkeypatch.setenv('ROS_LOCALHOST_ONLY', '0')
    env = run_environment(217, tmp_path)
    assert env['ROS_DOMAIN_ID'] == '217'
    assert env['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST'
    assert 'ROS_STATIC_PEERS' not in env and 'ROS_LOCALHOST_ONLY' not in env
    assert env['ROS_LOG_DIR'] == str(tmp_path.resolve())
    wide = run_environment(217, tmp_path, discovery='subnet', static_peers='192.0.2.7')
    assert wide['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'SUBNET'
    assert wide['ROS_STATIC_PEERS'] == '192.0.2.7'


def test_pick_domain_skips_a_domain_in_use_and_one_leased(tmp_path):
    from afm_ros.isolation import domain_in_use, domain_ports, pick_domain
    candidates = (230, 231, 232)
    busy = [c for c in candidates if domain_in_use(c)]
    free = [c for c in candidates if c not in busy]
    if len(free) < 2:
        pytest.skip(f'domains {busy} in use on this machine')
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(('127.0.0.1', domain_ports(free[0]).start + 11))  # a participant's port
        assert domain_in_use(free[0])
        first, lease = pick_domain(tmp_path, candidates)
        assert first == free[1]
        try:
            # The lease excludes another launcher (an flock per open file) ...
            with pytest.raises(RuntimeError, match='no free ROS domain ID'):
                pick_domain(tmp_path, (first,))
        finally:
            lease.close()
    # ... until it is released.
    again, lease = pick_domain(tmp_path, (first,))
    lease.close()
    assert again == first


@pytest.mark.parametrize('failed, codes, stopped_by, expected', [
    ([], {'plant_node': 0}, None, (0, 'complete (7 of 9 periods)')),
    (['plant_node'], {'plant_node': 143}, None,
     (4, 'stopped early: plant_node got SIGTERM after 7 of 9 periods (exit 143; not sent by '
         'the launcher)')),
    (['plant_node'], {'plant_node': 3}, None,
     (3, 'watchdog: plant_node ended the run after 7 of 9 periods (exit 3)')),
    (['controller_node'], {'plant_node': 130, 'controller_node': 5}, None,
     (1, 'node failure: controller_node exited with 5 (failure) after 7 of 9 periods')),
    (['controller_node'], {'plant_node': 130, 'controller_node': -9}, None,
     (1, 'node failure: controller_node killed by SIGKILL after 7 of 9 periods (exit -9)')),
    (['controller_node'], {'plant_node': 130, 'controller_node': 0}, None,
     (1, 'node failure: controller_node exited before the run was done after 7 of 9 '
         'periods')),
    ([], {'plant_node': 130}, signal.SIGINT,
     (130, 'stopped early: the launcher got SIGINT after 7 of 9 periods; every node '
           'stopped')),
])
def test_the_run_ending_names_how_it_ended(tmp_path, failed, codes, stopped_by, expected):
    """The launcher's exit code and sentence for each way a run ends (issue 16 item 1)."""
    from types import SimpleNamespace

    from afm_ros.processes import run_ending
    (tmp_path / 'plant_node.log').write_text('progress 1 9\ncompleted 7 of 9 periods\n')
    procs = {name: SimpleNamespace(proc=SimpleNamespace(returncode=rc), exit_code=rc,
                                   log_path=tmp_path / f'{name}.log')
             for name, rc in codes.items()}
    assert run_ending(procs, failed, 'plant_node', stopped_by) == expected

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

"""The workcell end to end: real nodes in real processes, lockstep, launcher, watchdog."""
from pathlib import Path
import re
import subprocess
import sys
import time

import numpy as np
import pytest
from rosutil import executable, REPO_ROOT, ros_test_env, running
import yaml

from afm_ros.config import from_parameters, load_config, read_parameters_file
from afm_ros.embedded import run_embedded
from afm_ros.statuslines import parse, status_lines

pytestmark = [pytest.mark.ros, pytest.mark.timeout(600)]


def _launch(tmp_path: Path, domain: int, name: str, *extra: str) -> subprocess.CompletedProcess:
    env = ros_test_env(domain)
    return subprocess.run([str(executable('workcell')), '--bag-dir', str(tmp_path),
                           '--name', name, '--quiet', *extra], env=env, cwd=REPO_ROOT,
                          capture_output=True, text=True, timeout=400)


def _states(bag: Path) -> np.ndarray:
    from afm_ros.bag.record import record_from_bag
    record, _ = record_from_bag(bag)
    return np.asarray(record.state)


@pytest.fixture(scope='module')
def default_runs(tmp_path_factory):
    """Two launcher runs of the default scenario (determinism) in their own domains."""
    out = tmp_path_factory.mktemp('workcell')
    runs = [_launch(out, 81 + i, f'run{i}') for i in range(2)]
    return out, runs


def test_default_scenario_end_to_end(default_runs):
    out, runs = default_runs
    proc = runs[0]
    assert proc.returncode == 0, proc.stdout + proc.stderr
    bag = out / 'run0'
    assert (bag / 'metadata.yaml').is_file() and (bag / 'run0_0.mcap').is_file()
    meta = yaml.safe_load((bag / 'metadata.yaml').read_text())['rosbag2_bagfile_information']
    counts = {t['topic_metadata']['name']: t['message_count']
              for t in meta['topics_with_message_count']}
    n = load_config().scenario.n_ticks
    for topic in ('/tip_state', '/particle_state', '/interaction', '/clock'):
        assert counts[topic] == n + 1, (topic, counts)
    # The peers answer every tick they see, the final one included.
    for topic in ('/piezo_force', '/stage_velocity', '/height_setpoint'):
        assert counts[topic] in (n, n + 1), (topic, counts)
    # The plant's own count of what it published equals what the bag holds.
    published = status_lines((out / 'run0.logs' / 'plant_node.log').read_text(),
                             'published ', 'plant_node')[0]
    for item in published.split()[1:]:
        topic, value = item.split('=')
        assert counts[topic] == int(value), (topic, counts[topic], value)
    # The loop's summary: its long waits are part of its waiting, each over 5 ms.
    loop = [ln for ln in (out / 'run0.logs' / 'plant_node.log').read_text().splitlines()
            if 'lockstep loop done' in ln][0]
    match = re.search(r'waiting ([\d.]+) s, .* (\d+) waits over 5 ms, ([\d.]+) s in all, '
                      r'longest ([\d.]+) ms', loop)
    assert match, loop
    waiting, n_long, long_total, longest_ms = (float(v) for v in match.groups())
    assert 0 <= n_long <= n and long_total <= waiting + 1e-3, loop
    assert long_total >= n_long * 0.005 - 1e-3 and longest_ms * 1e-3 <= long_total + 1e-3, loop
    assert (longest_ms >= 5.0) == (n_long > 0), loop  # printed to 0.1 ms
    assert 'mean_velocity_ratio' in proc.stdout, proc.stdout
    report = out / 'run0.report'
    assert f'report: {report}' in proc.stdout
    expected = {'fig7_tracking.png', 'fig8_klq.png', 'fig9_jkr_depths.png',
                'stickslip_detail.png', 'metrics.json'}
    assert {p.name for p in report.iterdir()} >= expected


def test_two_runs_identical_and_equal_to_embedded(default_runs):
    out, runs = default_runs
    assert all(r.returncode == 0 for r in runs), [r.stderr for r in runs]
    first, second = _states(out / 'run0'), _states(out / 'run1')
    assert first.shape == second.shape
    assert np.array_equal(first, second)
    embedded = np.asarray(run_embedded(load_config()).state)
    assert first.shape == embedded.shape
    assert np.array_equal(first, embedded), np.abs(first - embedded).max(axis=0)


def test_the_recorders_bag_reads_the_same_by_columns(default_runs):
    from bagcheck import same_both_ways
    out, runs = default_runs
    assert runs[0].returncode == 0, runs[0].stderr
    rec = same_both_ways(out / 'run0')
    assert len(rec.t) == load_config().scenario.n_ticks + 1 and len(rec.diagnostics) > 0


def test_bad_params_file_fails_before_any_node_starts(tmp_path):
    raw = read_parameters_file(REPO_ROOT / 'config' / 'default.yaml')
    raw['plant']['particle']['raduis'] = raw['plant']['particle'].pop('radius')
    bad = tmp_path / 'bad.yaml'
    bad.write_text(yaml.safe_dump({'/**': {'ros__parameters': raw}}))
    proc = _launch(tmp_path, 84, 'bad', '--params', str(bad))
    assert proc.returncode == 2
    assert 'plant.particle.raduis' in proc.stderr
    assert not (tmp_path / 'bad').exists() and not (tmp_path / 'bad.logs').exists()


def test_unknown_controller_lists_choices(tmp_path):
    proc = _launch(tmp_path, 84, 'x', '--controller', 'nope')
    assert proc.returncode == 2
    assert 'nope' in proc.stderr and 'pid' in proc.stderr


def test_installed_node_rejects_a_misspelled_parameter(tmp_path):
    raw = read_parameters_file(REPO_ROOT / 'config' / 'default.yaml')
    raw['workcell']['watchdog_timout'] = 1.0
    bad = tmp_path / 'bad.yaml'
    bad.write_text(yaml.safe_dump({'/**': {'ros__parameters': raw}}))
    for node in ('plant_node', 'trajectory_node', 'controller_node'):
        proc = subprocess.run([str(executable(node)), '--ros-args', '--params-file', str(bad)],
                              env=ros_test_env(85), capture_output=True, text=True,
                              timeout=60)
        assert proc.returncode == 2, (node, proc.stderr)
        assert 'workcell.watchdog_timout' in proc.stderr, (node, proc.stderr)


@pytest.mark.parametrize('how, domain', [('kill_controller', 86), ('sigint_plant', 89)])
def test_run_stopped_midway_gives_clear_end_and_intact_bag(tmp_path, how, domain):
    """A killed controller (watchdog, exit 3) or a Ctrl-C to the plant (exit 130)."""
    from afm_ros.bag.reader import read_messages
    raw = read_parameters_file(REPO_ROOT / 'config' / 'default.yaml')
    raw['workcell']['watchdog_timeout'] = 3.0
    raw['workcell']['record'] = True
    from_parameters(raw)
    params = tmp_path / 'params.yaml'
    params.write_text(yaml.safe_dump({'/**': {'ros__parameters': raw}}))
    ros_args = ['--ros-args', '--params-file', str(params)]
    env = ros_test_env(domain)
    # The launcher's Fast DDS profile (0.5 s heartbeats), as a workcell run has it: with
    # Fast DDS's default 3 s heartbeat the acknowledgements the stopping plant waits for
    # (3 s at most) can come just too late, and the check below saw that once.
    env['FASTDDS_DEFAULT_PROFILES_FILE'] = str(REPO_ROOT / 'config' / 'fastdds.xml')
    bag = tmp_path / 'killed'
    logs = {n: open(tmp_path / f'{n}.log', 'w+') for n in
            ('recorder', 'trajectory', 'controller', 'plant')}
    with running([str(executable('recorder_node')), '--output', str(bag)] + ros_args, env,
                 stdout=logs['recorder'], stderr=subprocess.STDOUT) as recorder, \
            running([str(executable('trajectory_node'))] + ros_args, env,
                    stdout=logs['trajectory'], stderr=subprocess.STDOUT), \
            running([str(executable('controller_node'))] + ros_args, env,
                    stdout=logs['controller'], stderr=subprocess.STDOUT) as controller, \
            running([str(executable('plant_node'))] + ros_args, env,
                    stdout=logs['plant'], stderr=subprocess.STDOUT) as plant:
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            logs['plant'].seek(0)
            if 'progress ' in logs['plant'].read():  # the first period is done
                break
            time.sleep(0.05)
        else:
            pytest.fail('plant made no progress')
        if how == 'kill_controller':
            controller.kill()
        else:
            plant.send_signal(subprocess.signal.SIGINT)
        rc = plant.wait(timeout=60)
        logs['plant'].seek(0)
        text = logs['plant'].read()
        # Stopping, the plant waits (bounded) for its readers' acknowledgements: a dead
        # controller never gives them; with every reader alive all arrive.
        unacked = [ln for ln in text.splitlines() if 'before every reader acknowledged' in ln]
        if how == 'kill_controller':
            assert rc == 3, text
            assert 'watchdog' in text and '/piezo_force' in text, text
            assert len(unacked) == 1 and '/tip_state' in unacked[0], text
        else:
            # Stopped at its next wait, not inside a kernel; exit 128 + SIGINT: not "done".
            assert rc == 130, text
            assert 'Traceback' not in text, text
            assert unacked == [], text
        recorder.send_signal(subprocess.signal.SIGINT)
        recorder.wait(timeout=30)
    ticks = list(read_messages(bag, ['/tip_state']))
    done = int(re.search(r'completed (\d+) of 60 periods', text).group(1))
    assert 0 < done < 60, text
    # Logged by the stopping node (its context is still up then), as rcutils prints it.
    ending = [parse(ln) for ln in text.splitlines() if 'completed ' in ln]
    assert [(e.severity, e.name) for e in ending] == [('INFO', 'plant_node')], text
    assert status_lines(text, 'exit memory VmHWM=', 'plant_node'), text
    assert len(ticks) == done + 1  # t_0 and every completed period: nothing lost
    # The stream topics of every published tick too (the plant's worker sent them) ...
    for topic in ('/interaction', '/particle_pose', '/clock'):
        assert len(list(read_messages(bag, [topic]))) == len(ticks), topic
    # ... and a step table per completed period (a 60-period run keeps every period's).
    assert len(list(read_messages(bag, ['/plant/substeps']))) == done


def test_resimulate_from_bag_matches(default_runs, tmp_path):
    out, runs = default_runs
    proc = _launch(tmp_path, 87, 'again', '--from-bag', str(out / 'run0'))
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert 'states identical' in proc.stdout


def test_replay_drives_a_controller_and_records_its_commands(default_runs, tmp_path):
    """Issue 5, use 2: what would controller X have commanded on this run."""
    out, _ = default_runs
    same = _launch(tmp_path, 88, 'same', '--replay', str(out / 'run0'))
    assert same.returncode == 0, same.stdout + same.stderr
    assert 'commands identical' in same.stdout  # determinism through the bag
    other = _launch(tmp_path, 88, 'other', '--replay', str(out / 'run0'), '--controller', 'pid')
    assert other.returncode == 0, other.stdout + other.stderr
    n = load_config().scenario.n_ticks + 1
    assert f'replay: {n} commands for {n} ticks' in other.stdout
    assert 'identical' not in other.stdout


def test_missing_params_file_is_a_clear_error(tmp_path):
    proc = _launch(tmp_path, 84, 'x', '--params', str(tmp_path / 'nope.yaml'))
    assert proc.returncode == 2
    assert proc.stderr.startswith('error: parameters file not found:')
    assert 'Traceback' not in proc.stderr


def test_launcher_gives_nodes_the_fast_dds_profile_unless_the_user_set_one(monkeypatch):
    import xml.etree.ElementTree as ET

    from afm_ros.launcher import run_environment
    shipped = REPO_ROOT / 'config' / 'fastdds.xml'
    monkeypatch.delenv('FASTDDS_DEFAULT_PROFILES_FILE', raising=False)
    assert Path(run_environment(None)['FASTDDS_DEFAULT_PROFILES_FILE']) == shipped
    monkeypatch.setenv('FASTDDS_DEFAULT_PROFILES_FILE', '/elsewhere/mine.xml')
    assert run_environment(None)['FASTDDS_DEFAULT_PROFILES_FILE'] == '/elsewhere/mine.xml'
    # The profile Fast DDS reads: a default writer profile with a 0.5 s heartbeat.
    ns = {'dds': 'http://www.eprosima.com'}
    writer = ET.parse(shipped).getroot().find('dds:profiles/dds:data_writer', ns)
    assert writer.get('is_default_profile') == 'true'
    period = writer.find('dds:times/dds:heartbeat_period', ns)
    assert (period.find('dds:sec', ns).text, period.find('dds:nanosec', ns).text) == \
        ('0', '500000000')
    # ... and a default participant profile announcing itself every 0.5 s.
    participant = ET.parse(shipped).getroot().find('dds:profiles/dds:participant', ns)
    assert participant.get('is_default_profile') == 'true'
    lease = participant.find('dds:rtps/dds:builtin/dds:discovery_config/'
                             'dds:leaseAnnouncement', ns)
    assert (lease.find('dds:sec', ns).text, lease.find('dds:nanosec', ns).text) == \
        ('0', '500000000')


def test_help_lists_the_shipped_scenarios():
    from afm_ros.config import available_scenarios
    proc = subprocess.run([str(executable('workcell')), '--help'], env=ros_test_env(84),
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    names = available_scenarios()
    assert len(names) >= 3
    help_text = ' '.join(proc.stdout.split())  # argparse wraps the help lines
    for name in names:
        assert name in help_text, (name, proc.stdout)


def test_unknown_scenario_is_an_error_listing_the_available_ones(tmp_path):
    from afm_ros.config import available_scenarios
    proc = _launch(tmp_path, 84, 'x', '--scenario', 'nope')
    assert proc.returncode == 2
    assert "unknown scenario 'nope'" in proc.stderr
    for name in available_scenarios():
        assert name in proc.stderr, proc.stderr
    assert not (tmp_path / 'x').exists() and not (tmp_path / 'x.logs').exists()


_DUMP_NODE_CONFIG = """
import json, sys
import rclpy
from afm_ros.nodes.parameters import node_config
from afm_ros.nodes.runtime import make_node
rclpy.init(args=sys.argv)
node = make_node('plant_node')
print(json.dumps(node_config(node).raw, sort_keys=True))
node.destroy_node()
rclpy.shutdown()
"""


def test_scenario_reaches_every_node_as_the_launcher_merged_it(tmp_path):
    """`workcell --scenario`: base file, overlay, launcher settings; ROS merges them."""
    import json
    import sys

    from afm_ros.config import available_scenarios, scenario_path
    from afm_ros.launcher import parameters_args, parse_args, prepare
    for i, name in enumerate(available_scenarios()):
        raw, _, files, overrides = prepare(parse_args(['--scenario', name,
                                                       '--controller', 'pid']))
        assert files == [REPO_ROOT / 'config' / 'default.yaml', scenario_path(name)]
        log_dir = tmp_path / name
        log_dir.mkdir()
        args = parameters_args(log_dir, raw, files, overrides)
        assert args.count('--params-file') == 3
        # The effective parameters are written for the user: those the launcher validated.
        written = yaml.safe_load((log_dir / 'params.yaml').read_text())
        assert written == {'/**': {'ros__parameters': raw}}
        overlay = read_parameters_file(scenario_path(name))
        assert raw['scenario'] == {**read_parameters_file(files[0])['scenario'],
                                   **overlay['scenario']}
        assert raw['controller']['name'] == 'pid' and raw['workcell']['record'] is True
        # What a node receives from those files, merged by ROS itself.
        proc = subprocess.run([sys.executable, '-c', _DUMP_NODE_CONFIG, *args],
                              env=ros_test_env(84), capture_output=True, text=True,
                              timeout=120)
        assert proc.returncode == 0, proc.stderr
        got = json.loads(proc.stdout.strip().splitlines()[-1])
        assert got == json.loads(json.dumps(raw, sort_keys=True)), name


def test_scenario_excludes_a_bag_source(tmp_path):
    proc = _launch(tmp_path, 84, 'x', '--scenario', 'paper_0p5um_s', '--from-bag',
                   str(tmp_path))
    assert proc.returncode == 2
    assert '--scenario' in proc.stderr and 'Traceback' not in proc.stderr


def test_long_waits_summary_in_constant_memory():
    from afm_ros.timing import LongWaits
    waits = LongWaits()
    samples = [0.006, 0.02, 0.0075]
    for w in samples:
        waits.add(w)
    assert (waits.count, waits.longest) == (3, 0.02)
    assert waits.total == pytest.approx(sum(samples), rel=1e-15)
    assert len(vars(waits)) == 3
    assert waits.summary() == '3 waits over 5 ms, 0.034 s in all, longest 20.0 ms'


def test_loop_times_charge_each_interval_once(monkeypatch):
    from afm_ros import timing
    ticks = iter([10.0, 10.002, 10.012, 10.013, 10.0131])  # creation, then four charges
    monkeypatch.setattr(timing.time, 'perf_counter', lambda: next(ticks))
    times = timing.LoopTimes()
    times.charge('waiting')     # 2 ms: not a long wait
    times.charge('physics')     # 10 ms
    times.charge('waiting')     # 1 ms
    times.charge('publishing')  # 0.1 ms
    assert times.spent == pytest.approx({'waiting': 0.003, 'physics': 0.010,
                                         'publishing': 0.0001}, abs=1e-12)
    assert times.long_waits.count == 0  # a 10 ms interval outside 'waiting' is not a wait
    assert times.summary() == 'waiting 0.003 s, physics 0.010 s, publishing 0.000 s'


def test_memory_line_reads_proc_status(tmp_path):
    from afm_ros.nodes.background import memory_line
    status = tmp_path / 'status'
    status.write_text('Name:\tpython\nVmPeak:\t  900 kB\nVmHWM:\t  812 kB\n'
                      'VmRSS:\t  640 kB\n')
    assert memory_line(str(status)) == 'memory VmHWM=812 VmRSS=640'
    assert memory_line(str(tmp_path / 'missing')) == 'memory unavailable'
    own = re.fullmatch(r'memory VmHWM=(\d+) VmRSS=(\d+)', memory_line())
    assert own and int(own.group(1)) >= int(own.group(2)) > 0


def test_launcher_fails_a_run_whose_bag_lacks_published_messages(tmp_path, capsys):
    """The recorder starved longer than the writers' history: the run must not pass."""
    from afm_ros.bag.writer import BagWriter
    from afm_ros.runsummary import check_recorded
    bag = tmp_path / 'bag'
    with BagWriter(bag) as writer:
        writer.add_topic('/tip_state', 'sensor_msgs/msg/JointState')
        writer.add_topic('/clock', 'rosgraph_msgs/msg/Clock')
        for i in range(5):
            writer.write('/tip_state', b'\0' * 8, i, i)
            writer.write('/clock', b'\0' * 8, i, i)
    log = tmp_path / 'plant_node.log'
    log.write_text('published /clock=5 /tip_state=5\n')
    assert check_recorded(bag, log) == 0
    log.write_text('published /clock=5 /tip_state=7\n')
    assert check_recorded(bag, log) == 1
    assert '/tip_state 5 of 7' in capsys.readouterr().err
    log.write_text('completed 0 of 7 periods\n')
    assert check_recorded(bag, log) == 1
    # As the nodes log it (a composed process's log holds the controller's lines too).
    log.write_text('[INFO] [1766620000.000000001] [controller_node]: published /clock=9\n'
                   '[INFO] [1766620000.500000000] [plant_node]: published /clock=5 '
                   '/tip_state=5\n')
    assert check_recorded(bag, log) == 0


_PEAK_PROBE = """
import re, sys
import numpy as np
from afm_ros.nodes.background import memory_line, reset_peak_memory
def hwm():
    return int(re.match(r'memory VmHWM=(\\d+)', memory_line()).group(1))
block = np.ones(40_000_000 // 8)  # 40 MB resident (mmapped: above malloc's threshold)
peak = hwm()
del block  # returned to the kernel
assert reset_peak_memory()
print(peak, hwm())
assert not reset_peak_memory(sys.argv[1])
"""


def test_reset_peak_memory_makes_vmhwm_the_peak_since(tmp_path):
    # In a fresh interpreter: a long-lived test process (the whole suite) may hold freed
    # heap that a new block reuses, so its high-water mark need not move at all.
    result = subprocess.run([sys.executable, '-c', _PEAK_PROBE,
                             str(tmp_path / 'no' / 'clear_refs')],
                            capture_output=True, text=True, timeout=120, cwd=REPO_ROOT)
    assert result.returncode == 0, result.stderr
    peak, after = (int(v) for v in result.stdout.split())
    assert after < peak - 30_000  # kB: the freed block no longer counts

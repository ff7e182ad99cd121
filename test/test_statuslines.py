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
The status-line reader: rcutils' console prefix off, bare lines as they are.

Against hand-written lines in rcutils' default format (with and without the time, with
colour codes, ``{time_as_nanoseconds}``) and bare lines as the nodes printed them before;
and against what rcutils itself prints for a real node's logger (in a namespace), in the
environment the launcher gives its children, whatever format the caller's environment asks;
the launcher's progress display and run ending read the plant's lines only.
"""
import queue
import subprocess
import sys

import pytest
from rosutil import ros_test_env

from afm_ros.launcher import run_environment
from afm_ros.processes import monitor, plant_progress
from afm_ros.statuslines import (
    CONSOLE_FORMAT,
    LogLine,
    message,
    parse,
    status_lines,
    teardown_code,
)

DEFAULT = '[INFO] [1766620000.123456789] [plant_node]: published /clock=5 /tip_state=7'


def test_the_default_format_is_split_into_its_fields():
    assert parse(DEFAULT) == LogLine('published /clock=5 /tip_state=7', 'INFO',
                                     1766620000.123456789, 'plant_node')
    assert message(DEFAULT + '\n') == 'published /clock=5 /tip_state=7'
    warn = parse('[WARN] [1766620001.000000000] [cell1.player_node]: fewer than 2 '
                 'subscribers on /tip_state after 10 s; playing anyway')
    assert (warn.severity, warn.name) == ('WARN', 'cell1.player_node')
    assert warn.message.startswith('fewer than 2 subscribers')


def test_a_bare_line_is_its_own_message():
    for line in ('published /clock=5 /tip_state=7', 'progress 1000 60000', '',
                 'error: plant_node: parameters file not found: x.yaml',
                 '[not a severity] [plant_node]: text', '[INFO] no brackets after'):
        assert parse(line) == LogLine(line), line
        assert message(line) == line


def test_other_prefix_variants_and_colour_codes():
    no_time = parse('[ERROR] [plant_node]: watchdog: /piezo_force late')
    assert no_time == LogLine('watchdog: /piezo_force late', 'ERROR', None, 'plant_node')
    nanoseconds = parse('[INFO] [1766620000123456789] [plant_node]: ready memory VmHWM=1')
    assert nanoseconds.time == pytest.approx(1766620000.123456789, abs=1e-6)
    coloured = parse('\x1b[32m[INFO] [1766620000.5] [plant_node]: progress 1 9\x1b[0m')
    assert coloured == LogLine('progress 1 9', 'INFO', 1766620000.5, 'plant_node')
    # The message keeps whatever it holds after the prefix, brackets and colons included.
    assert message('[INFO] [1.0] [plant_node]: [x]: y: z') == '[x]: y: z'


def test_status_lines_in_order_and_by_node():
    text = '\n'.join([
        '[INFO] [1.0] [plant_node]: ready memory VmHWM=10 VmRSS=9',
        '[INFO] [1.1] [controller_node]: progress 5 5',  # a composed process's other node
        '[INFO] [1.2] [plant_node]: progress 1 9',
        'progress 5 9',  # an old log's bare line
        '[INFO] [1.3] [cell1.plant_node]: progress 9 9',
        '[INFO] [1.4] [not_plant_node]: progress 7 9',
        '[INFO] [1.5] [plant_node]: the progress is fine',
    ])
    assert status_lines(text, 'progress ') == [
        'progress 5 5', 'progress 1 9', 'progress 5 9', 'progress 9 9', 'progress 7 9']
    assert status_lines(text, 'progress ', 'plant_node') == [
        'progress 1 9', 'progress 5 9', 'progress 9 9']
    assert status_lines(text, 'published ') == []


_LOGGING = """
import rclpy
from rclpy.node import Node
rclpy.init()
node = Node('plant_node', namespace='/cell1')
node.get_logger().info('published /clock=5 /tip_state=7')
node.get_logger().warning('fewer than 2 subscribers')
node.destroy_node()
rclpy.shutdown()
"""


@pytest.mark.ros
@pytest.mark.parametrize('user_format', [None, '{message} ({file_name}:{line_number})',
                                         '{severity} {name}: {message}'])
def test_what_rcutils_prints_for_the_launchers_children_parses(tmp_path, monkeypatch,
                                                               user_format):
    """A real node's logger, in the environment the launcher builds (its format pinned)."""
    base = ros_test_env(114)
    for key, value in base.items():
        monkeypatch.setenv(key, value)
    if user_format is None:
        monkeypatch.delenv('RCUTILS_CONSOLE_OUTPUT_FORMAT', raising=False)
    else:
        monkeypatch.setenv('RCUTILS_CONSOLE_OUTPUT_FORMAT', user_format)
    env = run_environment(None, tmp_path)
    assert env['RCUTILS_CONSOLE_OUTPUT_FORMAT'] == CONSOLE_FORMAT
    result = subprocess.run([sys.executable, '-c', _LOGGING], env=env, capture_output=True,
                            text=True, timeout=60)
    assert result.returncode == 0, result.stderr
    # rcutils writes every severity to stderr (the launcher merges it into the node's log).
    lines = [parse(ln) for ln in result.stderr.splitlines()]
    assert [(e.severity, e.name, e.message) for e in lines] == [
        ('INFO', 'cell1.plant_node', 'published /clock=5 /tip_state=7'),
        ('WARN', 'cell1.plant_node', 'fewer than 2 subscribers')], result.stderr
    assert all(e.is_from('plant_node') and e.time > 1.6e9 for e in lines)
    assert status_lines(result.stderr, 'published ', 'plant_node') == [
        'published /clock=5 /tip_state=7']


class _Done:
    """A finished process for :func:`monitor` (exit 0 once the queue is read)."""

    def __init__(self, lines):
        self.lines = lines
        self.reported_at = None  # no ``teardown: exit N`` line (Process)

    def poll(self):
        return 0 if self.lines.empty() else None


def test_the_launcher_shows_the_plants_progress_and_reads_its_periods(tmp_path, capsys):
    lines = queue.Queue()
    for name, line in [
            ('plant_node', '[INFO] [1.0] [controller_node]: progress 60000 60000'),
            ('recorder_node', 'progress 60000 60000'),
            ('plant_node', '[INFO] [1.1] [plant_node]: progress 1000 60000'),
            ('plant_node', 'progress 30000 60000'),
            ('plant_node', '[INFO] [1.2] [cell1.plant_node]: progress 60000 60000')]:
        lines.put((name, line))
    assert monitor({'plant_node': _Done(lines)}, lines, quiet=False) == []
    shown = capsys.readouterr().out.splitlines()
    assert [ln.split('(')[1] for ln in shown] == ['  1 %)', ' 50 %)', '100 %)'], shown
    log = tmp_path / 'plant_node.log'
    log.write_text('[INFO] [1.0] [plant_node]: completed 7 of 9 periods\n'
                   '[INFO] [1.1] [controller_node]: completed 9 of 9 periods\n')
    assert plant_progress(log) == '7 of 9'
    log.write_text('completed 8 of 9 periods\n')  # an old log
    assert plant_progress(log) == '8 of 9'


def test_the_teardown_line_gives_the_code_the_node_reports():
    assert teardown_code('[INFO] [1735000000.1] [cell1.trajectory_node]: teardown: exit 130'
                         '\n') == 130
    assert teardown_code('teardown: exit 0') == 0  # a bare line
    for other in ('[INFO] [1.0] [plant_node]: teardown: exit', 'teardown: exit soon',
                  '[INFO] [1.0] [plant_node]: exit memory 12 MiB', 'my teardown: exit 3'):
        assert teardown_code(other) is None, other

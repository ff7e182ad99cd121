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
Bag integrity as every reader sees it: files confined to the bag folder, counts checked.

Issue 16 items 16 and 17: a ``metadata.yaml`` that names a file outside its folder, or
counts other messages than the data holds (per topic or in total), is rejected by the
reader layer that ``afm_bag info``, the player, the re-simulation, the replay and the
report all go through; a corrupt chunk is found (and named) before a bag is used.
"""
import os
from pathlib import Path
import subprocess
import sys
import time

import numpy as np
import pytest
from rclpy.serialization import serialize_message
from rosgraph_msgs.msg import Clock
import rosutil
from sensor_msgs.msg import JointState
from test_bag_errors import _flip, assert_clean_error, make_bag, run_cli
import yaml

from afm_ros import runsummary
from afm_ros.bag import BagError, reader
from afm_ros.bag.decode import decode
from afm_ros.bag.order import ROOM, StampOrder
from afm_ros.bag.writer import BagWriter
from afm_ros.config import default_config_path, read_parameters_file
from afm_ros.topics import channel_names

#: Every path into a bag's messages; each must apply the same checks.
READERS = {
    'bag_info': reader.bag_info,
    'verify': reader.verify,
    'read_messages': lambda p: list(reader.read_messages(p)),
    'decode': lambda p: list(decode(p)),
    'topics': reader.topics,
    'time_range': reader.time_range,
    'read_config': reader.read_config,
}


def _edit_metadata(folder: Path, change) -> None:
    meta = yaml.safe_load((folder / 'metadata.yaml').read_text())
    change(meta['rosbag2_bagfile_information'])
    (folder / 'metadata.yaml').write_text(yaml.safe_dump(meta, sort_keys=False))


@pytest.fixture
def outside(tmp_path):
    """Return (tmp, bag): two bags, the first to be pointed at the other's file."""
    make_bag(tmp_path / 'other', n=50)
    bag = make_bag(tmp_path / 'bag', n=50)
    return tmp_path, bag


@pytest.mark.parametrize('entry', ['../other/other_0.mcap', 'ABSOLUTE', 'link_0.mcap'])
@pytest.mark.parametrize('name', sorted(READERS))
def test_files_outside_the_bag_folder_are_rejected_by_every_reader(outside, entry, name):
    tmp, bag = outside
    target = tmp / 'other' / 'other_0.mcap'
    if entry == 'ABSOLUTE':
        entry = str(target)
    elif entry == 'link_0.mcap':
        (bag / entry).symlink_to(target)
    _edit_metadata(bag, lambda m: m.update(relative_file_paths=[entry]))
    with pytest.raises(BagError, match='outside the bag folder|inside the bag folder'):
        READERS[name](bag)


def test_files_outside_the_bag_folder_cli_and_player(outside):
    _, bag = outside
    _edit_metadata(bag, lambda m: m.update(relative_file_paths=['../other/other_0.mcap']))
    assert_clean_error(run_cli('info', bag), 'inside the bag folder')
    env = dict(os.environ, PYTHONPATH=rosutil.python_path(os.environ.get('PYTHONPATH')))
    result = subprocess.run([sys.executable, '-m', 'afm_ros.nodes.player_node', str(bag),
                             '--rate', '0'], capture_output=True, text=True, env=env,
                            timeout=60)
    assert_clean_error(result, 'inside the bag folder')


def test_a_file_inside_a_subfolder_is_fine(tmp_path):
    bag = make_bag(tmp_path / 'bag', n=20)
    (bag / 'data').mkdir()
    (bag / 'bag_0.mcap').rename(bag / 'data' / 'bag_0.mcap')
    _edit_metadata(bag, lambda m: m.update(relative_file_paths=['data/bag_0.mcap']))
    for name, read in READERS.items():
        read(bag)  # none raises
    assert len(list(reader.read_messages(bag))) == 20


def _wrong_total(meta):
    meta['message_count'] += 1


def _wrong_topic(meta):
    meta['topics_with_message_count'][0]['message_count'] -= 1


def _missing_topic(meta):
    meta['topics_with_message_count'] = []
    meta['message_count'] = 0


@pytest.mark.parametrize('change', [_wrong_total, _wrong_topic, _missing_topic])
@pytest.mark.parametrize('name', ['bag_info', 'verify', 'read_messages', 'decode'])
def test_wrong_counts_in_metadata_are_rejected_by_every_message_reader(tmp_path, change,
                                                                       name):
    bag = make_bag(tmp_path / 'bag', n=30)
    READERS[name](bag)  # fine before
    _edit_metadata(bag, change)
    with pytest.raises(BagError, match='inconsistent: metadata.yaml says'):
        READERS[name](bag)


def test_wrong_total_cli(tmp_path):
    bag = make_bag(tmp_path / 'bag', n=30)
    _edit_metadata(bag, _wrong_total)
    assert_clean_error(run_cli('info', bag), 'says 31 messages in total')


def test_verify_names_the_corrupt_chunk_before_any_use(tmp_path):
    bag = make_bag(tmp_path / 'bag', n=300)
    file = bag / 'bag_0.mcap'
    data = file.read_bytes()
    file.write_bytes(_flip(data, len(data) // 3))
    with pytest.raises(BagError, match=r'bag_0.mcap is corrupt in chunk \d+ of \d+ \(byte '):
        reader.verify(bag)
    # Cheap readers (summary only) do not see it; verify is what a source bag goes through.
    assert reader.topics(bag) == {'/clock': 'rosgraph_msgs/msg/Clock'}


def test_stamp_order_keeps_receive_times_in_order_and_moves_only_late_samples():
    order = StampOrder()
    # Ticks 0..29, 10 us of receive time apart; ticks 5 and 6 repaired late, after tick 14.
    arrivals = [k for k in range(15) if k not in (5, 6)] + [5, 6] + list(range(15, 30))
    logs = {}
    for n, k in enumerate(arrivals):
        logs[k] = order.log_time('/tip_state', k * 1000, 10_000 * n)
    assert order.moved == 2
    for k in set(range(30)) - {5, 6}:
        assert logs[k] == 10_000 * arrivals.index(k)  # untouched: the receive time
    # The late ones go right after their predecessor (tick 4), before tick 7.
    assert (logs[5], logs[6]) == (logs[4] + 1, logs[4] + 2)
    assert logs[6] < logs[7]
    assert [logs[k] for k in range(30)] == sorted(logs.values())


def test_stamp_order_is_per_topic_and_never_decreases():
    rng = np.random.default_rng(3)
    order = StampOrder(history=50)
    for topic in ('/a', '/b'):
        stamps = np.arange(400)
        # Local shuffles (a late sample within 12 places), receive times increasing; a
        # topic's first sample comes first.
        for start in range(1, 400, 12):
            rng.shuffle(stamps[start:start + 12])
        pairs = [(int(s), order.log_time(topic, int(s), 1000 * n)) for n, s in
                 enumerate(stamps)]
        by_log = [s for s, _ in sorted(pairs, key=lambda p: (p[1], p[0]))]
        assert by_log == sorted(by_log), topic
    # Equal stamps (a duplicate) are allowed an equal log time, not a smaller one.
    assert order.log_time('/c', 5, 100) == 100
    assert order.log_time('/c', 5, 90) == 100


def test_stamp_order_logs_a_late_sample_not_before_it_was_sent():
    order = StampOrder()
    assert order.log_time('/t', 1, 100) == 100
    assert order.log_time('/t', 3, 500) == 500
    assert order.log_time('/t', 2, 900, sent_ns=300) == 300  # sent at 300: room until 499
    assert order.log_time('/t', 0, 950, sent_ns=10) == 10  # before 1's 100, when sent
    assert order.log_time('/t', -1, 990) == 9 - ROOM  # no predecessor: room for more


def _source_bag(path: Path) -> Path:
    """Write a bag storing the default run configuration, as the launcher does: 100 ticks."""
    raw = read_parameters_file(default_config_path())
    config = {'controller': raw['controller']['name'],
              'parameters': {'/**': {'ros__parameters': raw}}}
    with BagWriter(path, config=config, chunk_size=1024) as writer:
        writer.add_topic('/clock', 'rosgraph_msgs/msg/Clock')
        for topic in ('/tip_state', '/particle_state'):
            writer.add_topic(topic, 'sensor_msgs/msg/JointState')
        for i in range(100):
            log = 10**9 + i * 10**6
            msg = Clock()
            msg.clock.nanosec = 1000 * i
            writer.write('/clock', serialize_message(msg), log, log)
            for topic in ('/tip_state', '/particle_state'):
                names = channel_names(topic)
                state = JointState(name=list(names), position=[1e-9 * i] * len(names),
                                   velocity=[0.0] * len(names), effort=[0.0] * len(names))
                state.header.stamp.nanosec = 1000 * i
                writer.write(topic, serialize_message(state), log + 1, log + 1)
    return path


@pytest.mark.ros
@pytest.mark.parametrize('flag', ['--from-bag', '--replay'])
def test_workcell_rejects_a_corrupt_source_bag_before_running(tmp_path, flag):
    bag = _source_bag(tmp_path / 'src')
    file = bag / 'src_0.mcap'
    data = file.read_bytes()
    file.write_bytes(_flip(data, len(data) // 2))
    start = time.monotonic()
    env = rosutil.ros_test_env(104)
    result = subprocess.run([str(rosutil.EXECUTABLE_DIR / 'workcell'), flag, str(bag),
                             '--bag-dir', str(tmp_path / 'out'), '--name', 'r',
                             '--no-report', '--quiet'],
                            env=env, capture_output=True, text=True, timeout=120)
    assert result.returncode == 2, result.stdout + result.stderr
    assert 'src_0.mcap is corrupt in chunk' in result.stderr
    assert 'Traceback' not in result.stderr + result.stdout
    assert not (tmp_path / 'out' / 'r').exists()  # nothing ran, nothing recorded
    assert time.monotonic() - start < 30


@pytest.mark.parametrize('check', ['compare_runs', 'compare_commands'])
def test_run_checks_report_a_damaged_source_bag_without_a_traceback(tmp_path, check, capsys):
    good = _source_bag(tmp_path / 'good')
    bad = _source_bag(tmp_path / 'bad')
    file = bad / 'bad_0.mcap'
    data = file.read_bytes()
    file.write_bytes(_flip(data, len(data) // 2))
    assert getattr(runsummary, check)(bad, good) == 1
    err = capsys.readouterr().err
    assert err.startswith('error: ') and 'bad_0.mcap is corrupt' in err, err

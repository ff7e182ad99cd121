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
Bad input to the bag tools: a clear ``error:``, a non-zero exit, no traceback, input intact.

Each case runs the real command line (``python -m afm_ros.bag.cli``) in a subprocess, and
the library call behind it must raise :class:`afm_ros.bag.BagError` (never another type).
"""
import hashlib
import os
from pathlib import Path
import subprocess
import sys

import pytest
from rclpy.serialization import serialize_message
from rosgraph_msgs.msg import Clock
import rosutil
import yaml

from afm_ros.bag import BagError, reader
from afm_ros.bag.recover import recover
from afm_ros.bag.writer import BagWriter


def make_bag(path: Path, n: int = 300) -> Path:
    """Write a small valid bag with many chunks."""
    with BagWriter(path, config={'controller': 'pid'}, chunk_size=1024) as writer:
        writer.add_topic('/clock', 'rosgraph_msgs/msg/Clock')
        for i in range(n):
            msg = Clock()
            msg.clock.sec = i
            writer.write('/clock', serialize_message(msg), 10**9 + i * 10**6, 10**9 + i)
    return path


def digest(path: Path) -> str:
    """Return a hash of a file or of every file under a folder (names and bytes)."""
    sha = hashlib.sha256()
    if path.exists():
        for file in [path] if path.is_file() else sorted(path.rglob('*')):
            if file.is_file():
                sha.update(str(file.relative_to(path.parent)).encode() + file.read_bytes())
    return sha.hexdigest()


def run_cli(*args: object) -> subprocess.CompletedProcess:
    env = dict(os.environ, PYTHONPATH=rosutil.python_path(os.environ.get('PYTHONPATH')))
    return subprocess.run([sys.executable, '-m', 'afm_ros.bag.cli', *map(str, args)],
                          capture_output=True, text=True, env=env, timeout=60)


def assert_clean_error(result: subprocess.CompletedProcess, needle: str) -> None:
    assert result.returncode != 0
    assert result.stderr.startswith('error: '), result.stderr
    assert needle in result.stderr, result.stderr
    assert 'Traceback' not in result.stderr + result.stdout


def _flip(data: bytes, offset: int) -> bytes:
    damaged = bytearray(data)
    damaged[offset] ^= 0xFF
    return bytes(damaged)


def _truncated_folder(tmp: Path, good: Path) -> Path:
    folder = tmp / 'cut_bag'
    folder.mkdir()
    data = (good / 'good_0.mcap').read_bytes()
    (folder / 'cut_bag_0.mcap').write_bytes(data[:len(data) // 2])
    meta = (good / 'metadata.yaml').read_text().replace('good_0.mcap', 'cut_bag_0.mcap')
    (folder / 'metadata.yaml').write_text(meta)
    return folder


def _case(name: str, tmp: Path, good: Path) -> tuple[Path, str]:
    """Return (path, expected words in the error) of one bad input."""
    data = (good / 'good_0.mcap').read_bytes()
    if name == 'missing':
        return tmp / 'nowhere', 'no such file or folder'
    if name == 'empty_folder':
        (tmp / 'empty').mkdir()
        return tmp / 'empty', 'is not a bag'
    if name == 'folder_of_other_files':
        (tmp / 'other').mkdir()
        (tmp / 'other' / 'notes.txt').write_text('hello')
        return tmp / 'other', 'is not a bag'
    if name == 'not_mcap':
        (tmp / 'fake.mcap').write_bytes(b'this is not an mcap file at all, sorry' * 4)
        return tmp / 'fake.mcap', 'not an MCAP file'
    if name == 'garbage_metadata':
        (tmp / 'gm').mkdir()
        (tmp / 'gm' / 'metadata.yaml').write_text('{{{ not yaml')
        return tmp / 'gm', 'not a rosbag2 metadata file'
    if name == 'sqlite_bag':
        (tmp / 'sq').mkdir()
        (tmp / 'sq' / 'metadata.yaml').write_text(yaml.safe_dump(
            {'rosbag2_bagfile_information': {'storage_identifier': 'sqlite3'}}))
        return tmp / 'sq', 'only mcap bags'
    if name == 'truncated_file':
        (tmp / 'cut.mcap').write_bytes(data[:len(data) * 2 // 3])
        return tmp / 'cut.mcap', 'truncated or unfinished'
    if name == 'truncated_bag_folder':
        return _truncated_folder(tmp, good), 'truncated or unfinished'
    if name == 'corrupt_chunk':
        (tmp / 'bad.mcap').write_bytes(_flip(data, len(data) // 3))
        return tmp / 'bad.mcap', 'corrupt'
    if name == 'corrupt_summary':
        (tmp / 'bads.mcap').write_bytes(_flip(data, len(data) - 120))
        return tmp / 'bads.mcap', 'corrupt'
    if name == 'inconsistent_metadata':
        folder = tmp / 'inc'
        folder.mkdir()
        (folder / 'good_0.mcap').write_bytes(data)
        meta = yaml.safe_load((good / 'metadata.yaml').read_text())
        meta['rosbag2_bagfile_information']['topics_with_message_count'][0][
            'message_count'] = 301
        (folder / 'metadata.yaml').write_text(yaml.safe_dump(meta))
        return folder, 'inconsistent'
    raise AssertionError(name)


CASES = ['missing', 'empty_folder', 'folder_of_other_files', 'not_mcap', 'garbage_metadata',
         'sqlite_bag', 'truncated_file', 'truncated_bag_folder', 'corrupt_chunk',
         'corrupt_summary', 'inconsistent_metadata']


@pytest.fixture
def good(tmp_path):
    return make_bag(tmp_path / 'good')


@pytest.mark.parametrize('name', CASES)
def test_info_rejects_bad_input_cleanly(name, tmp_path, good):
    path, needle = _case(name, tmp_path, good)
    before = digest(path)
    assert_clean_error(run_cli('info', path), needle)
    with pytest.raises(BagError, match=needle):
        reader.bag_info(path)
    assert digest(path) == before


@pytest.mark.parametrize('name', ['corrupt_chunk', 'truncated_file', 'missing'])
def test_read_messages_raises_bag_error(name, tmp_path, good):
    path, needle = _case(name, tmp_path, good)
    with pytest.raises(BagError, match=needle):
        list(reader.read_messages(path))


@pytest.mark.parametrize('name', ['missing', 'empty_folder', 'folder_of_other_files',
                                  'not_mcap', 'garbage_metadata', 'sqlite_bag'])
def test_recover_rejects_what_is_not_a_bag(name, tmp_path, good):
    path, needle = _case(name, tmp_path, good)
    before = digest(path)
    assert_clean_error(run_cli('recover', path, tmp_path / 'out'), needle)
    assert not (tmp_path / 'out').exists()
    assert digest(path) == before


@pytest.mark.parametrize('name', ['truncated_file', 'truncated_bag_folder', 'corrupt_chunk'])
def test_recover_rescues_damaged_input_without_touching_it(name, tmp_path, good):
    path, _ = _case(name, tmp_path, good)
    before = digest(path)
    result = run_cli('recover', path, tmp_path / 'out')
    assert result.returncode == 0, result.stderr
    assert 'Traceback' not in result.stderr
    assert digest(path) == before
    info = reader.bag_info(tmp_path / 'out')
    assert 0 < info.message_count < 300
    assert reader.read_config(tmp_path / 'out') == {'controller': 'pid'}


def test_unknown_topic(good):
    before = digest(good)
    assert_clean_error(run_cli('info', good, '--topics', '/nope'), 'unknown topic /nope')
    with pytest.raises(BagError, match='unknown topic /nope'):
        reader.read_messages(good, topics=['/clock', '/nope'])
    assert digest(good) == before
    result = run_cli('info', good, '--topics', '/clock')
    assert result.returncode == 0 and '/clock' in result.stdout and 'count: 300' in result.stdout


def test_recover_refuses_existing_or_nested_output(tmp_path, good):
    before = digest(good)
    (tmp_path / 'taken').mkdir()
    assert_clean_error(run_cli('recover', good, tmp_path / 'taken'), 'already exists')
    assert_clean_error(run_cli('recover', good, good / 'inside'), 'outside the input')
    assert digest(good) == before
    with pytest.raises(BagError):
        recover(good, good / 'inside')


def test_writer_refuses_existing_output_and_bad_options(tmp_path, good):
    before = digest(good)
    with pytest.raises(BagError, match='already exists'):
        BagWriter(good)
    with pytest.raises(BagError, match='unknown compression'):
        BagWriter(tmp_path / 'new', compression='lz5')
    assert digest(good) == before


def test_info_of_a_good_bag_prints_counts_and_config(good):
    result = run_cli('info', good)
    assert result.returncode == 0, result.stderr
    assert 'count: 300' in result.stdout
    assert 'rosgraph_msgs/msg/Clock' in result.stdout
    assert 'controller: pid' in result.stdout
    assert 'Duration:          0.299000000 s' in result.stdout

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
benchmarks/transport_floor.py, the lockstep's round trip alone, as real processes.

Only what the probe does, never how fast: every tick is answered and counted, the figures
are ordered, and both processes are gone afterwards without leaving Fast DDS segments.
"""
from pathlib import Path
import re
import sys

import pytest
from rosutil import REPO_ROOT, ros_test_env

sys.path.insert(0, str(REPO_ROOT / 'benchmarks'))
import transport_floor  # noqa: E402

pytestmark = [pytest.mark.ros, pytest.mark.timeout(180)]
SEGMENT = re.compile(r'^fastdds_[0-9a-f]{16}$')


def _probes() -> list[str]:
    found = []
    for proc in Path('/proc').iterdir():
        try:
            cmd = (proc / 'cmdline').read_bytes().replace(b'\0', b' ').decode()
        except OSError:
            continue
        if 'transport_floor.py' in cmd and '--role' in cmd:
            found.append(cmd)
    return found


def _segments() -> set[str]:
    return {p.name for p in Path('/dev/shm').iterdir() if SEGMENT.match(p.name)}


def _left_behind(before: set[str]) -> set[str]:
    """
    Return the segments created since ``before`` that no live process holds.

    /dev/shm is the machine's: a segment another process (another test run) created
    meanwhile is held, through the flock on its ``_el`` lock file, and is not the probe's.
    """
    from afm_ros.processes import _held
    shm = Path('/dev/shm')
    return {n for n in _segments() - before
            if not (shm / f'{n}_el').exists() or not _held(shm / f'{n}_el')}


def test_every_tick_is_answered_and_both_sides_stop():
    before = _segments()
    result = transport_floor.measure(25, 0.0005, ros_test_env(74))
    assert result['ticks'] == 25
    assert 0.0 < result['median'] <= result['p90']
    assert result['mean'] > 0.0 and 0 <= result['long'] <= 25
    assert _probes() == []
    assert _left_behind(before) == set()
    line = transport_floor.describe(result)
    assert line.startswith('round trip: median ') and 'over 25 ticks' in line


def test_one_process_floor_answers_every_tick_and_stops():
    """Both nodes in one process on one executor (the floor of ``workcell --compose``)."""
    before = _segments()
    result = transport_floor.measure(25, 0.0005, ros_test_env(75), one_process=True)
    assert result['ticks'] == 25
    assert 0.0 < result['median'] <= result['p90']
    assert result['mean'] > 0.0 and 0 <= result['long'] <= 25
    assert _probes() == []
    assert _left_behind(before) == set()


def test_the_typed_floor_answers_every_tick_and_stops():
    """``--typed``: message objects and typed subscriptions (the comparison in the README)."""
    before = _segments()
    result = transport_floor.measure(25, 0.0005, ros_test_env(76), typed=True)
    assert result['ticks'] == 25
    assert 0.0 < result['median'] <= result['p90']
    assert _probes() == []
    assert _left_behind(before) == set()

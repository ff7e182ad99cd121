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
The shipped Fast DDS profile's NACK suppression takes effect (benchmarks/publish_cost.py).

Real writer and reader processes. Counted, not timed: with Fast DDS's default NACK
suppression (0) every write to a reliable reader in another process wakes the writer's
event thread (1.0-1.8 context switches per publish measured). With the profile's 10 ms
the thread stays asleep (0.03-0.05). A profile whose element Fast DDS does not apply (a
misspelt tag, a wrong nesting: it ignores both) fails the first test.
"""
import sys
import xml.etree.ElementTree as ET

import pytest
from rosutil import REPO_ROOT, ros_test_env

sys.path.insert(0, str(REPO_ROOT / 'benchmarks'))
import publish_cost  # noqa: E402, I100  (after the path it is found on)

pytestmark = [pytest.mark.ros, pytest.mark.timeout(180)]
DOMAIN = 115
#: Publishes per run: enough for a rate, few enough for a few seconds.
TICKS = 400
#: Event-thread wakes per publish the shipped profile stays below (measured 0.02-0.05).
SHIPPED_BOUND = 0.3


def test_the_shipped_profile_keeps_the_event_thread_asleep():
    us, wakes = publish_cost.run_once(publish_cost.PROFILE, TICKS, 1e-4, 1,
                                      ros_test_env(DOMAIN))
    assert us > 0.0
    assert wakes < SHIPPED_BOUND, \
        f'{wakes:.2f} event-thread wakes per publish with the shipped profile'


def test_without_the_suppression_every_write_wakes_it(tmp_path):
    """
    The reference: the same run with the element removed wakes the thread per write.

    Both profiles in this test, back to back: without the element the thread wakes at
    least 5 times as often, and more often than the shipped profile's bound. (An absolute
    0.5 here failed once, at 0.45, in a full suite run on a fresh clone; three runs after
    it gave 1.00-1.08 against 0.02-0.03.)
    """
    profile = publish_cost.without_nack_suppression(str(tmp_path))
    tags = {element.tag.split('}')[-1] for element in ET.parse(profile).iter()}
    assert 'nack_supression_duration' not in tags and 'heartbeat_period' in tags
    _, wakes = publish_cost.run_once(profile, TICKS, 1e-4, 1, ros_test_env(DOMAIN))
    _, shipped = publish_cost.run_once(publish_cost.PROFILE, TICKS, 1e-4, 1,
                                       ros_test_env(DOMAIN))
    assert wakes > SHIPPED_BOUND and wakes >= 5 * max(shipped, 0.01), \
        f'{wakes:.2f} event-thread wakes per publish without the suppression, ' \
        f'{shipped:.2f} with it'

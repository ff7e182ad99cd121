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

"""The test helpers' isolation: two runs of the suite never share a ROS domain."""
import subprocess
import sys

import pytest
import rosutil


def test_a_second_run_leases_another_block_of_domains():
    mine = rosutil.run_domain(5)
    code = ('import sys; sys.path.insert(0, sys.argv[1]); import rosutil; '
            'print(rosutil.run_domain(5))')
    other = subprocess.run([sys.executable, '-c', code, str(rosutil.REPO_ROOT / 'test')],
                           capture_output=True, text=True, timeout=60, check=True)
    theirs = int(other.stdout)
    assert theirs != mine
    # The same test id in the other block (DOMAIN_BLOCKS).
    assert {mine, theirs} == {rosutil.DOMAIN_BLOCKS[0][5], rosutil.DOMAIN_BLOCKS[1][5]}
    assert 0 <= theirs <= rosutil.MAX_DOMAIN_ID
    assert rosutil.ros_test_env(5)['ROS_DOMAIN_ID'] == str(mine)


def test_a_lone_runs_domains_stay_outside_the_ephemeral_port_range():
    from afm_ros.isolation import check_domain_id
    first = rosutil.DOMAIN_BLOCKS[0]
    assert len(set(first)) == rosutil.DOMAIN_BLOCK
    assert [d for d in first if check_domain_id(d) is not None] == []
    assert set(first).isdisjoint(rosutil.DOMAIN_BLOCKS[1])


@pytest.mark.parametrize('bad', [-1, rosutil.DOMAIN_BLOCK, 1.5, True])
def test_out_of_block_domain_ids_are_refused(bad):
    with pytest.raises((TypeError, ValueError)):
        rosutil.run_domain(bad)

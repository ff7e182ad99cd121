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
    assert abs(theirs - mine) % rosutil.DOMAIN_BLOCK == 0
    assert 0 <= theirs <= rosutil.MAX_DOMAIN_ID
    assert rosutil.ros_test_env(5)['ROS_DOMAIN_ID'] == str(mine)


@pytest.mark.parametrize('bad', [-1, rosutil.DOMAIN_BLOCK, 1.5, True])
def test_out_of_block_domain_ids_are_refused(bad):
    with pytest.raises((TypeError, ValueError)):
        rosutil.run_domain(bad)

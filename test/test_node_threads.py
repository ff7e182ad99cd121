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

"""Node processes run numpy's BLAS on one thread unless the user chose otherwise."""
import os
from pathlib import Path
import subprocess
import sys

import pytest

from afm_ros.nodes import SINGLE_THREAD_POOLS

REPO_ROOT = Path(__file__).resolve().parents[1]

#: Import a node's module as its entry point does, run a BLAS product, count the threads.
PROBE = """
import os
{imports}
import numpy as np
a = np.random.default_rng(0).random((300, 300))
np.linalg.solve(a @ a, a[0])
print(len(os.listdir('/proc/self/task')))
"""


def _threads(imports: str, **pools: str) -> int:
    env = {k: v for k, v in os.environ.items() if k not in SINGLE_THREAD_POOLS}
    env.update(pools, PYTHONPATH=str(REPO_ROOT))
    out = subprocess.run([sys.executable, '-c', PROBE.format(imports=imports)], env=env,
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    return int(out.stdout)


@pytest.mark.skipif(not Path('/proc/self/task').is_dir(), reason='needs /proc')
def test_node_module_limits_blas_threads_and_keeps_a_user_choice():
    node = 'import afm_ros.nodes.controller_node'
    two = dict.fromkeys(SINGLE_THREAD_POOLS, '2')
    one = dict.fromkeys(SINGLE_THREAD_POOLS, '1')
    if _threads('', **two) <= _threads('', **one):
        pytest.skip("this numpy's BLAS starts no worker threads")
    assert _threads(node) == _threads(node, **one)
    assert _threads(node, **two) > _threads(node, **one)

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

"""ament_pep257, as ``colcon test`` runs it on a ROS 2 install (skipped without ament_lint)."""


from lint_targets import REPO_ROOT, TARGETS
import pytest


@pytest.mark.linter
@pytest.mark.pep257
def test_pep257():
    ament_pep257 = pytest.importorskip('ament_pep257.main', reason='needs ament_pep257 (ROS 2)')
    targets = [str(REPO_ROOT / name) for name in TARGETS if (REPO_ROOT / name).exists()]
    rc = ament_pep257.main(argv=targets)
    assert rc == 0, 'Found code style errors / warnings'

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
ament_copyright, as ``colcon test`` runs it on a ROS 2 install (skipped without ament_lint).

It wants a copyright notice and a license header in every source file.
"""

import re

from lint_targets import REPO_ROOT, TARGETS
import pytest


@pytest.mark.copyright
@pytest.mark.linter
def test_copyright():
    ament_copyright = pytest.importorskip('ament_copyright.main',
                                          reason='needs ament_copyright (ROS 2)')
    targets = [str(REPO_ROOT / name) for name in TARGETS if (REPO_ROOT / name).exists()]
    rc = ament_copyright.main(argv=targets)
    assert rc == 0, 'Found errors'


@pytest.mark.linter
def test_every_source_file_carries_the_license_header():
    """What ament_copyright checks, without it (it is not on PyPI): notice and Apache-2.0."""
    notice = re.compile(r'^# Copyright (\d{4})(-\d{4})? \S')
    license_lines = ('# Licensed under the Apache License, Version 2.0 (the "License");',
                     '#     http://www.apache.org/licenses/LICENSE-2.0')
    missing = []
    for name in TARGETS:
        path = REPO_ROOT / name
        files = [path] if path.is_file() else sorted(path.rglob('*.py'))
        for source in files:
            if '__pycache__' in source.parts:
                continue
            lines = source.read_text(encoding='utf-8').splitlines()
            if lines and lines[0].startswith('#!'):
                lines = lines[1:]
            head = lines[:15]
            if not (head and notice.match(head[0]) and all(line in head
                                                           for line in license_lines)):
                missing.append(str(source.relative_to(REPO_ROOT)))
    assert not missing, 'no copyright notice / Apache-2.0 header: ' + ', '.join(missing)
    assert 'Apache License' in (REPO_ROOT / 'LICENSE').read_text(encoding='utf-8')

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
ament_flake8, as ``colcon test`` runs it on a ROS 2 install (skipped without ament_lint).

One addition to ament's own configuration: ``application-import-names = afm_ros``, so that
flake8-import-order's 'google' style expects this package's imports in a group after the
third-party ones (the layout ruff's isort settings in pyproject.toml enforce).
"""

import configparser
from pathlib import Path

from lint_targets import REPO_ROOT, TARGETS
import pytest


@pytest.mark.flake8
@pytest.mark.linter
def test_flake8(tmp_path):
    ament_flake8 = pytest.importorskip('ament_flake8.main', reason='needs ament_flake8 (ROS 2)')
    ament_ini = Path(ament_flake8.__file__).parent / 'configuration' / 'ament_flake8.ini'
    config = configparser.ConfigParser()
    config.read(ament_ini, encoding='utf-8')
    config['flake8']['application-import-names'] = 'afm_ros'
    ini = tmp_path / 'flake8.ini'
    with ini.open('w', encoding='utf-8') as stream:
        config.write(stream)
    targets = [str(REPO_ROOT / name) for name in TARGETS if (REPO_ROOT / name).exists()]
    rc, errors = ament_flake8.main_with_errors(argv=['--config', str(ini), *targets])
    assert rc == 0, (
        f'Found {len(errors)} code style errors / warnings:\n' + '\n'.join(errors))

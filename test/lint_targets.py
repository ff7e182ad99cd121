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

"""The sources every linter of the suite checks: ruff, ament_flake8, ament_pep257, copyright."""
from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parents[1]
#: Every Python source of the repo, as ``colcon test``'s linters see the package.
TARGETS = ('afm_ros', 'test', 'benchmarks', 'scripts', 'setup.py')

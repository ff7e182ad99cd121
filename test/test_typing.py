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
Static types: mypy over the pure layers, configured in pyproject.toml (``[tool.mypy]``).

Runs wherever mypy is installed (requirements-dev.txt pins it; scripts/setup.sh installs
it). The checked set is the ``files`` list of the configuration; modules outside it are
followed for their types with their own errors silenced (an override), so a module joins
the check by moving from the override to ``files``.
"""

from pathlib import Path
import subprocess
import sys
import tomllib

import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]
CONFIG = REPO_ROOT / 'pyproject.toml'
#: The ROS edge: rclpy's, not checked here (test_layers.py keeps every other module pure).
ROS_EDGE = ('afm_ros/nodes', 'afm_ros/launcher.py')


def _pure_modules() -> list[str]:
    """Return every module of the package outside the ROS edge, as a repo-relative path."""
    paths = sorted((REPO_ROOT / 'afm_ros').rglob('*.py'))
    names = [path.relative_to(REPO_ROOT).as_posix() for path in paths]
    return [name for name in names if not name.startswith(ROS_EDGE)]


def _mypy(*args: str, cwd: Path = REPO_ROOT) -> subprocess.CompletedProcess:
    try:
        import mypy  # noqa: F401  (only to know whether it is installed)
    except ImportError:
        if Path(sys.prefix) == REPO_ROOT / '.venv':
            pytest.fail('mypy is missing from .venv; run `bash scripts/setup.sh --force`')
        pytest.skip('mypy is not installed (pip install -r requirements-dev.txt)')
    return subprocess.run([sys.executable, '-m', 'mypy', '--config-file', str(CONFIG), *args],
                          cwd=cwd, capture_output=True, text=True, timeout=600)


def _config() -> dict:
    return tomllib.loads(CONFIG.read_text(encoding='utf-8'))['tool']['mypy']


def test_checked_set_covers_the_pure_layers():
    config = _config()
    files = config['files']
    # Every pure module, listed itself or under a listed folder.
    uncovered = [name for name in _pure_modules()
                 if not any(name == f or name.startswith(f.rstrip('/') + '/') for f in files)]
    assert not uncovered, f'pure modules mypy does not check: {uncovered}'
    assert all((REPO_ROOT / name).exists() for name in files)
    assert config['disallow_untyped_defs'] and config['check_untyped_defs']
    # No module is both checked and silenced, and the ROS edge is never checked here.
    silenced = {name for override in config.get('overrides', [])
                if override.get('follow_imports') == 'silent' for name in override['module']}
    as_modules = {name.removesuffix('.py').replace('/', '.') for name in files}
    assert not {m for m in as_modules for s in silenced
                if m == s or (s.endswith('.*') and m.startswith(s[:-2]))}
    assert not any(name.startswith(('afm_ros/nodes', 'afm_ros/launcher')) for name in files)
    assert (REPO_ROOT / 'afm_ros' / 'py.typed').is_file()  # PEP 561: the package is typed


@pytest.mark.linter
def test_pure_layers_type_check():
    result = _mypy()
    assert result.returncode == 0 and 'Success: no issues found' in result.stdout, (
        'mypy found type errors in the checked set (pyproject.toml [tool.mypy] files):\n'
        f'{result.stdout}{result.stderr}')


BAD = """
import numpy as np

from afm_ros.control.pid import PidController
from afm_ros.control.smc import OptimalSmcController
from afm_ros.runrecord import RunRecord


def ticks(record: RunRecord) -> int:
    return record.t          # a Column, not an int


def untyped(x):             # no annotations: disallow_untyped_defs
    return x


def state(record: RunRecord) -> np.ndarray:
    return record.no_such_column


def kp(ctrl: PidController) -> str:
    return ctrl.gains.kp       # gains: PidParams, kp a float


def rho(ctrl: OptimalSmcController) -> float:
    return ctrl.gains.reaching_ratio   # the discrete SMC's gain, not the SMC's
"""


@pytest.mark.linter
def test_type_check_catches_errors(tmp_path):
    # The same configuration on a module with five errors must report each of them (it
    # checks the package's own types: RunRecord's columns are declared, and a controller's
    # gains are its own Params, not Any).
    probe = tmp_path / 'probe.py'
    probe.write_text(BAD, encoding='utf-8')
    result = _mypy('--cache-dir', str(tmp_path / 'cache'), str(probe))
    assert result.returncode == 1, result.stdout + result.stderr
    out = result.stdout
    assert 'Incompatible return value type (got "Column", expected "int")' in out, out
    assert 'Function is missing a type annotation' in out, out
    assert '"RunRecord" has no attribute "no_such_column"' in out, out
    assert 'Incompatible return value type (got "float", expected "str")' in out, out
    assert '"SmcParams" has no attribute "reaching_ratio"' in out, out

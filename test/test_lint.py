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
Lint with ruff, configured in pyproject.toml to reproduce ament's flake8 and pep257 checks.

Runs wherever ruff is installed (scripts/setup.sh installs it); ``colcon test`` on a ROS 2
install additionally runs the ament linters themselves (test_flake8.py, test_pep257.py).
"""

import json
from pathlib import Path
import subprocess
import sys

from lint_targets import REPO_ROOT, TARGETS
import pytest


def _ruff(*args: str, stdin: str | None = None) -> subprocess.CompletedProcess:
    try:
        import ruff  # noqa: F401  (only to know whether it is installed)
    except ImportError:
        if Path(sys.prefix) == REPO_ROOT / '.venv':
            pytest.fail('ruff is missing from .venv; run `bash scripts/setup.sh --force`')
        pytest.skip('ruff is not installed (pip install -r requirements-dev.txt)')
    return subprocess.run([sys.executable, '-m', 'ruff', *args], cwd=REPO_ROOT, input=stdin,
                          capture_output=True, text=True, timeout=120)


def _probe(source: str) -> set[str]:
    """Return the rule codes ruff reports for ``source`` as a module of the package."""
    result = _ruff('check', '--no-cache', '--output-format', 'json',
                   '--config', str(REPO_ROOT / 'pyproject.toml'),
                   '--stdin-filename', str(REPO_ROOT / 'afm_ros' / '_lint_probe.py'), '-',
                   stdin=source)
    assert result.returncode in (0, 1), result.stderr
    return {finding['code'] for finding in json.loads(result.stdout)}


@pytest.mark.linter
def test_ruff_clean():
    targets = [name for name in TARGETS if (REPO_ROOT / name).exists()]
    result = _ruff('check', '--output-format', 'full', *targets)
    returncode = result.returncode
    assert returncode == 0, (
        f'ruff found problems in {", ".join(targets)} (fix with '
        f'`.venv/bin/ruff check --fix {" ".join(targets)}` where it can):\n'
        f'{result.stdout}{result.stderr}')


GOOD = '''"""
Summary of a module, ament style.

More text.
"""

import os
import sys

import numpy as np

from afm_ros.topics import TOPICS


def area(radius: float) -> float:
    """Return the area of a disc (m^2) of ``radius`` (m)."""
    return np.pi * radius ** 2 + 0 * len(TOPICS) + 0 * len(os.sep + sys.platform)


def label(name: str) -> str:
    """
    Return a label.

    :param name: what to label.
    """
    return 'label: ' + name + "'quoted'"
'''


@pytest.mark.linter
def test_config_accepts_ament_style():
    assert _probe(GOOD) == set()


@pytest.mark.linter
@pytest.mark.parametrize('code, source', [
    # D213: ament_pep257 wants a multi-line summary on the line after the quotes.
    ('D213', '"""Summary on the first line.\n\nMore.\n"""\n'),
    # D400: the summary ends with a period (pep257).
    ('D400', '"""No period"""\n'),
    # Q000: flake8-quotes, single quotes inline.
    ('Q000', '"""Doc."""\n\nX = "double"\n'),
    # E501: 99 columns.
    ('E501', '"""Doc."""\n\nX = ' + repr('x' * 100) + '\n'),
    # E302 (a pycodestyle check ruff calls preview): two blank lines before a def.
    ('E302', '"""Doc."""\nX = 1\n\ndef f():\n    """Do."""\n'),
    # E231: whitespace after a comma.
    ('E231', '"""Doc."""\n\nX = (1,2)\n'),
    # F401: unused import.
    ('F401', '"""Doc."""\n\nimport os\n'),
    # I001, google order: stdlib first, then third party, plain and from-imports mixed.
    ('I001', '"""Doc."""\n\nimport numpy\nimport os\n\nX = (os, numpy)\n'),
    ('I001', '"""Doc."""\n\nimport os\nimport sys\nfrom os import path\n\nX = (os, sys, path)\n'),
    # ... and the application package last, in a group of its own.
    ('I001', '"""Doc."""\n\nfrom afm_ros import topics\nimport numpy\n\nX = (topics, numpy)\n'),
    # A002: flake8-builtins.
    ('A002', '"""Doc."""\n\n\ndef f(id):\n    """Do."""\n    return id\n'),
    # C416: flake8-comprehensions.
    ('C416', '"""Doc."""\n\nX = [x for x in range(3)]\n'),
])
def test_config_enforces(code, source):
    assert code in _probe(source)

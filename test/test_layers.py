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
The layering rule: only ``afm_ros/nodes/`` and ``afm_ros/launcher.py`` may touch ROS.

Every other module of the package (model, control, bag, parameters, topics, ...) is pure
Python + numpy/scipy: it must import no rclpy, no rosidl module and no message package,
neither directly nor through another module. Checked twice: statically, over every import
statement (also those inside functions), and by importing the pure modules in a fresh
interpreter and looking at ``sys.modules``. And the pure modules import no module that
imports them back (no import cycle, counting imports inside functions, not the
``if TYPE_CHECKING:`` ones).
"""

import ast
import json
import os
from pathlib import Path
import subprocess
import sys

import pytest

REPO_ROOT = Path(__file__).resolve().parents[1]
PACKAGE_DIR = REPO_ROOT / 'afm_ros'
# The ROS edge of the package: modules that may import ROS, and that pure modules must not
# import (they would pull ROS in).
EDGE = ('afm_ros.nodes', 'afm_ros.launcher')
SUBPACKAGES = ('afm_ros.model', 'afm_ros.control', 'afm_ros.bag')
ROS_TOP_LEVEL = {'rclpy', 'rosbag2_py', 'launch', 'launch_ros', 'ros2cli'}


def is_ros_module(name: str) -> bool:
    """Whether ``name`` is (part of) rclpy, rosidl or a ROS interface package."""
    top = name.split('.')[0]
    return (top in ROS_TOP_LEVEL or top.startswith('rosidl')
            or top.endswith(('_msgs', '_srvs', '_interfaces')))


def is_edge_module(name: str) -> bool:
    return any(name == edge or name.startswith(edge + '.') for edge in EDGE)


def module_name(path: Path) -> str:
    parts = list(path.relative_to(REPO_ROOT).with_suffix('').parts)
    if parts[-1] == '__init__':
        parts.pop()
    return '.'.join(parts)


def pure_modules() -> list[str]:
    """Return every module of the package outside the ROS edge, sorted."""
    names = []
    for path in sorted(PACKAGE_DIR.rglob('*.py')):
        if '__pycache__' in path.parts:
            continue
        name = module_name(path)
        if not is_edge_module(name):
            names.append(name)
    return names


def imported_names(source: str, module: str, is_package: bool) -> list[tuple[int, str]]:
    """Return (line, absolute module name) for every import in ``source``."""
    package = module if is_package else module.rpartition('.')[0]
    found = []
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.Import):
            found += [(node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                parts = package.split('.')
                base = '.'.join(parts[:len(parts) - node.level + 1])
                origin = f'{base}.{node.module}' if node.module else base
            else:
                origin = node.module or ''
            found.append((node.lineno, origin))
            # `from afm_ros import nodes` imports the module afm_ros.nodes.
            found += [(node.lineno, f'{origin}.{alias.name}') for alias in node.names]
    return found


def forbidden_imports(source: str, module: str, is_package: bool = False) -> list[str]:
    """Return 'line N: name' for each ROS or ROS-edge import in ``source``."""
    found: list[tuple[int, str]] = []
    for line, name in imported_names(source, module, is_package):
        already = any(line == seen_line and name.startswith(seen + '.')
                      for seen_line, seen in found)
        if (is_ros_module(name) or is_edge_module(name)) and not already:
            found.append((line, name))
    return [f'line {line}: {name}' for line, name in found]


def test_static_scan_finds_no_ros_import():
    modules = pure_modules()
    assert 'afm_ros.topics' in modules  # the scan does see the package
    problems = []
    for name in modules:
        path = REPO_ROOT / Path(*name.split('.'))
        is_package = path.is_dir()
        path = path / '__init__.py' if is_package else path.with_suffix('.py')
        found = forbidden_imports(path.read_text(encoding='utf-8'), name, is_package)
        problems += [f'{path.relative_to(REPO_ROOT)}: {item}' for item in found]
    assert not problems, (
        'pure modules (everything outside afm_ros/nodes/ and afm_ros/launcher.py) import '
        'ROS or the ROS edge:\n' + '\n'.join(problems))


def test_static_scan_catches_violations():
    source = (
        'import os\n'
        'import rclpy.node\n'
        'from std_msgs.msg import Float64\n'
        'from ..nodes import common\n'
        'from afm_ros import launcher\n'
        'def later():\n'
        '    from rosidl_runtime_py import message_to_ordereddict\n'
        'from . import derived\n')
    assert forbidden_imports(source, 'afm_ros.model.plant') == [
        'line 2: rclpy.node', 'line 3: std_msgs.msg', 'line 4: afm_ros.nodes',
        'line 5: afm_ros.launcher', 'line 7: rosidl_runtime_py']


# Imports the modules named in argv one by one in a fresh interpreter; prints, as JSON, the
# ROS modules each one brought into sys.modules, or its import error.
_PROBE = """
import importlib, json, sys
sys.path.insert(0, sys.argv[1])
ros = lambda name: (name.split('.')[0] in set(sys.argv[2].split(','))
                    or name.split('.')[0].startswith('rosidl')
                    or name.split('.')[0].endswith(('_msgs', '_srvs', '_interfaces')))
seen = {name for name in sys.modules if ros(name)}
report = {'at_startup': sorted(seen), 'modules': {}}
for name in sys.argv[3:]:
    outcome = report['modules'][name] = {}
    try:
        importlib.import_module(name)
    except BaseException as exc:
        outcome['error'] = f'{type(exc).__name__}: {exc}'
    # Also after a failed import: what it loaded before failing stays in sys.modules.
    new = sorted(m for m in sys.modules if ros(m) and m not in seen)
    seen.update(new)
    outcome['ros'] = new
print(json.dumps(report))
"""


def import_report(names: list[str]) -> dict:
    env = dict(os.environ, PYTHONPATH=str(REPO_ROOT))
    result = subprocess.run(
        [sys.executable, '-c', _PROBE, str(REPO_ROOT), ','.join(sorted(ROS_TOP_LEVEL)),
         *names], capture_output=True, text=True, env=env, cwd=REPO_ROOT, timeout=240)
    assert result.returncode == 0, result.stderr
    return json.loads(result.stdout.strip().splitlines()[-1])


def _import_problems(report: dict) -> list[str]:
    problems = [f'already loaded at start-up: {", ".join(report["at_startup"])}'] \
        if report['at_startup'] else []
    for name, outcome in report['modules'].items():
        if outcome['ros']:
            packages = sorted({module.split('.')[0] for module in outcome['ros']})
            problems.append(f'{name}: brings in {", ".join(packages)} '
                            f'({len(outcome["ros"])} modules)')
        if 'error' in outcome:
            problems.append(f'{name}: does not import in a plain Python process: '
                            f'{outcome["error"]}')
    return problems


def _group(prefix: str) -> list[str]:
    return [name for name in pure_modules() if name == prefix or name.startswith(prefix + '.')]


@pytest.mark.parametrize('package', SUBPACKAGES)
def test_pure_subpackage_imports_no_ros(package):
    names = _group(package)
    if not names:
        pytest.skip(f'{package} does not exist yet')
    problems = _import_problems(import_report(names))
    assert not problems, f'{package} must not use ROS:\n' + '\n'.join(problems)


def test_other_pure_modules_import_no_ros():
    names = [name for name in pure_modules()
             if not any(name == sub or name.startswith(sub + '.') for sub in SUBPACKAGES)]
    assert 'afm_ros.topics' in names
    problems = _import_problems(import_report(names))
    assert not problems, 'pure modules must not use ROS:\n' + '\n'.join(problems)


#: Modules moved out of the ROS edge (the bag readers of the report, --from-bag and
#: --replay, once rclpy deserialization; the plant node's loop bookkeeping; the launcher's
#: read-back of a finished run): pure, and they must stay so.
BAG_READERS = ('afm_ros.bag.decode', 'afm_ros.bag.record', 'afm_ros.messages',
               'afm_ros.timing', 'afm_ros.report.cli', 'afm_ros.runsummary')


def test_bag_readers_import_no_ros():
    assert set(BAG_READERS) <= set(pure_modules())
    problems = _import_problems(import_report(list(BAG_READERS)))
    assert not problems, 'the bag readers must not use ROS:\n' + '\n'.join(problems)


def test_import_check_catches_violations():
    # The same probe on a message package: it must see what that pulls in.
    report = import_report(['std_msgs.msg', 'afm_ros.no_such_module'])
    assert 'std_msgs.msg' in report['modules']['std_msgs.msg']['ros']
    assert 'ModuleNotFoundError' in report['modules']['afm_ros.no_such_module']['error']
    assert len(_import_problems(report)) == 2


def import_graph(modules: list[str]) -> dict[str, set[str]]:
    """
    Return, for each module in ``modules``, the modules of that list it imports at run time.

    Every import statement counts, also those inside functions (they run when called),
    except those under ``if TYPE_CHECKING:`` (never run: annotations only).
    """
    known = set(modules)
    graph = {}
    for name in modules:
        path = REPO_ROOT / Path(*name.split('.'))
        is_package = path.is_dir()
        path = path / '__init__.py' if is_package else path.with_suffix('.py')
        source = runtime_source(path.read_text(encoding='utf-8'))
        graph[name] = {imp for _, imp in imported_names(source, name, is_package)
                       if imp in known and imp != name}
    return graph


def runtime_source(source: str) -> str:
    """Return ``source`` without the bodies of its ``if TYPE_CHECKING:`` blocks."""
    tree = ast.parse(source)
    for node in ast.walk(tree):
        test = getattr(node, 'test', None)
        if isinstance(node, ast.If) and (
                (isinstance(test, ast.Name) and test.id == 'TYPE_CHECKING')
                or (isinstance(test, ast.Attribute) and test.attr == 'TYPE_CHECKING')):
            node.body = [ast.Pass()]
    return ast.unparse(tree)


def import_cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """Return the strongly connected components of more than one module (Tarjan), sorted."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    found = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in sorted(graph.get(v, ())):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while True:
                w = stack.pop()
                on_stack.discard(w)
                component.append(w)
                if w == v:
                    break
            if len(component) > 1:
                found.append(sorted(component))

    for v in sorted(graph):
        if v not in index:
            visit(v)
    return sorted(found)


def test_pure_layers_have_no_import_cycle():
    graph = import_graph(pure_modules())
    assert 'afm_ros.model.derived' in graph['afm_ros.model.params']  # the scan sees it
    cycles = import_cycles(graph)
    assert not cycles, 'modules that import each other (directly or around a loop):\n' + \
        '\n'.join(' <-> '.join(c) for c in cycles)


def test_cycle_check_catches_a_loop():
    # The loop params/derived had: derived imports params at the top, params imports
    # derived inside a function. A TYPE_CHECKING import is no edge.
    graph = {'a.params': {'a.derived'}, 'a.derived': {'a.params'}, 'a.plant': {'a.params'}}
    assert import_cycles(graph) == [['a.derived', 'a.params']]
    assert import_cycles({'a': {'b'}, 'b': {'c'}, 'c': {'a'}, 'd': set()}) == [['a', 'b', 'c']]
    assert import_cycles({'a': {'b'}, 'b': set()}) == []
    source = ('from typing import TYPE_CHECKING\n'
              'if TYPE_CHECKING:\n'
              '    from afm_ros.model.params import PlantParams\n'
              'def later():\n'
              '    from afm_ros.model import contact\n')
    names = {n for _, n in imported_names(runtime_source(source), 'afm_ros.model.derived',
                                          False)}
    assert 'afm_ros.model.params' not in names
    assert 'afm_ros.model.contact' in names

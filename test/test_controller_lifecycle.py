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
Controller lifecycle: ``reset()``, and the registry controllers come from (issue 13).

For every registered controller: a closed-loop run of the default scenario, ``reset()``,
and a second run on the same object must give the first run's commands and diagnostics
bit for bit, and after ``reset()`` every attribute must equal a new controller's. The
check is itself tested: a reset that forgets any one piece of state the run changed (each
attribute in turn) or does nothing must be caught.

The registry: a plug-in found through a (fake) entry point of ``afm_ros.controllers`` and
one added by ``register()`` run as what they wrap (the PID, bit for bit); the group is
read once, a plug-in imported only when its name is used; a clash with a built-in name, a
failed import and a factory that is no controller are errors naming the plug-in.
"""

from __future__ import annotations

import copy
import dataclasses
import importlib.metadata
import math
from pathlib import Path
import struct
import sys
import types
from typing import Any

import numpy as np
import pytest

from afm_ros.config import default_config_path, from_parameters, load_config, read_parameters_file
from afm_ros.control import registry
from afm_ros.control.base import Controller, ControllerError
from afm_ros.control.pid import PidController, PidParams
from afm_ros.control.registry import available, PluginError
from afm_ros.embedded import run_embedded
from afm_ros.params import param, ParameterError


@pytest.fixture(scope='module')
def config():
    return load_config()


def _same(a: Any, b: Any, path: str, out: list[str]) -> None:
    """Append to ``out`` where ``a`` and ``b`` differ (floats and arrays bit for bit)."""
    if type(a) is not type(b):
        out.append(f'{path}: {type(a).__name__} != {type(b).__name__}')
    elif isinstance(a, float):
        if struct.pack('<d', a) != struct.pack('<d', b):
            out.append(f'{path}: {a!r} != {b!r}')
    elif isinstance(a, np.ndarray):
        if a.shape != b.shape or a.dtype != b.dtype or a.tobytes() != b.tobytes():
            out.append(f'{path}: arrays differ')
    elif isinstance(a, dict):
        if list(a) != list(b):
            out.append(f'{path}: keys {list(a)} != {list(b)}')
        else:
            for key in a:
                _same(a[key], b[key], f'{path}[{key!r}]', out)
    elif isinstance(a, (list, tuple)):
        if len(a) != len(b):
            out.append(f'{path}: length {len(a)} != {len(b)}')
        else:
            for i, (x, y) in enumerate(zip(a, b)):
                _same(x, y, f'{path}[{i}]', out)
    elif hasattr(a, '__dict__') and not callable(a):
        _same(vars(a), vars(b), path, out)
    elif a != b:
        out.append(f'{path}: {a!r} != {b!r}')


def state_differences(ctrl: Controller, new: Controller) -> list[str]:
    """Every attribute of ``ctrl`` that differs from ``new``'s."""
    out: list[str] = []
    _same(vars(ctrl), vars(new), type(ctrl).__name__, out)
    return out


def closed_loop(config, ctrl: Controller) -> tuple[np.ndarray, list[dict[str, float]]]:
    """Commands (n,) [N] and diagnostics per tick of a default-scenario run of ``ctrl``."""
    rec = run_embedded(config, ctrl)
    return np.asarray(rec.force[:-1], dtype=float), [dict(d) for d in rec.diagnostics]


def reuse_differences(config, name: str) -> list[str]:
    """
    Run controller ``name``, reset it, run it again; return how it differs from a new one.

    Empty when the second run's commands and diagnostics equal the first's bit for bit and
    the reset controller's attributes equal a new controller's.
    """
    ctrl = config.create_controller(name)
    first_u, first_d = closed_loop(config, ctrl)
    ctrl.reset()
    problems = state_differences(ctrl, config.create_controller(name))
    try:
        second_u, second_d = closed_loop(config, ctrl)
    except Exception as exc:   # noqa: BLE001 - a stale piece of state may break it anyhow
        return problems + [f'second run raised {type(exc).__name__}: {exc}']
    if second_u.tobytes() != first_u.tobytes():
        k = int(np.flatnonzero(second_u != first_u)[0])
        problems.append(f'command of tick {k}: {second_u[k]!r} != {first_u[k]!r}')
    diag: list[str] = []
    _same(second_d, first_d, 'diagnostics', diag)
    return problems + diag[:3]


@pytest.mark.parametrize('name', available())
def test_a_reset_controller_repeats_a_new_one_bit_for_bit(config, name):
    assert reuse_differences(config, name) == []


@pytest.mark.parametrize('name', available())
def test_a_reused_controller_without_reset_is_refused(config, name, monkeypatch):
    """Without reset() the second run's first tick goes back in time: the base refuses it."""
    ctrl = config.create_controller(name)
    closed_loop(config, ctrl)
    monkeypatch.setattr(ctrl, 'reset', lambda: None)  # run_embedded resets what it is given
    with pytest.raises(ControllerError, match='does not advance'):
        closed_loop(config, ctrl)


def test_run_embedded_resets_the_controller_it_is_given(config):
    ctrl = config.create_controller('pid')
    first = run_embedded(config, ctrl, n_ticks=40)
    second = run_embedded(config, ctrl, n_ticks=40)
    fresh = run_embedded(config, config.create_controller('pid'), n_ticks=40)
    for rec in (second, fresh):
        assert np.asarray(rec.force).tobytes() == np.asarray(first.force).tobytes()


def _stale_attributes(config, name: str) -> list[str]:
    """Return the attributes a run leaves unlike a new controller's (what reset clears)."""
    ctrl = config.create_controller(name)
    closed_loop(config, ctrl)
    new = config.create_controller(name)
    stale = []
    for attr in vars(new):
        out: list[str] = []
        _same(vars(ctrl)[attr], vars(new)[attr], attr, out)
        if out:
            stale.append(attr)
    return stale


#: State a run must leave behind in each controller (so the check below has work to do).
EXPECTED_STATE = {
    'pid': {'integral'},
    'super_twisting': {'v'},
    'lqr': {'lin', 'dm', 'k', '_p', '_last_u'},
    'smc': {'surface', 'history', '_p_last', '_prev_state', '_last_u', 'reached'},
    'discrete_smc': {'surface', 'disturbance', '_predicted', 'gamma', '_p_last'},
    'classical_smc': set(),
}


@pytest.mark.parametrize('name', available())
def test_a_reset_that_forgets_any_piece_of_state_is_caught(config, name, monkeypatch):
    stale = _stale_attributes(config, name)
    base = {'last_t', 'n_updates', '_diagnostics'}
    assert base | EXPECTED_STATE.get(name, set()) <= set(stale)
    cls = type(config.create_controller(name))
    real_reset = cls.reset
    for attr in stale:
        def forgetful(self, attr=attr):
            if attr not in vars(self):   # __init__'s call: nothing to forget yet
                return real_reset(self)
            kept = self.__dict__[attr]
            real_reset(self)
            self.__dict__[attr] = kept
        monkeypatch.setattr(cls, 'reset', forgetful)
        assert reuse_differences(config, name), f'a reset keeping {attr} went unnoticed'

    def no_op(self):
        if 'last_t' not in vars(self):
            real_reset(self)
    monkeypatch.setattr(cls, 'reset', no_op)
    assert reuse_differences(config, name), 'a no-op reset went unnoticed'


def test_the_check_compares_floats_bit_for_bit():
    out: list[str] = []
    _same({'a': 0.0, 'b': math.nan}, {'a': -0.0, 'b': math.nan}, 'x', out)
    assert out == ["x['a']: 0.0 != -0.0"]
    out = []
    _same(np.zeros(3), np.zeros(3, dtype=np.float32), 'y', out)
    assert out == ['y: arrays differ']


# -- the registry -------------------------------------------------------------------------

class HeldPid(PidController):
    """A plug-in: the PID under another name (so its runs must equal the PID's)."""

    name = 'held_pid'


def pid_factory(gains: PidParams, model, period: float, saturation: float) -> Controller:
    """Return a PID: a plain factory function, for register() with an explicit schema."""
    return PidController(gains, model, period, saturation)


@dataclasses.dataclass(frozen=True)
class LooseParams:
    """A schema whose field is no afm_ros parameter (no unit, no check)."""

    gain: float


@dataclasses.dataclass
class ThawedParams:
    """A schema that is not frozen."""

    gain: float = param('N/m', 'positive', 'a gain')


class FakeEntryPoint:
    """An entry point that counts its loads (importlib's EntryPoint is immutable)."""

    def __init__(self, name: str, value: str) -> None:
        self._ep = importlib.metadata.EntryPoint(name, value, registry.ENTRY_POINT_GROUP)
        self.name, self.value, self.dist = name, value, None
        self.loads = 0

    def load(self):
        self.loads += 1
        return self._ep.load()


@pytest.fixture
def plugins(monkeypatch):
    """Install entry points (name -> 'module:attr') on an unread registry; count reads."""
    monkeypatch.setattr(registry, '_REGISTRY', dict(registry.BUILTIN))
    monkeypatch.setattr(registry, '_pending', None)
    installed: dict[str, FakeEntryPoint] = {}
    reads = []
    real = importlib.metadata.entry_points

    def entry_points(**selection):
        if selection.get('group') != registry.ENTRY_POINT_GROUP:
            return real(**selection)    # other readers (numba's extensions) see the real ones
        reads.append(selection)
        return list(installed.values())
    monkeypatch.setattr(importlib.metadata, 'entry_points', entry_points)

    def install(**eps: str) -> dict[str, FakeEntryPoint]:
        installed.update({n: FakeEntryPoint(n, v) for n, v in eps.items()})
        return installed
    install.reads = reads
    return install


def _config_with(name: str, gains_of: str = 'pid'):
    """Return the default configuration running controller ``name`` with the PID's gains."""
    raw = copy.deepcopy(read_parameters_file(default_config_path()))
    raw['controller'][name] = dict(raw['controller'][gains_of])
    raw['controller']['name'] = name
    return from_parameters(raw)


def test_an_entry_point_plugin_runs_read_once_and_imported_on_use(config, plugins):
    eps = plugins(held_pid=f'{__name__}:HeldPid')
    assert plugins.reads == []                  # nothing read before the first lookup
    assert available() == sorted([*registry.BUILTIN, 'held_pid'])
    assert eps['held_pid'].loads == 0           # listed, not imported
    cfg = _config_with('held_pid')
    ctrl = cfg.create_controller()
    assert type(ctrl) is HeldPid and eps['held_pid'].loads == 1
    assert registry.lookup('held_pid').origin.startswith('entry point held_pid = ')
    u, _ = closed_loop(cfg, ctrl)
    pid_u, _ = closed_loop(config, config.create_controller('pid'))
    assert u.tobytes() == pid_u.tobytes()
    available()
    cfg.create_controller()
    assert len(plugins.reads) == 1 and eps['held_pid'].loads == 1


def test_register_adds_a_factory_with_its_schema(config, plugins):
    entry = registry.register('pid_again', pid_factory, PidParams)
    assert entry.schema is PidParams and 'pid_again' in available()
    cfg = _config_with('pid_again')
    u, _ = closed_loop(cfg, cfg.create_controller())
    pid_u, _ = closed_loop(config, config.create_controller('pid'))
    assert u.tobytes() == pid_u.tobytes()
    with pytest.raises(PluginError, match="'pid_again' .* clashes with an already registered"):
        registry.register('pid_again', pid_factory, PidParams)


@pytest.mark.parametrize('name, factory, schema, message', [
    ('pid', pid_factory, PidParams, "controller 'pid' .* clashes with a built-in controller"),
    ('held', HeldPid, None, "class HeldPid has name = 'held_pid'"),
    ('no_schema', pid_factory, None, 'parameter schema None is not a dataclass'),
    ('not callable', pid_factory, PidParams, 'must be an identifier'),
    ('nothing', 42, PidParams, 'the factory 42 is not callable'),
    ('loose', pid_factory, LooseParams, r'LooseParams must be a frozen dataclass whose fields '
     r'are declared with afm_ros.params.param \(unit, check, doc\); not: gain'),
    ('thawed', pid_factory, ThawedParams, 'ThawedParams must be a frozen .*it is not frozen'),
])
def test_register_refuses_a_bad_entry_naming_it(plugins, name, factory, schema, message):
    with pytest.raises(PluginError, match=message):
        registry.register(name, factory, schema)
    assert name not in available() or name in registry.BUILTIN


def test_register_refuses_the_name_of_an_installed_plugin(plugins):
    plugins(held_pid=f'{__name__}:HeldPid')
    with pytest.raises(PluginError, match=r"'held_pid' \(register\(\)\) clashes with the "
                       rf'installed plug-in \(entry point held_pid = {__name__}:HeldPid'):
        registry.register('held_pid', HeldPid)


def test_a_plugin_with_a_builtin_name_is_an_error_naming_it(plugins):
    plugins(smc=f'{__name__}:HeldPid')
    with pytest.raises(PluginError, match=r'controller plug-in \'smc\' \(entry point smc = '
                       rf'{__name__}:HeldPid in group afm_ros.controllers\) clashes with a '
                       r'built-in controller'):
        available()


def test_a_plugin_that_fails_to_import_is_an_error_naming_it(plugins):
    plugins(broken='afm_no_such_module:Controller')
    assert 'broken' in available()      # listed: a broken plug-in blocks only its own use
    with pytest.raises(PluginError, match=r"controller plug-in 'broken' \(entry point broken "
                       r'= afm_no_such_module:Controller .*\) failed to import: '
                       r"ModuleNotFoundError: No module named 'afm_no_such_module'"):
        _config_with('broken')
    assert isinstance(PluginError('x'), ParameterError)   # the commands report it as one


def test_a_factory_that_returns_no_controller_is_an_error(plugins):
    registry.register('nothing', lambda gains, model, period, saturation: None, PidParams)
    cfg = _config_with('nothing')
    with pytest.raises(PluginError, match="'nothing' .*returned NoneType, not a Controller"):
        cfg.create_controller()


def test_an_unknown_name_lists_the_plugins_too(plugins):
    plugins(held_pid=f'{__name__}:HeldPid')
    with pytest.raises(ParameterError, match=r"unknown controller 'bang'; available: "
                       r'classical_smc, discrete_smc, held_pid, lqr'):
        registry.check_names(['pid', 'bang'])


def test_the_plugin_example_of_the_docs_runs_and_resets(plugins, monkeypatch):
    """docs/CONTROL.md section 7's example, as printed: registered, run, reset, rerun."""
    text = (Path(__file__).resolve().parents[1] / 'docs' / 'CONTROL.md').read_text()
    section = text[text.index('## 7. Writing a controller plug-in'):]
    start = section.index('```python\n') + len('```python\n')
    code = section[start:section.index('\n```', start)]
    module = types.ModuleType('pd_hold_example')
    monkeypatch.setitem(sys.modules, module.__name__, module)
    exec(compile(code, 'docs/CONTROL.md', 'exec'), module.__dict__)
    registry.register('pd_hold', module.PdHoldController)
    raw = copy.deepcopy(read_parameters_file(default_config_path()))
    raw['controller']['pd_hold'] = {'kp': 8.9, 'kd': 7.4e-5}
    raw['controller']['name'] = 'pd_hold'
    cfg = from_parameters(raw)
    u, diagnostics = closed_loop(cfg, cfg.create_controller())
    assert np.all(np.isfinite(u)) and len(u) == cfg.scenario.n_ticks
    assert [d['du'] for d in diagnostics] == pytest.approx(np.diff(u, prepend=0.0).tolist())
    assert reuse_differences(cfg, 'pd_hold') == []

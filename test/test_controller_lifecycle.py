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
Controller lifecycle: ``reset()`` makes a reused controller equal a new one (issue 13).

For every registered controller: a closed-loop run of the default scenario, ``reset()``,
and a second run on the same object must give the first run's commands and diagnostics
bit for bit, and after ``reset()`` every attribute must equal a new controller's. The
check is itself tested: a reset that forgets any one piece of state the run changed (each
attribute in turn) or does nothing must be caught.
"""

from __future__ import annotations

import math
import struct
from typing import Any

import numpy as np
import pytest

from afm_ros.config import load_config
from afm_ros.control.base import Controller, ControllerError
from afm_ros.control.registry import available
from afm_ros.embedded import run_embedded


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
def test_a_reused_controller_without_reset_is_refused(config, name):
    """Without reset() the second run's first tick goes back in time: the base refuses it."""
    ctrl = config.create_controller(name)
    closed_loop(config, ctrl)
    with pytest.raises(ControllerError, match='does not advance'):
        closed_loop(config, ctrl)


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

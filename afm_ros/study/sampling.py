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
Uncertainty of a study: distributions per parameter, drawn per sample from the seed.

An entry draws d ~ U(low, high) or N(0, sigma) and gives x0 (1 + d) when ``relative``
(the default) or x0 + d (in the parameter's SI unit) otherwise, around the nominal x0. A
``plant`` entry changes the true plant and pins the controller's model at x0
(``controller.model.<path>``, unless the base sets it); a ``controller_model`` entry
changes the model only. Pure: numpy.
"""
from __future__ import annotations

import copy
from dataclasses import dataclass
import math
from typing import Any, Mapping

import numpy as np

from afm_ros.study.paths import get_path, set_path

DISTRIBUTIONS = {'uniform': ('low', 'high'), 'normal': ('sigma',)}


class StudyError(ValueError):
    """The study file is invalid; the message names the file and the entry."""


def number(where: str, value: Any) -> float:
    """Return ``value`` as a finite float, or raise StudyError naming ``where``."""
    if isinstance(value, bool) or not isinstance(value, (int, float)) or \
            not math.isfinite(value):
        raise StudyError(f'{where}: expected a finite number, got {value!r}')
    return float(value)


@dataclass(frozen=True)
class Uncertain:
    """One uncertainty entry: ``target`` is ``plant`` or ``controller_model``."""

    target: str
    path: str           #: dotted path inside the plant group
    distribution: str
    args: tuple[float, ...]
    relative: bool

    @property
    def column(self) -> str:
        """Table column of the drawn value (the full parameter path)."""
        return ('plant.' if self.target == 'plant' else 'controller.model.') + self.path

    def draw(self, rng: np.random.Generator) -> float:
        """Draw the deviation d (relative fraction or absolute SI offset)."""
        if self.distribution == 'uniform':
            return float(rng.uniform(self.args[0], self.args[1]))
        return float(self.args[0] * rng.standard_normal())


def parse_uncertain(target: str, path: str, spec: Any) -> Uncertain:
    """Return the entry ``uncertainty.<target>.<path>``; StudyError names what is wrong."""
    where = f'uncertainty.{target}.{path}'
    if not isinstance(spec, Mapping):
        raise StudyError(f'{where}: expected a mapping with "distribution"')
    dist = spec.get('distribution')
    if dist not in DISTRIBUTIONS:
        raise StudyError(f'{where}: unknown distribution {dist!r} (known: '
                         f'{", ".join(sorted(DISTRIBUTIONS))})')
    wanted = DISTRIBUTIONS[dist]
    extra = sorted(set(spec) - {'distribution', 'relative', *wanted})
    missing = [k for k in wanted if k not in spec]
    if extra or missing:
        raise StudyError(f'{where}: {dist} takes {", ".join(wanted)} (and relative); '
                         f'{"unknown " + extra[0] if extra else "missing " + missing[0]}')
    args = tuple(number(f'{where}.{k}', spec[k]) for k in wanted)
    if dist == 'uniform' and not args[0] < args[1]:
        raise StudyError(f'{where}: low {args[0]!r} must be below high {args[1]!r}')
    if dist == 'normal' and not args[0] > 0:
        raise StudyError(f'{where}: sigma must be > 0, got {args[0]!r}')
    relative = spec.get('relative', True)
    if not isinstance(relative, bool):
        raise StudyError(f'{where}.relative: expected true or false, got {relative!r}')
    return Uncertain(target, path, dist, args, relative)


def apply_sample(nominal: Mapping[str, Any], uncertain: tuple[Uncertain, ...],
                 deviations: list[float]) -> tuple[dict[str, Any], dict[str, float]]:
    """
    Return the sampled parameter mapping and the drawn values by table column.

    ``deviations``: one d per entry of ``uncertain`` (:meth:`Uncertain.draw`, in order);
    ``nominal`` (the swept configuration) is left unchanged.
    """
    raw = dict(copy.deepcopy(nominal))  # a mutable copy (set_path writes into it)
    had_model = 'model' in raw['controller']
    model = raw['controller'].setdefault('model', {})
    drawn = {}
    for u, d in zip(uncertain, deviations):
        plant_x0 = float(get_path(nominal, f'plant.{u.path}'))
        if u.target == 'plant':
            x0 = plant_x0
            _pin_model(model, u.path, plant_x0)  # the controller keeps the nominal plant
            set_path(raw, f'plant.{u.path}', _deviate(x0, d, u.relative))
        else:
            try:
                x0 = float(get_path(nominal, f'controller.model.{u.path}'))
            except KeyError:
                x0 = plant_x0
            set_path(raw, f'controller.model.{u.path}', _deviate(x0, d, u.relative))
        drawn[u.column] = get_path(raw, u.column)
    if not model and not had_model:
        del raw['controller']['model']
    return raw, drawn


def _pin_model(model: dict[str, Any], path: str, value: float) -> None:
    parts = path.split('.')
    node = model
    for part in parts[:-1]:
        node = node.setdefault(part, {})
    node.setdefault(parts[-1], value)


def _deviate(x0: float, d: float, relative: bool) -> float:
    return x0 * (1.0 + d) if relative else x0 + d

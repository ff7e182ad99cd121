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
Controllers registered by name, and the ``controller`` parameter group.

``controller.name`` chooses the controller; ``controller.<name>.*`` are its gains (validated
by its ``Params`` class); ``controller.model`` optionally overrides plant parameters for
the controller's internal model (model mismatch studies); ``controller.saturation`` is the
|u| limit enforced by the base class.
"""
from __future__ import annotations

import copy
from dataclasses import dataclass
import importlib
from typing import Any, Mapping, Sequence

from afm_ros.control.base import Controller
from afm_ros.model.params import PlantParams
from afm_ros.params import from_mapping, ParameterError

#: Modules whose import registers the built-in controllers.
BUILTIN_MODULES = (
    'afm_ros.control.pid',
    'afm_ros.control.smc',
    'afm_ros.control.lqr',
    'afm_ros.control.classical_smc',
    'afm_ros.control.super_twisting',
    'afm_ros.control.discrete_smc',
)

_REGISTRY: dict[str, type[Controller]] = {}


def register(cls: type[Controller]) -> type[Controller]:
    """Class decorator: make ``cls`` available under ``cls.name``."""
    if not cls.name or cls.name in _REGISTRY:
        raise ValueError(f'controller name {cls.name!r} is empty or taken')
    _REGISTRY[cls.name] = cls
    return cls


def _load_builtins() -> None:
    for module in BUILTIN_MODULES:
        importlib.import_module(module)


def available() -> list[str]:
    """Names of the registered controllers, sorted."""
    _load_builtins()
    return sorted(_REGISTRY)


def check_names(names: Sequence[str]) -> None:
    """Raise ParameterError naming the first unknown controller and listing the choices."""
    _load_builtins()
    if not names:
        raise ParameterError(f'no controller named; available: {", ".join(sorted(_REGISTRY))}')
    for name in names:
        if name not in _REGISTRY:
            raise ParameterError(f'unknown controller {name!r}; available: '
                                 f'{", ".join(sorted(_REGISTRY))}')


def controller_class(name: str) -> type[Controller]:
    """Return the class registered as ``name``; ParameterError lists the choices."""
    check_names([name])
    return _REGISTRY[name]


@dataclass(frozen=True)
class ControllerConfig:
    """The validated ``controller`` group."""

    name: str
    saturation: float
    gains: Mapping[str, Any]          #: name -> validated Params of that controller
    model_overrides: Mapping[str, Any]

    def model(self, plant: Mapping[str, Any]) -> PlantParams:
        """Return the controller's model: the plant mapping with ``controller.model`` merged."""
        merged = _merge(copy.deepcopy(dict(plant)), self.model_overrides, 'controller.model')
        return from_mapping(PlantParams, merged, 'controller.model')


def _merge(base: dict, overrides: Mapping[str, Any], prefix: str) -> dict:
    for key, value in overrides.items():
        if key not in base:
            raise ParameterError(f'unknown parameter {prefix}.{key}')
        if isinstance(value, Mapping):
            if not isinstance(base[key], Mapping):
                raise ParameterError(f'{prefix}.{key}: expected a value, got a group')
            base[key] = _merge(dict(base[key]), value, f'{prefix}.{key}')
        else:
            base[key] = value
    return base


def controller_config(data: Mapping[str, Any]) -> ControllerConfig:
    """Validate the ``controller`` group (every registered controller's gains included)."""
    if not isinstance(data, Mapping):
        raise ParameterError('controller: expected a mapping')
    names = available()
    fixed = {'name', 'saturation', 'model'}
    for key in data:
        if key not in fixed and key not in names:
            raise ParameterError(
                f'unknown parameter controller.{key} (known: {", ".join(sorted(fixed))}, '
                f'and one group per controller: {", ".join(names)})')
    for key in ('name', 'saturation'):
        if key not in data:
            raise ParameterError(f'missing parameter controller.{key}')
    name = data['name']
    if not isinstance(name, str):
        raise ParameterError(f'controller.name: expected a string, got {name!r}')
    controller_class(name)
    saturation = data['saturation']
    if isinstance(saturation, bool) or not isinstance(saturation, (int, float)) \
            or not saturation > 0 or saturation == float('inf'):
        raise ParameterError(f'controller.saturation: must be a finite number > 0 [N], '
                             f'got {saturation!r}')
    gains = {}
    for cname in names:
        if cname in data:
            gains[cname] = from_mapping(controller_class(cname).Params, data[cname],
                                        f'controller.{cname}')
    if name not in gains:
        raise ParameterError(f'missing parameter group controller.{name} '
                             f'(gains of the chosen controller)')
    overrides = data.get('model', {}) or {}
    if not isinstance(overrides, Mapping):
        raise ParameterError('controller.model: expected a mapping of plant overrides')
    return ControllerConfig(name=name, saturation=float(saturation), gains=gains,
                            model_overrides=overrides)


def create(config: ControllerConfig, plant: Mapping[str, Any] | PlantParams, period: float,
           name: str | None = None) -> Controller:
    """
    Instantiate controller ``name`` (default: the configured one).

    ``plant``: the controller's model, already resolved (``WorkcellConfig.controller_model``:
    the plant values with ``controller.model`` merged and validated once), or the raw
    ``plant`` mapping, which is merged and validated here.
    """
    name = name or config.name
    cls = controller_class(name)
    if name not in config.gains:
        raise ParameterError(f'missing parameter group controller.{name}')
    model = plant if isinstance(plant, PlantParams) else config.model(plant)
    return cls(config.gains[name], model, period, config.saturation)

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

The registry is one dict, name -> :class:`Entry` (a factory and the frozen dataclass of its
parameters): the built-in controllers (:data:`BUILTIN`), then whatever :func:`register`
adds, then the plug-ins of installed distributions, read once, on the first lookup, from
the entry-point group :data:`ENTRY_POINT_GROUP` and each imported when its name is first
needed (docs/CONTROL.md, "Writing a controller plug-in").

``controller.name`` chooses the controller; ``controller.<name>.*`` are its gains (validated
by its schema); ``controller.model`` optionally overrides plant parameters for the
controller's internal model (model mismatch studies); ``controller.saturation`` is the
|u| limit enforced by the base class.
"""
from __future__ import annotations

import copy
import dataclasses
from dataclasses import dataclass
import importlib.metadata
from types import MappingProxyType
from typing import Any, Callable, Mapping, Sequence, TYPE_CHECKING

from afm_ros.control.base import Controller
from afm_ros.control.classical_smc import ClassicalSmcController
from afm_ros.control.discrete_smc import DiscreteSmcController
from afm_ros.control.lqr import LqrController
from afm_ros.control.pid import PidController
from afm_ros.control.smc import OptimalSmcController
from afm_ros.control.super_twisting import SuperTwistingController
from afm_ros.model.params import PlantParams
from afm_ros.params import from_mapping, ParameterError

if TYPE_CHECKING:   # typeshed's protocol of a dataclass instance (no run-time module)
    from _typeshed import DataclassInstance

#: The setuptools entry-point group outside distributions register controllers under: the
#: entry point's name is the controller's name, its object a factory with a ``Params``
#: attribute (a :class:`Controller` subclass is one).
ENTRY_POINT_GROUP = 'afm_ros.controllers'

#: ``factory(gains, model, period, saturation) -> Controller``, the signature of
#: :class:`Controller`: gains an instance of the schema, model the controller's
#: :class:`PlantParams`, period [s], saturation [N]. The gains are Any: each entry's factory
#: takes its own schema (``LqrController`` an ``LqrParams``), which no one parameter type
#: can name (a Callable's parameters are contravariant).
Factory = Callable[[Any, PlantParams, float, float], Controller]


class PluginError(ParameterError):
    """A controller plug-in cannot be used: name taken, failed import, bad factory."""


@dataclass(frozen=True)
class Entry:
    """One registered controller."""

    name: str
    factory: Factory
    schema: type         #: frozen dataclass of ``controller.<name>.*`` (``afm_ros.params``)
    origin: str          #: where it came from: built-in, register(), or the entry point


def _entry(name: str, factory: Any, schema: Any, origin: str) -> Entry:
    """Return a checked :class:`Entry`; PluginError names the controller and its origin."""
    what = f'controller {name!r} ({origin})'
    if not isinstance(name, str) or not name.isidentifier():
        raise PluginError(f'{what}: the name must be an identifier (it is a parameter '
                          f'group, controller.<name>)')
    if not callable(factory):
        raise PluginError(f'{what}: the factory {factory!r} is not callable')
    if isinstance(factory, type) and issubclass(factory, Controller) and factory.name != name:
        raise PluginError(f'{what}: the class {factory.__qualname__} has name = '
                          f'{factory.name!r}; a Controller subclass is registered under its '
                          f'name (its errors and logs use it)')
    if schema is None:
        schema = getattr(factory, 'Params', None)
    if not (isinstance(schema, type) and dataclasses.is_dataclass(schema)):
        raise PluginError(f'{what}: the parameter schema {schema!r} is not a dataclass '
                          f'(give one, or a factory with a Params attribute)')
    bare = [f.name for f in dataclasses.fields(schema) if 'unit' not in f.metadata]
    if not getattr(schema, '__dataclass_params__').frozen or bare:
        raise PluginError(f'{what}: the parameter schema {schema.__qualname__} must be a '
                          f'frozen dataclass whose fields are declared with '
                          f'afm_ros.params.param (unit, check, doc); '
                          + (f'not: {", ".join(bare)}' if bare else 'it is not frozen'))
    return Entry(name, factory, schema, origin)


#: The built-in controllers (name -> entry); no plug-in may take one of these names.
BUILTIN: Mapping[str, Entry] = MappingProxyType({
    cls.name: _entry(cls.name, cls, cls.Params, 'built-in') for cls in (
        PidController, OptimalSmcController, LqrController, ClassicalSmcController,
        SuperTwistingController, DiscreteSmcController)})

_REGISTRY: dict[str, Entry] = dict(BUILTIN)
#: Plug-ins found in :data:`ENTRY_POINT_GROUP` and not yet imported (None: not read yet).
_pending: dict[str, importlib.metadata.EntryPoint] | None = None


def _origin(ep: importlib.metadata.EntryPoint) -> str:
    dist = getattr(ep, 'dist', None)
    where = f' of distribution {dist.name}' if dist is not None else ''
    return f'entry point {ep.name} = {ep.value}{where} in group {ENTRY_POINT_GROUP}'


def _discover() -> dict[str, importlib.metadata.EntryPoint]:
    """Read the entry-point group once; a name taken twice is a PluginError naming both."""
    global _pending
    if _pending is None:
        found: dict[str, importlib.metadata.EntryPoint] = {}
        for ep in importlib.metadata.entry_points(group=ENTRY_POINT_GROUP):
            if ep.name in _REGISTRY:
                taken = 'a built-in' if ep.name in BUILTIN else 'an already registered'
                raise PluginError(f'controller plug-in {ep.name!r} ({_origin(ep)}) clashes '
                                  f'with {taken} controller of that name; rename or '
                                  f'uninstall the plug-in')
            if ep.name in found:
                raise PluginError(f'controller plug-in {ep.name!r} is installed twice: '
                                  f'{_origin(found[ep.name])}; {_origin(ep)}')
            found[ep.name] = ep
        _pending = found
    return _pending


def register(name: str, factory: Factory, schema: type | None = None) -> Entry:
    """
    Register controller ``name``: ``factory(gains, model, period, saturation)``.

    ``schema``: the frozen dataclass of its parameters ``controller.<name>.*`` (default:
    ``factory.Params``). A name already taken (built-in, registered or installed plug-in)
    is a :class:`PluginError`.
    """
    entry = _entry(name, factory, schema, 'register()')
    pending = _discover()
    if name in _REGISTRY or name in pending:
        taken = ('a built-in controller' if name in BUILTIN else
                 f'the installed plug-in ({_origin(pending[name])})' if name in pending
                 else 'an already registered controller')
        raise PluginError(f'controller {name!r} (register()) clashes with {taken} of that '
                          f'name')
    _REGISTRY[name] = entry
    return entry


def lookup(name: str) -> Entry:
    """
    Return the entry of controller ``name``, importing its plug-in on first use.

    ParameterError for an unknown name lists the choices; PluginError names a plug-in
    that fails to import or is not a factory with a parameter schema.
    """
    entry = _REGISTRY.get(name)
    if entry is not None:
        return entry
    pending = _discover()
    ep = pending.get(name)
    if ep is None:
        raise ParameterError(f'unknown controller {name!r}; available: '
                             f'{", ".join(available())}')
    try:
        factory = ep.load()
    except Exception as exc:   # noqa: BLE001 - whatever the plug-in raises, name the plug-in
        raise PluginError(f'controller plug-in {name!r} ({_origin(ep)}) failed to import: '
                          f'{type(exc).__name__}: {exc}') from exc
    entry = _entry(name, factory, None, _origin(ep))
    del pending[name]
    _REGISTRY[name] = entry
    return entry


def available() -> list[str]:
    """Names of the registered controllers (plug-ins included, not imported), sorted."""
    return sorted(set(_REGISTRY) | set(_discover()))


def check_names(names: Sequence[str]) -> None:
    """Raise ParameterError naming the first unknown controller and listing the choices."""
    if not names:
        raise ParameterError(f'no controller named; available: {", ".join(available())}')
    known = available()
    for name in names:
        if name not in known:
            raise ParameterError(f'unknown controller {name!r}; available: '
                                 f'{", ".join(known)}')


@dataclass(frozen=True)
class ControllerConfig:
    """The validated ``controller`` group."""

    name: str
    saturation: float
    gains: Mapping[str, DataclassInstance]   #: name -> validated Params of that controller
    model_overrides: Mapping[str, Any]

    def model(self, plant: Mapping[str, Any]) -> PlantParams:
        """Return the controller's model: the plant mapping with ``controller.model`` merged."""
        merged = _merge(copy.deepcopy(dict(plant)), self.model_overrides, 'controller.model')
        return from_mapping(PlantParams, merged, 'controller.model')


def _merge(base: dict[str, Any], overrides: Mapping[str, Any], prefix: str
           ) -> dict[str, Any]:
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
    lookup(name)
    saturation = data['saturation']
    if isinstance(saturation, bool) or not isinstance(saturation, (int, float)) \
            or not saturation > 0 or saturation == float('inf'):
        raise ParameterError(f'controller.saturation: must be a finite number > 0 [N], '
                             f'got {saturation!r}')
    gains: dict[str, DataclassInstance] = {}
    for cname in names:
        if cname in data:
            gains[cname] = from_mapping(lookup(cname).schema, data[cname],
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
    entry = lookup(name)
    if name not in config.gains:
        raise ParameterError(f'missing parameter group controller.{name}')
    model = plant if isinstance(plant, PlantParams) else config.model(plant)
    controller = entry.factory(config.gains[name], model, period, config.saturation)
    if not isinstance(controller, Controller):
        raise PluginError(f'controller {name!r} ({entry.origin}): the factory returned '
                          f'{type(controller).__name__}, not a Controller')
    return controller

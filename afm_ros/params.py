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
Typed, validated parameter groups: the one schema behind the YAML files and ROS parameters.

A parameter group is a frozen dataclass whose fields carry their unit and constraint in the
field metadata (see :func:`param`). :func:`from_mapping` builds a group from a nested
mapping (as read from YAML or reassembled from ROS parameters) and rejects, with a message
naming the full dotted key, unknown keys, missing keys, wrong types, non-finite values and
values outside their constraint. Pure Python; no ROS imports.
"""
from __future__ import annotations

import dataclasses
import math
import sys
from typing import Any, Mapping, TYPE_CHECKING, TypeVar

if TYPE_CHECKING:
    from _typeshed import DataclassInstance

#: A parameter group: a dataclass whose fields were declared with :func:`param`.
T = TypeVar('T', bound='DataclassInstance')

#: A ROS integer parameter is an int64.
INT64_MIN, INT64_MAX = -2 ** 63, 2 ** 63 - 1


class ParameterError(ValueError):
    """A parameter is unknown, missing or invalid; the message names it."""


_CHECKS = {
    'positive': (lambda v: v > 0, 'must be > 0'),
    'nonnegative': (lambda v: v >= 0, 'must be >= 0'),
    'poisson': (lambda v: -1.0 < v < 0.5, 'must lie in (-1, 0.5)'),
    'unit_interval': (lambda v: 0.0 <= v <= 1.0, 'must lie in [0, 1]'),
    'any': (lambda v: True, ''),
}

#: Each check as an inclusive range ``(from, to)`` of finite doubles, for a ROS
#: ``FloatingPointRange`` (an open bound is its nearest double inside); None: unbounded.
FLOAT_BOUNDS = {
    'positive': (math.ulp(0.0), sys.float_info.max),
    'nonnegative': (0.0, sys.float_info.max),
    'poisson': (math.nextafter(-1.0, 0.0), math.nextafter(0.5, 0.0)),
    'unit_interval': (0.0, 1.0),
    'any': None,
}
#: The same for a ROS ``IntegerRange``.
INT_BOUNDS = {'positive': (1, INT64_MAX), 'nonnegative': (0, INT64_MAX), 'any': None}


def check_text(check: str) -> str:
    """Return the constraint ``check`` in words ('' for none): '> 0', 'in (-1, 0.5)'."""
    return _CHECKS[check][1].replace('must be ', '').replace('must lie ', '')


def param(unit: str, check: str = 'any', doc: str = '', choices: tuple[Any, ...] = (),
          default: Any = dataclasses.MISSING) -> Any:
    """Declare a parameter field with its SI unit, constraint name and description."""
    if check not in _CHECKS:
        raise ValueError(f'unknown check {check!r}')
    meta = {'unit': unit, 'check': check, 'doc': doc, 'choices': choices}
    if default is dataclasses.MISSING:
        return dataclasses.field(metadata=meta)
    if isinstance(default, (list, tuple)):
        return dataclasses.field(metadata=meta, default_factory=lambda: tuple(default))
    return dataclasses.field(metadata=meta, default=default)


def _is_group(tp: Any) -> bool:
    return isinstance(tp, type) and dataclasses.is_dataclass(tp)


def _field_types(cls: type) -> dict[str, Any]:
    import typing
    return typing.get_type_hints(cls)


def _check_scalar(key: str, value: Any, tp: Any, meta: Mapping[str, Any]) -> Any:
    if tp is bool:
        if not isinstance(value, bool):
            raise ParameterError(f'{key}: expected true or false, got {value!r}')
        return value
    if tp is str:
        if not isinstance(value, str):
            raise ParameterError(f'{key}: expected a string, got {value!r}')
        if meta.get('choices') and value not in meta['choices']:
            raise ParameterError(
                f'{key}: {value!r} is not one of {", ".join(meta["choices"])}')
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise ParameterError(f'{key}: expected an integer, got {value!r}')
        if not INT64_MIN <= value <= INT64_MAX:
            raise ParameterError(f'{key}: {value} does not fit a ROS integer parameter '
                                 f'(64 bits)')
        number: float = value
    else:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ParameterError(f'{key}: expected a number [{meta["unit"]}], got {value!r}')
        number = float(value)
    if not math.isfinite(number):
        raise ParameterError(f'{key}: must be finite, got {value!r}')
    ok, message = _CHECKS[meta['check']]
    if not ok(number):
        raise ParameterError(f'{key}: {message}, got {value!r} {meta["unit"]}'.rstrip())
    return number


def _check_value(key: str, value: Any, tp: Any, meta: Mapping[str, Any]) -> Any:
    origin = getattr(tp, '__origin__', None)
    if origin is tuple:
        item_tp = tp.__args__[0]
        if not isinstance(value, (list, tuple)) or not value:
            raise ParameterError(f'{key}: expected a non-empty list, got {value!r}')
        kinds = {type(v) for v in value}
        if item_tp is float and int in kinds and float in kinds:
            # ROS arrays hold one type: rcl refuses [5.0e-5, 0] ('Sequence should be of
            # same type'), so the file would pass here and stop every node.
            first = next(i for i, v in enumerate(value) if type(v) is int)
            raise ParameterError(f'{key}[{first}]: the integer {value[first]!r} in a list of '
                                 f'doubles; a ROS parameter array holds one type: write '
                                 f'{value[first]!r}.0')
        return tuple(_check_scalar(f'{key}[{i}]', v, item_tp, meta) for i, v in enumerate(value))
    return _check_scalar(key, value, tp, meta)


def from_mapping(cls: type[T], data: Mapping[str, Any], prefix: str = '') -> T:
    """
    Build parameter group ``cls`` from a nested mapping, validating every key.

    Raises
    ------
    ParameterError
        For an unknown, missing, mistyped, non-finite or out-of-range parameter; the
        message starts with the dotted key (``prefix``-qualified).

    """
    if not isinstance(data, Mapping):
        raise ParameterError(f'{prefix or "<root>"}: expected a mapping, got {data!r}')
    types = _field_types(cls)
    fields = {f.name: f for f in dataclasses.fields(cls)}
    dotted = (prefix + '.') if prefix else ''
    unknown = sorted(set(data) - set(fields))
    if unknown:
        raise ParameterError(
            f'unknown parameter {dotted}{unknown[0]}'
            f' (known in {prefix or "<root>"}: {", ".join(sorted(fields))})')
    values = {}
    for name, field in fields.items():
        key = dotted + name
        tp = types[name]
        if name not in data:
            if field.default is not dataclasses.MISSING or \
                    field.default_factory is not dataclasses.MISSING:
                continue
            raise ParameterError(f'missing parameter {key}')
        if _is_group(tp):
            values[name] = from_mapping(tp, data[name], key)
        else:
            values[name] = _check_value(key, data[name], tp, field.metadata)
    group = cls(**values)
    validate = getattr(group, 'validate', None)
    if validate is not None:
        validate(prefix)
    return group


def to_mapping(group: Any) -> dict[str, Any]:
    """Return the nested mapping of a parameter group (inverse of :func:`from_mapping`)."""
    out: dict[str, Any] = {}
    for field in dataclasses.fields(group):
        value = getattr(group, field.name)
        if dataclasses.is_dataclass(value):
            out[field.name] = to_mapping(value)
        elif isinstance(value, tuple):
            out[field.name] = list(value)
        else:
            out[field.name] = value
    return out


def flatten(data: Mapping[str, Any], prefix: str = '') -> dict[str, Any]:
    """Flatten a nested mapping to dotted keys, as ROS parameters name them."""
    out: dict[str, Any] = {}
    for key, value in data.items():
        dotted = f'{prefix}.{key}' if prefix else str(key)
        if isinstance(value, Mapping):
            out.update(flatten(value, dotted))
        else:
            out[dotted] = value
    return out


def unflatten(flat: Mapping[str, Any]) -> dict[str, Any]:
    """Rebuild the nested mapping from dotted keys (inverse of :func:`flatten`)."""
    out: dict[str, Any] = {}
    for dotted, value in flat.items():
        node = out
        parts = dotted.split('.')
        for part in parts[:-1]:
            node = node.setdefault(part, {})
            if not isinstance(node, dict):
                raise ParameterError(f'parameter {dotted} conflicts with a value at {part}')
        node[parts[-1]] = value
    return out


def schema_fields(cls: type, prefix: str = '') -> dict[str, tuple[Any, Mapping[str, Any]]]:
    """Return ``{dotted key: (type, field metadata)}`` for every parameter of ``cls``."""
    out: dict[str, tuple[Any, Mapping[str, Any]]] = {}
    types = _field_types(cls)
    for field in dataclasses.fields(cls):
        key = f'{prefix}.{field.name}' if prefix else field.name
        if _is_group(types[field.name]):
            out.update(schema_fields(types[field.name], key))
        else:
            out[key] = (types[field.name], field.metadata)
    return out


def describe(cls: type, prefix: str = '') -> list[tuple[str, str, str]]:
    """List ``(dotted key, unit, description)`` for every parameter of ``cls``."""
    return [(key, meta.get('unit', ''), meta.get('doc', ''))
            for key, (_, meta) in schema_fields(cls, prefix).items()]

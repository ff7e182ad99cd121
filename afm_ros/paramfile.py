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
ROS 2 parameters files, read and written as rcl reads them.

The nodes' rcl parser (rcl_yaml_param_parser) and PyYAML type scalars differently (YAML
1.1: ``1e-6`` and ``inf`` are strings, ``1_000`` an integer); :func:`ros_scalar` and
:class:`RosYamlLoader` type them as rcl does, so the launcher validates exactly the values
every node will get. :func:`read_parameters_file` merges a file's sections into one nested
mapping (dotted names split into groups, as rcl names parameters);
:func:`parameters_document` writes one that rcl reads back unchanged. Pure Python.
"""
from __future__ import annotations

import math
import os
from pathlib import Path
import re
from typing import Any, Mapping

import yaml

from afm_ros.params import flatten, INT64_MAX, INT64_MIN, ParameterError

#: Sections of a parameters file that afm_ros reads (merged in this order).
SECTIONS = ('/**', 'plant_node', 'trajectory_node', 'controller_node', 'recorder_node')

# How rcl's parameter-file parser (rcl_yaml_param_parser, which the nodes use) types an
# unquoted scalar, so that the launcher validates the values the nodes will get: PyYAML's
# YAML 1.1 rules differ (1e-6 and inf are strings there, 1_000 and 1:20 integers, ~ null).
_TRUE = frozenset({'y', 'Y', 'yes', 'Yes', 'YES', 'true', 'True', 'TRUE', 'on', 'On', 'ON'})
_FALSE = frozenset({'n', 'N', 'no', 'No', 'NO', 'false', 'False', 'FALSE', 'off', 'Off',
                    'OFF'})
# strtol(text, base 0) consuming the whole text.
_INT = re.compile(r'\s*([-+]?)(0[xX][0-9a-fA-F]+|0[0-7]*|[1-9][0-9]*)')
# strtod consuming the whole text: decimal, hexadecimal, inf/infinity/nan; YAML's .inf/.nan.
_DECIMAL = re.compile(r'\s*[-+]?([0-9]+\.?[0-9]*|\.[0-9]+)([eE][-+]?[0-9]+)?')
_HEX_FLOAT = re.compile(r'\s*[-+]?0[xX]([0-9a-fA-F]+\.?[0-9a-fA-F]*|\.[0-9a-fA-F]+)'
                        r'([pP][-+]?[0-9]+)?')
_SPECIAL = re.compile(r'\s*[-+]?\.?(inf|infinity|nan)', re.IGNORECASE)


def ros_scalar(text: str) -> bool | int | float | str:
    """
    Return the value rcl's parameter-file parser gives the unquoted YAML scalar ``text``.

    Booleans (y, yes, true, on and their negations), integers as C ``strtol`` with base 0
    reads them (0x1f hexadecimal, 010 octal; outside int64 they are doubles), doubles as
    ``strtod`` reads them (1e-6, .5, inf, nan, hexadecimal; out of range: a string), else
    the text itself.
    """
    if text in _TRUE or text in _FALSE:
        return text in _TRUE
    match = _INT.fullmatch(text)
    if match:
        digits = match.group(2)
        base = 16 if digits[:2] in ('0x', '0X') else 8 if len(digits) > 1 and \
            digits[0] == '0' else 10
        value = int(digits, base) * (-1 if match.group(1) == '-' else 1)
        if INT64_MIN <= value <= INT64_MAX:
            return value
    stripped = text.strip()
    if _SPECIAL.fullmatch(text):
        return float(stripped.replace('.', ''))
    if _HEX_FLOAT.fullmatch(text):
        number = float.fromhex(stripped)
    elif _DECIMAL.fullmatch(text):
        number = float(stripped)
    else:
        return text
    mantissa = re.sub(r'[eEpP].*', '', stripped.lower().replace('0x', ''))
    if math.isinf(number) or (number == 0.0 and mantissa.strip('+-.0')):
        return text  # strtod's ERANGE (overflow or underflow): rcl keeps the text
    return number


class RosYamlLoader(yaml.SafeLoader):
    """
    A YAML loader that types scalars as rcl does (:func:`ros_scalar`).

    Quoted scalars stay strings, mapping keys are strings, and a key given twice in one
    mapping is an error (YAML forbids it; PyYAML would keep the later value silently).
    """

    def construct_mapping(self, node: yaml.MappingNode, deep: bool = False
                          ) -> dict[str, Any]:
        """Build a mapping with string keys, refusing a duplicate key."""
        out: dict[str, Any] = {}
        for key_node, value_node in node.value:
            if not isinstance(key_node, yaml.ScalarNode):
                raise yaml.constructor.ConstructorError(
                    None, None, 'a mapping key must be a plain name', key_node.start_mark)
            key = key_node.value
            if key in out:
                raise yaml.constructor.ConstructorError(
                    None, None, f'key {key!r} given twice in one mapping',
                    key_node.start_mark)
            out[key] = self.construct_object(value_node, deep=True)
        return out

    def _construct_plain(self, node: yaml.ScalarNode) -> Any:
        return ros_scalar(node.value)


# Every plain (unquoted) scalar goes to ros_scalar: implicit resolvers see only those.
RosYamlLoader.yaml_implicit_resolvers = {}
RosYamlLoader.add_implicit_resolver('!ros_plain', re.compile(r'.*', re.DOTALL), None)
RosYamlLoader.add_constructor('!ros_plain', RosYamlLoader._construct_plain)
RosYamlLoader.add_constructor('tag:yaml.org,2002:map', RosYamlLoader.construct_mapping)


def read_parameters_file(path: str | os.PathLike[str]) -> dict[str, Any]:
    """
    Read a ROS parameters file and return the merged ``ros__parameters`` mapping.

    Values are typed as the nodes' rcl parser types them (:class:`RosYamlLoader`), so a
    file this accepts is one every node reads alike. Raises ParameterError naming the file
    if it is missing, unreadable, not UTF-8 text, not YAML or not a parameters file.
    """
    path = Path(path)
    if not path.exists():
        raise ParameterError(f'parameters file not found: {path}')
    if not path.is_file():
        raise ParameterError(f'{path}: not a parameters file (a folder or device, not a '
                             f'regular file)')
    try:
        text = path.read_bytes().decode('utf-8')
    except OSError as exc:
        raise ParameterError(f'{path}: cannot read the parameters file: '
                             f'{exc.strerror or exc}') from None
    except UnicodeDecodeError as exc:
        raise ParameterError(f'{path}: not a parameters file (not UTF-8 text: byte '
                             f'{exc.object[exc.start]:#04x} at offset {exc.start})') from None
    try:
        # Scalars typed as rcl types them (1e-6 is a double): the nodes get these values.
        loader = RosYamlLoader(text)
        loader.name = str(path)  # the marks of its errors name the file, not '<unicode string>'
        try:
            doc = loader.get_single_data()
        finally:
            loader.dispose()
    except yaml.YAMLError as exc:
        raise ParameterError(f'{path}: not valid YAML: {exc}') from None
    if not isinstance(doc, Mapping):
        raise ParameterError(f'{path}: expected a ROS parameters file (a mapping of node '
                             f'names to ros__parameters)')
    merged: dict[str, Any] = {}
    for section, body in doc.items():
        if section not in SECTIONS:
            raise ParameterError(f'{path}: unknown section {section!r} (known: '
                                 f'{", ".join(SECTIONS)})')
        if not isinstance(body, Mapping) or set(body) != {'ros__parameters'}:
            raise ParameterError(f'{path}: section {section!r} must hold exactly '
                                 f'"ros__parameters"')
        params = body['ros__parameters'] or {}
        if not isinstance(params, Mapping):
            raise ParameterError(f'{path}: ros__parameters of section {section!r} must be a '
                                 f'mapping of parameter names, got {params!r}')
        deep_update(merged, _nested(params, f'{path}: ', ''))
    return merged


class _RosDumper(yaml.SafeDumper):
    """Quote exactly the strings rcl would otherwise read as another type ('n', 'inf')."""


def _represent_str(dumper: yaml.SafeDumper, text: str) -> yaml.ScalarNode:
    style = None if ros_scalar(text) == text else "'"
    return dumper.represent_scalar('tag:yaml.org,2002:str', text, style=style)


_RosDumper.add_representer(str, _represent_str)


def parameters_document(params: Mapping[str, Any]) -> str:
    """
    Return a ROS parameters file holding ``params`` under ``/**``.

    Every node (rcl) and :func:`read_parameters_file` read it back as ``params``;
    ``yaml.safe_dump`` would leave a string such as ``n``, ``inf`` or ``1e-6`` unquoted,
    which rcl reads as a boolean or a double.
    """
    return yaml.dump({'/**': {'ros__parameters': dict(params)}}, Dumper=_RosDumper,
                     sort_keys=False)


def _nested(params: Mapping[str, Any], where: str, prefix: str) -> dict[str, Any]:
    """
    Return ``params`` with dotted keys split into groups, as rcl names parameters.

    ``plant.tip.radius: 2.0e-8`` and ``plant: {tip: {radius: 2.0e-8}}`` are one parameter
    to rcl; one name given twice in a section is an error (rcl would keep the later).
    """
    out: dict[str, Any] = {}
    for key, value in params.items():
        node = out
        *groups, last = str(key).split('.')
        for i, group in enumerate(groups):
            node = node.setdefault(group, {})
            if not isinstance(node, dict):
                raise ParameterError(f'{where}{prefix}{".".join(groups[:i + 1])} is both a '
                                     f'value and a group')
        dotted = f'{prefix}{key}'
        if isinstance(value, Mapping):
            value = _nested(value, where, dotted + '.')
            if isinstance(node.get(last), dict):
                for inner in flatten(value):
                    if inner in flatten(node[last]):
                        raise ParameterError(f'{where}parameter {dotted}.{inner} given twice')
                deep_update(node[last], value)
                continue
        if last in node:
            raise ParameterError(f'{where}parameter {dotted} given twice')
        node[last] = value
    return out


def deep_update(base: dict[str, Any], new: Mapping[str, Any]) -> None:
    """Merge ``new`` into ``base`` in place, group by group (a value replaces a value)."""
    for key, value in new.items():
        if isinstance(value, Mapping) and isinstance(base.get(key), dict):
            deep_update(base[key], value)
        else:
            base[key] = value

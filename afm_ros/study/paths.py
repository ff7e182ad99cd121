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
Parameter paths of a study: ``group.sub.key`` (``key[i]``: one element of a list).

Pure: get and set values in the nested parameter mapping (``WorkcellConfig.raw``), the
configuration hash that keys a run.
"""
from __future__ import annotations

import hashlib
import json
import re
from typing import Any, Mapping

import numpy as np

_INDEX = re.compile(r'^(.*)\[(\d+)\]$')


def run_key(raw: Mapping[str, Any], controller: str) -> str:
    """Return the hash of a full configuration (canonical JSON of ``raw`` + controller)."""
    text = json.dumps({'controller': controller, 'raw': raw}, sort_keys=True,
                      separators=(',', ':'), allow_nan=True)
    return hashlib.sha256(text.encode()).hexdigest()[:24]


def split_path(path: str) -> tuple[list[str], int | None]:
    """Return the keys of ``path`` and its list index (None without ``[i]``)."""
    match = _INDEX.match(path)
    index = int(match.group(2)) if match else None
    return (match.group(1) if match else path).split('.'), index


def get_path(raw: Mapping[str, Any], path: str) -> Any:
    """Return the value at dotted ``path`` (``a.b[i]`` indexes a list); KeyError if none."""
    parts, index = split_path(path)
    node: Any = raw
    for part in parts:
        if not isinstance(node, Mapping) or part not in node:
            raise KeyError(path)
        node = node[part]
    if index is not None:
        if not isinstance(node, list) or index >= len(node):
            raise KeyError(path)
        node = node[index]
    return node


def set_path(raw: dict[str, Any], path: str, value: Any) -> None:
    """Set dotted ``path``; a scalar on a list path sets every element (every segment)."""
    parts, index = split_path(path)
    node = raw
    for part in parts[:-1]:
        node = node.setdefault(part, {})
    leaf = parts[-1]
    if index is not None:
        node[leaf] = list(node[leaf])
        node[leaf][index] = value
    elif isinstance(node.get(leaf), list) and not isinstance(value, list):
        node[leaf] = [value] * len(node[leaf])
    else:
        node[leaf] = value


def plain(value: Any) -> Any:
    # YAML and numpy scalars to plain JSON-able Python (the hash and validation need it).
    if isinstance(value, (list, tuple)):
        return [plain(v) for v in value]
    if isinstance(value, np.generic):
        return value.item()
    return value

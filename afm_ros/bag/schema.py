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
Message definitions for MCAP schemas, as rosbag2 writes them (no ROS imports).

rosbag2's MCAP storage stores, per message type, one ``ros2msg`` schema whose text is the
root ``.msg`` file verbatim followed by every nested definition once, depth first, the
dependencies of each definition in sorted order, each preceded by a line of 80 ``=`` and
``MSG: pkg/Type``. Readers (Foxglove, mcap-ros2-support, rosbags) need every nested
definition, so the text is built from the ``.msg`` files an install puts under
``<prefix>/share/<pkg>/msg/``; the RIHS01 type hash comes from the ``.json`` beside them.
"""
from __future__ import annotations

import json
import os
from pathlib import Path
import re
import sys

from afm_ros.bag import BagError

SEPARATOR = '=' * 80

#: Builtin field types of the ROS 2 ``.msg`` language (no nested definition).
PRIMITIVE_TYPES = frozenset({
    'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16', 'uint16',
    'int32', 'uint32', 'int64', 'uint64', 'string', 'wstring',
})

_TYPE_NAME = re.compile(r'^([A-Za-z][A-Za-z0-9_]*)/(?:msg/)?([A-Za-z][A-Za-z0-9_]*)$')


def prefixes() -> list[Path]:
    """
    Return the install prefixes searched for ``share/<pkg>/msg``.

    ``AMENT_PREFIX_PATH`` first (as ament_index does), then this interpreter's prefix, where
    the ROS wheels from PyPI install their ``share`` tree.
    """
    entries = [p for p in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]
    entries.append(sys.prefix)
    seen: list[Path] = []
    for entry in entries:
        path = Path(entry)
        if path not in seen:
            seen.append(path)
    return seen


def split_type(msgtype: str) -> tuple[str, str]:
    """Split ``pkg/msg/Type`` (or ``pkg/Type``) into ``(pkg, Type)``; BagError if malformed."""
    match = _TYPE_NAME.match(msgtype)
    if match is None:
        raise BagError(f'malformed message type name {msgtype!r}; expected pkg/msg/Type')
    return match.group(1), match.group(2)


def _definition_file(package: str, name: str, suffix: str) -> Path:
    for prefix in prefixes():
        candidate = prefix / 'share' / package / 'msg' / f'{name}{suffix}'
        if candidate.is_file():
            return candidate
    searched = ', '.join(str(p) for p in prefixes())
    raise BagError(
        f'no definition of {package}/msg/{name} ({suffix}) under share/{package}/msg in '
        f'{searched}; is the message package installed and AMENT_PREFIX_PATH set?')


def msg_text(msgtype: str) -> str:
    """Return the installed ``.msg`` text of ``msgtype``, verbatim."""
    package, name = split_type(msgtype)
    return _definition_file(package, name, '.msg').read_text(encoding='utf-8')


def dependencies(text: str, package: str) -> list[str]:
    """
    Return the nested types used by the fields of a ``.msg`` text, as sorted ``pkg/Type``.

    A type without a package refers to the package of the message itself (``.msg``
    convention); constants have primitive types and so never add a dependency.
    """
    found: set[str] = set()
    for raw_line in text.splitlines():
        line = raw_line.split('#', 1)[0].strip()
        if not line:
            continue
        field_type = line.split()[0]
        base = field_type.split('[', 1)[0].split('<=', 1)[0]
        if base in PRIMITIVE_TYPES:
            continue
        if '/' in base:
            dep_package, dep_name = split_type(base)
        else:
            dep_package, dep_name = package, base
        found.add(f'{dep_package}/{dep_name}')
    return sorted(found)


def full_text(msgtype: str) -> str:
    """
    Return the complete ``ros2msg`` schema text of ``msgtype`` (root and all nested).

    The layout follows rosbag2's message definition cache: the root text, then for each
    dependency not yet emitted a newline, the separator line, ``MSG: pkg/Type`` and its
    text, recursing depth first.
    """
    root_package, root_name = split_type(msgtype)
    seen: set[str] = set()

    def append(package: str, name: str) -> str:
        text = msg_text(f'{package}/msg/{name}')
        result = text
        for dep in dependencies(text, package):
            if dep in seen:
                continue
            seen.add(dep)
            dep_package, dep_name = dep.split('/')
            result += f'\n{SEPARATOR}\nMSG: {dep}\n' + append(dep_package, dep_name)
        return result

    return append(root_package, root_name)


def type_hash(msgtype: str) -> str:
    """Return the ``RIHS01_...`` type hash of ``msgtype`` from the installed ``.json``."""
    package, name = split_type(msgtype)
    path = _definition_file(package, name, '.json')
    try:
        hashes = json.loads(path.read_text(encoding='utf-8'))['type_hashes']
    except (ValueError, KeyError) as exc:
        raise BagError(f'unreadable type description {path}: {exc}') from None
    wanted = f'{package}/msg/{name}'
    for entry in hashes:
        if entry.get('type_name') == wanted:
            return str(entry['hash_string'])
    raise BagError(f'{path} has no type hash for {wanted}')

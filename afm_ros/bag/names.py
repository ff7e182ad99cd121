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
A bag's topic names and the contract's: a namespaced bag reads as an un-namespaced one.

The recorder stores what ``ros2 bag record`` would, the full names (``/cell1/tip_state``),
and the run configuration's ``namespace`` (``/cell1``). The readers (:mod:`.decode`,
:mod:`.record`, the run summary, the player) ask for contract names (``/tip_state``,
:mod:`afm_ros.topics`) and get them back: :func:`bag_namespace` says which namespace a bag's
contract topics live in, :func:`to_bag` and :func:`afm_ros.topics.contract_name` translate.
A bag without a stored namespace (a bag of an older version, of ``ros2 bag record``) has
it inferred from its topics: its ``tip_state``'s prefix.
"""
from __future__ import annotations

from pathlib import Path

from afm_ros.bag import BagError
from afm_ros.bag.reader import read_config
from afm_ros.bag.reader import topics as bag_topics
from afm_ros.topics import contract_name, namespace, resolve, TOPICS

#: The topic whose prefix gives the namespace of a bag that does not store one.
_ANCHOR = '/tip_state'
_CONTRACT = frozenset(t.name for t in TOPICS)


def bag_namespace(path: str | Path, known: dict[str, str] | None = None) -> str:
    """
    Return the namespace of the contract topics of bag ``path`` (``/`` for none).

    The stored run configuration's ``namespace`` if it has one; else the prefix of the one
    topic named ``.../tip_state``; else ``/``. ``known``: the bag's ``{topic: type}``, if
    the caller has it already (reading it opens every file).
    """
    try:
        stored = read_config(path).get('namespace')
    except BagError:
        stored = None
    if stored:
        return namespace(str(stored))
    known = bag_topics(path) if known is None else known
    if _ANCHOR in known:
        return '/'
    found = [t[:-len(_ANCHOR)] for t in known if t.endswith(_ANCHOR)]
    if len(found) == 1:
        try:
            return namespace(found[0])
        except ValueError:
            return '/'
    return '/'


def to_bag(name: str, ns: str) -> str:
    """Return the bag's name of topic ``name``: a contract name resolved in ``ns``."""
    return resolve(name, ns) if name in _CONTRACT else name


def contract_topics(known: dict[str, str], ns: str) -> dict[str, str]:
    """Return a bag's ``{topic: type}`` keyed by contract name where a topic is one."""
    return {contract_name(t, ns): tp for t, tp in known.items()}


__all__ = ['bag_namespace', 'contract_name', 'contract_topics', 'to_bag']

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
The check that a bag reads the same column by column as message by message.

:func:`same_both_ways` reads a bag with the column reader (:mod:`afm_ros.bag.columnar`),
requiring that it takes the bag (no fallback), and with the message reader
(``record.COLUMNAR = False``), and compares every column of the two records, the
diagnostics' keys and the kept integrator steps included, value for value.
"""

from pathlib import Path

import numpy as np

from afm_ros.bag import record as bagrecord
from afm_ros.bag.columnar import read_columns
from afm_ros.bag.names import bag_namespace, contract_name, contract_topics
from afm_ros.bag.reader import message_counts, topics
from afm_ros.runrecord import RunRecord


def present_topics(bag: Path) -> tuple[str, ...]:
    """Return the record's topics ``bag`` has, by contract name (as record_from_bag)."""
    known = topics(bag)
    return tuple(t for t in bagrecord.RECORD_TOPICS
                 if t in contract_topics(known, bag_namespace(bag, known)))


def present_counts(bag: Path) -> dict[str, int]:
    """Return the summary's messages per record topic of ``bag``, by contract name."""
    ns = bag_namespace(bag)
    counts = {contract_name(t, ns): n for t, n in message_counts(bag).items()}
    return {t: counts.get(t, 0) for t in present_topics(bag)}


def read_by_columns(bag: Path) -> RunRecord:
    """Return the column reader's record of ``bag``; Unsupported if it does not take it."""
    stored = bagrecord.read_config(bag)
    try:
        config = bagrecord.stored_config(stored)
    except Exception:  # not the launcher's: no plant constants, as record_from_bag
        config = None
    rec = RunRecord()
    read_columns(str(bag), present_topics(bag), present_counts(bag), rec, config,
                 bag_namespace(bag), (bagrecord.REORDER_WINDOW, bagrecord.MAX_PENDING))
    return rec


def read_by_messages(bag: Path) -> RunRecord:
    """Return the message reader's record of ``bag`` (the reference)."""
    saved = bagrecord.COLUMNAR
    bagrecord.COLUMNAR = False
    try:
        return bagrecord.record_from_bag(bag)[0]
    finally:
        bagrecord.COLUMNAR = saved


def same_both_ways(bag: Path) -> RunRecord:
    """Assert both readers give ``bag`` the same record; return it."""
    got, want = read_by_columns(bag), read_by_messages(bag)
    a, b = got.columns(), want.columns()
    assert a.keys() == b.keys(), (sorted(a), sorted(b))
    for name in b:
        x, y = np.asarray(a[name]), np.asarray(b[name])
        assert x.shape == y.shape, (name, x.shape, y.shape)
        assert np.array_equal(x, y, equal_nan=True), name
    assert got.diagnostics.keys == want.diagnostics.keys
    assert got.diagnostics.dropped == want.diagnostics.dropped
    assert len(want.t) > 0
    return got

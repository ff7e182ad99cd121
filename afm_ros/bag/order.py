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
Log times in stamp order per topic: a sample repaired late is logged where it belongs.

``ros2 bag record`` logs each message at the middleware's receive time
(``rmw_message_info_t.received_timestamp``; ``node->now()`` under ``--use-sim-time``), and
so does the recorder here. A reliable sample that was lost in transport (a receive queue
that overflowed while the recorder was starved of CPU) is repaired by a retransmission
after the writer's next heartbeat (0.5 s, ``config/fastdds.xml``): it is received, and was
logged, several ticks after the later samples of its topic, and readers in log-time order
(the player, ``ros2 bag play``) then saw the stamps out of order.

:class:`StampOrder` gives each message of a stamped topic the receive time, except that a
message received after a later-stamped one of the same topic is logged 1 ns after its
predecessor in stamp order (so before its successors), and not before its source time:
the bag's log order is then the stamp order per topic, and only the late samples' log
times move. Pure; no ROS imports.
"""
from __future__ import annotations

from array import array
import bisect

#: Stamps remembered per topic (at least; up to twice): a late sample older than this many
#: of its topic's later stamps keeps its receive time (a repair comes within one
#: heartbeat: tens of ticks).
HISTORY = 4096
#: Log-time room (ns) left before a late sample's successor when it has no predecessor,
#: for samples of still earlier stamps that may follow it.
ROOM = 1000


class StampOrder:
    """Assign log times, per topic, that increase with the messages' stamps."""

    def __init__(self, history: int = HISTORY) -> None:
        self.history = history
        # int64 arrays, not lists of Python ints: 16 bytes per message remembered, not ~70
        # (10 topics x 2 x HISTORY messages: ~1.3 MB at most, reached after 2 x HISTORY
        # ticks).
        self._stamps: dict[str, array[int]] = {}
        self._logs: dict[str, array[int]] = {}
        self.moved = 0  # messages whose log time is not their receive time

    def log_time(self, topic: str, stamp_ns: int, received_ns: int,
                 sent_ns: int | None = None) -> int:
        """
        Return the log time of a message of ``topic`` stamped ``stamp_ns``.

        ``received_ns`` is the receive time, ``sent_ns`` the source time if known. In stamp
        order (the normal case) the log time is the receive time, raised if needed to 1 ns
        after the previous message's, so that log times increase along the stamps of a
        topic. A late message goes 1 ns after its predecessor in stamp order, but not
        before it was sent, and before its successor (:data:`ROOM` before it when it has
        no predecessor; at its predecessor's time when there is no room at all).
        """
        stamps = self._stamps.setdefault(topic, array('q'))
        logs = self._logs.setdefault(topic, array('q'))
        i = bisect.bisect_right(stamps, stamp_ns)
        log = received_ns
        if i > 0 and stamps[i - 1] == stamp_ns:  # a repeated stamp: not before the first
            log = max(log, logs[i - 1])
        elif i < len(stamps):  # later stamps were logged first
            high = logs[i] - 1
            low = logs[i - 1] + 1 if i > 0 else high - ROOM
            if sent_ns is not None:
                low = max(low, sent_ns)
            log = min(low, high, received_ns)
            if i > 0 and log < logs[i - 1]:
                log = logs[i - 1]
        elif i > 0:
            log = max(log, logs[i - 1] + 1)
        if log != received_ns:
            self.moved += 1
        stamps.insert(i, stamp_ns)
        logs.insert(i, log)
        if len(stamps) > 2 * self.history:  # trimmed in blocks: one copy per HISTORY messages
            del stamps[:self.history], logs[:self.history]
        return log

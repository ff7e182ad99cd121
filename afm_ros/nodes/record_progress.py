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
When the recorder reports its counts on ``recorder/progress``: the plant's backpressure.

The recorder publishes the messages it has written per contract topic
(:data:`afm_ros.topics.PROGRESS`); the plant never leads a count by
``workcell.record_lead`` (200) or more. :class:`ProgressReports` decides when a report is
due (no ROS here: the recorder node publishes it): often enough that a plant waiting for
one is released at once, rarely enough that the reports cost the lockstep nothing
measurable.
"""
from __future__ import annotations

from typing import Sequence

#: Least seconds between two reports.
PROGRESS_PERIOD = 0.005
#: Messages of a topic written since the last report that make a wake-up report: the plant
#: waits at ``workcell.record_lead`` (200) messages, so a report per 50 keeps a recorder
#: that keeps up far from it, at a report every ~20-130 ms of the workcell's ticks. A
#: report per 5 ms batch cost ~0.2 ms per period in multi-process runs (~1300 reports in
#: a 10 s run; interleaved, 3 rounds). Once no message came for :data:`IDLE_SPIN` s the
#: counts not yet reported go out: a plant that waits for them sends nothing new.
PROGRESS_STEP = 50
#: Seconds the recorder's executor waits for a message while counts are unreported.
IDLE_SPIN = 0.01
#: Seconds after which unchanged counts are reported again: a report is volatile, and one
#: sent before the plant's reader matched is lost to it (discovery is two-sided).
PROGRESS_REPEAT = 0.1


class ProgressReports:
    """The reports sent so far, and when the next one is due."""

    def __init__(self) -> None:
        #: The counts of the last report (None before the first), its time (monotonic s)
        #: and the messages written in all when it went out.
        self.last: list[int] | None = None
        self.at = -float('inf')
        self.received = 0

    def unreported(self, received: int) -> bool:
        """Whether messages were written (``received`` in all) since the last report."""
        return received != self.received

    def due(self, now: float, counts: Sequence[int], idle: bool) -> bool:
        """
        Whether to report ``counts`` at ``now`` (monotonic s).

        Due: a topic advanced :data:`PROGRESS_STEP` messages since the last report, or
        ``idle`` (the last spin brought no message) and some did, or :data:`PROGRESS_REPEAT`
        s passed; never twice within :data:`PROGRESS_PERIOD`.
        """
        if now - self.at < PROGRESS_PERIOD:
            return False
        if now - self.at >= PROGRESS_REPEAT:
            return True
        last = self.last
        if list(counts) == last:
            return False
        return idle or last is None or len(last) != len(counts) or any(
            n - m >= PROGRESS_STEP for n, m in zip(counts, last))

    def sent(self, now: float, counts: Sequence[int], received: int) -> None:
        """Note the report of ``counts`` at ``now``, with ``received`` messages in all."""
        self.last, self.at, self.received = list(counts), now, received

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
Where a lockstep loop's wall time goes, in constant memory (pure).

The plant node's loop summary: seconds waiting for the answers, integrating and
publishing per run, and the waits longer than a round trip counted apart.
"""
from __future__ import annotations

import time

#: Waits for the answers longer than this are counted apart in the loop's summary line
#: (a round trip takes about a millisecond; a longer one is a peer that was off its CPU,
#: e.g. on a virtual CPU the host preempted, or at t_0 still starting) [s].
LONG_WAIT = 0.005

#: The buckets of :class:`LoopTimes`, in the order the summary prints them.
BUCKETS = ('waiting', 'physics', 'publishing')


class LongWaits:
    """Count, total and longest of the waits over :data:`LONG_WAIT` (constant memory)."""

    def __init__(self) -> None:
        self.count = 0
        self.total = 0.0
        self.longest = 0.0

    def add(self, seconds: float) -> None:
        """Count one wait of ``seconds``."""
        self.count += 1
        self.total += seconds
        self.longest = max(self.longest, seconds)

    def summary(self) -> str:
        """Return ``N waits over 5 ms, T s in all, longest L ms`` (T to 1 ms, L to 0.1 ms)."""
        return (f'{self.count} waits over {LONG_WAIT * 1e3:g} ms, {self.total:.3f} s in all, '
                f'longest {self.longest * 1e3:.1f} ms')


class LoopTimes:
    """
    Seconds spent in each bucket of a loop, charged as it goes (``perf_counter``).

    :meth:`charge` closes the interval since the previous call (or creation) into a
    bucket; a ``waiting`` interval over :data:`LONG_WAIT` is also counted in
    :attr:`long_waits`.
    """

    def __init__(self) -> None:
        self.spent = dict.fromkeys(BUCKETS, 0.0)
        self.long_waits = LongWaits()
        self._clock = time.perf_counter()

    def charge(self, bucket: str) -> float:
        """Charge the seconds since the previous charge to ``bucket``; return the time now."""
        now = time.perf_counter()
        elapsed = now - self._clock
        self.spent[bucket] += elapsed
        if bucket == 'waiting' and elapsed > LONG_WAIT:
            self.long_waits.add(elapsed)
        self._clock = now
        return now

    def summary(self) -> str:
        """Return ``waiting W s, physics P s, publishing U s`` (to 1 ms)."""
        return ', '.join(f'{k} {v:.3f} s' for k, v in self.spent.items())

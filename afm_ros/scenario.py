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
The scenario: stage-velocity and set-height profile in segments, and the control period.

Pure Python. Segment i lasts ``segment_durations[i]`` [s] with the stage at
``segment_velocities[i]`` [m/s] and the apex set height ``segment_set_heights[i]`` [m]
(the paper: one constant-velocity push at h_set, approach included).
"""
from __future__ import annotations

from dataclasses import dataclass
import functools

from afm_ros.params import param, ParameterError

#: Tick stamps [ns] stay below this: integers up to 2**53 are exact in a double.
MAX_STAMP_NS = 2 ** 53


@dataclass(frozen=True, kw_only=True)
class Scenario:
    """Validated ``scenario`` group."""

    control_period: float = param('s', 'positive', 'control period (zero-order hold)')
    segment_names: tuple[str, ...] = param('', 'any', 'label of each segment')
    segment_durations: tuple[float, ...] = param('s', 'positive', 'duration of each segment')
    segment_velocities: tuple[float, ...] = param('m/s', 'any', 'stage velocity, y')
    segment_set_heights: tuple[float, ...] = param('m', 'positive', 'apex set height')

    def validate(self, prefix: str) -> None:
        """
        Check segment lists have one length and segments are whole periods.

        The ROS edge stamps tick k at ``tick_time_ns(k)``, an integer of nanoseconds, and
        every node finds a tick by its stamp: the period must be a whole number of
        nanoseconds (1.0e-10 s would stamp ticks 0 to 4 all at 0 ns), and the last stamp
        must stay below 2**53 ns (about 104 days), where doubles still hold every integer.
        """
        period_ns = self.control_period * 1e9
        if period_ns < 0.5 or abs(period_ns - round(period_ns)) > 1e-9 * max(1.0, period_ns):
            raise ParameterError(
                f'{prefix}.control_period: {self.control_period!r} s is not a whole number '
                f'of nanoseconds; ticks are stamped in integer nanoseconds (e.g. 1.0e-6)')
        n = len(self.segment_durations)
        for name in ('segment_names', 'segment_velocities', 'segment_set_heights'):
            if len(getattr(self, name)) != n:
                raise ParameterError(
                    f'{prefix}.{name}: has {len(getattr(self, name))} entries, '
                    f'segment_durations has {n}')
        for i, dur in enumerate(self.segment_durations):
            ticks = dur / self.control_period
            if abs(ticks - round(ticks)) > 1e-6 * max(1.0, ticks):
                raise ParameterError(
                    f'{prefix}.segment_durations[{i}]: {dur!r} s is not a whole number of '
                    f'control periods ({self.control_period!r} s)')
        total = sum(self.segment_durations)
        if total * 1e9 >= MAX_STAMP_NS:
            raise ParameterError(
                f'{prefix}.segment_durations: {total:.6g} s in all; a scenario must '
                f'end before {MAX_STAMP_NS * 1e-9:.6g} s (2**53 ns: tick stamps are computed '
                f'in doubles)')

    @functools.cached_property
    def ticks_per_segment(self) -> tuple[int, ...]:
        """Return the control periods of each segment (computed once: read every tick)."""
        return tuple(int(round(d / self.control_period)) for d in self.segment_durations)

    @property
    def n_ticks(self) -> int:
        """Return the number of control periods in the scenario."""
        return sum(self.ticks_per_segment)

    @property
    def duration(self) -> float:
        """Scenario length [s]."""
        return self.n_ticks * self.control_period

    def tick_time_ns(self, k: int) -> int:
        """Time of tick k in integer nanoseconds (the ROS/bag edge)."""
        return int(round(k * self.control_period * 1e9))

    def command(self, k: int) -> tuple[float, float, str]:
        """(stage velocity [m/s], set height [m], segment name) held over period k."""
        if k < 0:
            raise ValueError(f'tick {k} is before the scenario start')
        for i, ticks in enumerate(self.ticks_per_segment):
            if k < ticks:
                return (self.segment_velocities[i], self.segment_set_heights[i],
                        self.segment_names[i])
            k -= ticks
        # After the last segment the stage stops and the height is held.
        return 0.0, self.segment_set_heights[-1], 'stop'

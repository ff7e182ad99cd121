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

"""PID hold of the apex height: the simple baseline controller."""
from __future__ import annotations

from dataclasses import dataclass

from afm_ros.control.base import Controller, Observation
from afm_ros.params import param


@dataclass(frozen=True, kw_only=True)
class PidParams:
    """Gains of u = -(kp e + ki int(e) + kd e_dot), e = z_a - h_ref."""

    kp: float = param('N/m', 'nonnegative', 'proportional gain')
    ki: float = param('N/(m s)', 'nonnegative', 'integral gain')
    kd: float = param('N s/m', 'nonnegative', 'derivative gain')
    feedforward: bool = param(
        '', 'any', 'add k_z (h_ref - h_set): a moved set height needs no integral action')


class PidController(Controller):
    """Discrete PID on the apex height error; e_dot from the observed rates (no noise)."""

    name = 'pid'
    Params = PidParams
    gains: PidParams

    def reset(self) -> None:
        """Start a new run: the integral of the error back to zero."""
        super().reset()
        self.integral = 0.0

    def _compute(self, obs: Observation) -> float:
        g = self.gains
        e = self.apex_height(obs) - obs.set_height
        e_dot = self.apex_rate(obs)
        self.integral += e * self.period
        u = -(g.kp * e + g.ki * self.integral + g.kd * e_dot)
        if g.feedforward:
            u += self.derived.k_z * (obs.set_height - self.model.geometry.set_height)
        d = self._diagnostics   # written in place: no dict built per tick
        d['error'] = e
        d['integral'] = self.integral
        return u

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
Super-twisting (second-order sliding mode) height control, as in the paper's ref. [1].

On the surface of :mod:`.classical_smc`, s = e_z_dot + lambda e_z::

    u = u_eq + sign(b_s) (-k1 |s|^(1/2) sign(s) + v),   v_dot = -k2 sign(s)

(Levant's algorithm; b_s = ds_dot/du > 0 orients it). The command is continuous: the
discontinuity sits in v_dot, which is integrated over each control period (forward Euler,
the zero-order hold of the plant input), so chattering is reduced to O(T) in s_dot.
"""

from __future__ import annotations

from dataclasses import dataclass
import math

from afm_ros.control.base import Controller, Observation
from afm_ros.control.classical_smc import equivalent_control, height_surface
from afm_ros.params import param


@dataclass(frozen=True, kw_only=True)
class SuperTwistingParams:
    """Surface slope and the two super-twisting gains."""

    slope: float = param('1/s', 'positive', 'lambda of s = e_z_dot + lambda e_z')
    k1: float = param('N/(m/s)^0.5', 'positive', 'gain of -k1 |s|^0.5 sign(s)')
    k2: float = param('N/s', 'positive', 'gain of v_dot = -k2 sign(s)')


class SuperTwistingController(Controller):
    """Second-order sliding mode with equivalent control; see the module docstring."""

    name = 'super_twisting'
    Params = SuperTwistingParams
    gains: SuperTwistingParams

    def reset(self) -> None:
        """Start a new run: the integral term v back to zero."""
        super().reset()
        self.v = 0.0

    def _compute(self, obs: Observation) -> float:
        g = self.gains
        s, grad = height_surface(self, obs, g.slope)
        u_eq, b_s = equivalent_control(self, obs, grad)
        sign_s = math.copysign(1.0, s) if s != 0.0 else 0.0
        direction = math.copysign(1.0, b_s)
        twisting = direction * (-g.k1 * math.sqrt(abs(s)) * sign_s + self.v)
        d = self._diagnostics   # written in place: no dict built per tick
        d['s'] = s
        d['u_eq'] = u_eq
        d['switching'] = twisting
        d['v'] = self.v
        self.v -= g.k2 * sign_s * self.period
        return u_eq + twisting

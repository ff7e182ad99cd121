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
Classical sliding mode on a fixed, hand-set surface of the apex height error.

s = e_z_dot + lambda e_z, with e_z = z_a - h_ref, z_a = h_set + z + H'(1 - cos theta)
(docs/MODEL.md, Deviations item 2), so e_z_dot = z_dot + H' sin(theta) theta_dot. The equivalent
control makes s_dot = grad(s) . f(x, u) vanish for the controller's model at the observed
state (u enters affinely, so this is exact for the model); the switching term is
-M sat(s/phi) sign(grad(s) . B), which makes s s_dot < 0 outside the boundary layer.
"""

from __future__ import annotations

from dataclasses import dataclass
import math

import numpy as np

from afm_ros.control.base import Controller, Observation
from afm_ros.control.common import boundary_layer_switch
from afm_ros.control.linearize import drift_and_input
from afm_ros.model import dynamics
from afm_ros.params import param


@dataclass(frozen=True, kw_only=True)
class ClassicalSmcParams:
    """Surface slope, switching gain and boundary layer."""

    slope: float = param('1/s', 'positive', 'lambda of s = e_z_dot + lambda e_z')
    switching_gain: float = param('N', 'nonnegative', 'M of u = u_eq - M sat(s/phi)')
    boundary_layer: float = param('m/s', 'positive', 'phi (s is in m/s)')


def height_surface(controller: Controller, obs: Observation, slope: float
                   ) -> tuple[float, np.ndarray]:
    """Return (s, grad s) of s = e_z_dot + slope e_z at the observed state (SI)."""
    x = obs.state
    hl = controller.derived.tip_lever
    th, thd = x[dynamics.THETA], x[dynamics.THETA_DOT]
    e = controller.apex_height(obs) - obs.set_height
    e_dot = controller.apex_rate(obs)
    sin = math.sin(th)
    grad = np.zeros(dynamics.N_STATES)
    grad[dynamics.THETA] = hl * math.cos(th) * thd + slope * hl * sin
    grad[dynamics.Z] = slope
    grad[dynamics.THETA_DOT] = hl * sin
    grad[dynamics.Z_DOT] = 1.0
    return e_dot + slope * e, grad


def equivalent_control(controller: Controller, obs: Observation, grad: np.ndarray
                       ) -> tuple[float, float]:
    """Return (u_eq, b_s): s_dot(u_eq) = 0 for the model, b_s = ds_dot/du."""
    f_zero, b_vec = drift_and_input(controller.packed, obs.state, obs.stage_position)
    b_s = float(grad.dot(b_vec))
    return -float(grad.dot(f_zero)) / b_s, b_s


class ClassicalSmcController(Controller):
    """Sliding mode on s = e_z_dot + lambda e_z with a boundary layer."""

    name = 'classical_smc'
    Params = ClassicalSmcParams
    gains: ClassicalSmcParams

    def _compute(self, obs: Observation) -> float:
        g = self.gains
        s, grad = height_surface(self, obs, g.slope)
        u_eq, b_s = equivalent_control(self, obs, grad)
        switching = boundary_layer_switch(s, g.boundary_layer, g.switching_gain, b_s)
        d = self._diagnostics   # written in place: no dict built per tick
        d['s'] = s
        d['u_eq'] = u_eq
        d['switching'] = switching
        return u_eq + switching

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
The paper's optimal sliding-mode controller (Sec. 3.2, Eqs. 21-30), made well-posed.

The sliding surface s = x2 + K_LQ x1 (Eq. 23), its LQ design (Eqs. 24-27) by successive
linearization (Eq. 21) and the reaching check (Eq. 30) are :mod:`.surface`'s. Between
redesigns, each tick::

    s    = g . (x[kept] - ref)                   g = [K_LQ, 1] T  (ref: docs/CONTROL.md 1.2)
    u_eq = -(g . f(x, 0)) / (g . B(x))           s_dot = 0, Eq. 28
    u    = u_eq - M sat(s / phi) sign(g . B)     Eq. 29 with the sign of item 16

f(x, 0) is the controller's model at the observed state (``equivalent_control: model``)
or its linearization (``linearized``).
"""

from __future__ import annotations

from dataclasses import dataclass

from afm_ros.control import linearize as lz
from afm_ros.control.base import Observation
from afm_ros.control.common import boundary_layer_switch
from afm_ros.control.surface import Surface, SurfaceController, SurfaceParams
from afm_ros.params import param


@dataclass(frozen=True, kw_only=True)
class SmcParams(SurfaceParams):
    """Gains of the optimal sliding-mode controller (docs/CONTROL.md)."""

    equivalent_control: str = param('', 'any', 'f(x, 0) of Eq. 28 from the model or from '
                                    'the linearization', choices=('model', 'linearized'))


class OptimalSmcController(SurfaceController):
    """Optimal sliding mode with successive linearization; see the module docstring."""

    name = 'smc'
    Params = SmcParams
    gains: SmcParams

    def _cache_surface(self, sf: Surface) -> None:
        """Precompute what each tick needs of a new surface (see ``reset``)."""
        self._cache_reference(sf)
        if self.gains.equivalent_control == 'linearized':
            g, lin = sf.gradient, sf.lin
            self._g_a = g @ lin.a
            self._lin_base = float(g @ (lin.f0 - lin.b * lin.u0) - self._g_a @ lin.x0)
            self._g_b = float(g @ lin.b)

    def _compute(self, obs: Observation) -> float:
        g = self.gains
        x = obs.state
        # ndarray.dot, not @: the same inner product (BLAS ddot) without the matmul
        # dispatch (~0.15 us less each; three per tick).
        dot = self._surface_at(obs).gradient.dot
        g_ref = self._ref_base + self._g_z * obs.set_height
        gx = float(dot(x))
        s = gx - g_ref
        if g.equivalent_control == 'linearized':
            g_f = self._lin_base + float(self._g_a.dot(x))
            b_s = self._g_b
        else:
            f_zero, b_vec = lz.drift_and_input(self.packed, x, obs.stage_position)
            g_f = float(dot(f_zero))
            b_s = float(dot(b_vec))
        u_eq = -g_f / b_s
        switching = boundary_layer_switch(s, g.boundary_layer, g.switching_gain, b_s)
        d = self._diagnostics
        d['s'] = s
        d['u_eq'] = u_eq
        d['switching'] = switching
        d['b_s'] = b_s
        return self._end_tick(x, s, gx, g_ref, u_eq + switching)

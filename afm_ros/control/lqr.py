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
LQR about the operating point, on the sliding-mode controller's design model.

Every ``relinearization_period`` the model is linearized at the observed state and reduced
to xi = [theta, e_z, theta_dot', z_dot] (:func:`.linearize.design_model`, ``reduced``);
the gain minimizes the integral of xi~' Q xi~ + R u~^2 on scaled states, scaled time
tau = omega t and the scaled force u~ = u / (m omega^2 a0) (m = m_t + m_c). The command::

    u = u_ss - K xi,   xi = T (x[kept] - ref)

where ref is the SMC's reference (positions at the operating point, the height at its set
value, rates at rest) and u_ss the force that holds the linearized model there (zero
vertical acceleration at ref). No model inversion between redesigns: the contact force
drifts with the push, which is what this baseline is for.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from afm_ros.control import linearize as lz
from afm_ros.control.base import Controller, ControllerError, Observation
from afm_ros.control.common import redesign_due
from afm_ros.model import dynamics
from afm_ros.model.params import PlantParams
from afm_ros.params import param, ParameterError


@dataclass(frozen=True, kw_only=True)
class LqrParams:
    """Weights on the scaled design states and force, and the redesign period."""

    q: tuple[float, ...] = param('1', 'nonnegative', 'Q diagonal on the scaled '
                                 '[theta, e_z, theta_dot, z_dot]')
    r: float = param('1', 'positive', 'R on the scaled force')
    relinearization_period: float = param('s', 'positive', 'time between redesigns')

    def validate(self, prefix: str) -> None:
        """Check Q has four entries and weights e_z."""
        if len(self.q) != 4:
            raise ParameterError(f'{prefix}.q: has {len(self.q)} entries; needs 4, one per '
                                 f'[theta, e_z, theta_dot, z_dot]')
        if self.q[1] <= 0.0:
            raise ParameterError(f'{prefix}.q: the e_z weight must be > 0, got {self.q!r}')


class LqrController(Controller):
    """State-feedback LQR, redesigned at each operating point; see the module docstring."""

    name = 'lqr'
    Params = LqrParams
    gains: LqrParams

    def __init__(self, gains: LqrParams, model: PlantParams, period: float,
                 saturation: float) -> None:
        super().__init__(gains, model, period, saturation)
        sigma, omega = lz.scales(self.model, self.derived)
        self.force_scale = self.derived.mass_z * omega * sigma[dynamics.Z_DOT]

    def reset(self) -> None:
        """Start a new run: no design, no warm start, no previous command."""
        super().reset()
        self.lin: lz.Linearization | None = None
        self.dm: lz.DesignModel | None = None
        self.k = np.zeros(4)
        self.u_ss = 0.0
        self.relinearizations = 0
        self.design_failures = 0
        self.design_report = ''
        self._last_u = 0.0
        self._p: np.ndarray | None = None    #: last Riccati solution (warm start)
        # Fixed between redesigns, affine in the set height h (the reference is):
        # u_ss = _u_ss[0] + _u_ss[1] h, K xi = _kt . x - (_kt_ref[0] + _kt_ref[1] h),
        # e_z = _t_ez . x - (_ez_ref[0] + _ez_ref[1] h).
        self._u_ss = (0.0, 0.0)
        self._kt = np.zeros(dynamics.N_STATES)
        self._kt_ref = (0.0, 0.0)
        self._t_ez = np.zeros(dynamics.N_STATES)
        self._ez_ref = (0.0, 0.0)
        self._k_new = False

    def redesign(self, obs: Observation) -> None:
        """Linearize at ``obs``, solve the LQ problem, set K and u_ss."""
        g = self.gains
        lin = lz.linearize(self.packed, obs.t, obs.state, self._last_u, obs.stage_position)
        self.relinearizations += 1
        dm = lz.design_model(lin, self.model, self.derived, 'reduced')
        a, b = dm.scaled()
        b = b[:, None] * self.force_scale
        k, p, problems = lz.lq_gain(a, b, np.diag(g.q), np.array([[g.r]]), dm.names,
                                    p0=self._p)
        self.lin = lin
        if k is None:
            self.design_failures += 1
            self.design_report = f't = {obs.t:.6g} s: LQR design failed: {"; ".join(problems)}'
            if self.dm is None:
                raise ControllerError(self.design_report)
            # keep the previous gain (and its coordinates), about the new operating point
            dm = self.dm
        else:
            self.dm = dm
            self._p = p
            self.k = self.force_scale * k.ravel() / dm.sigma
            self._k_new = True
        self._cache(lin, dm)

    def _cache(self, lin: lz.Linearization, dm: lz.DesignModel) -> None:
        """Precompute the affine maps of each tick for ``lin``, ``dm`` and the current K."""
        kept = list(dm.kept)
        ref0 = lz.reference(lin, 'reduced', self.derived, self.model.geometry.set_height, 0.0)
        dref = np.zeros(len(kept))
        dref[kept.index(dynamics.Z)] = 1.0      # d ref / d h
        zd = dynamics.Z_DOT
        a_zd = lin.a[zd, kept]
        u0 = lin.u0 - (lin.f0[zd] + a_zd @ (ref0 - lin.x0[kept])) / lin.b[zd]
        self._u_ss = (float(u0), float(-(a_zd @ dref) / lin.b[zd]))
        kt = self.k @ dm.transform
        self._kt = np.zeros(dynamics.N_STATES)
        self._kt[kept] = kt
        self._kt_ref = (float(kt @ ref0), float(kt @ dref))
        t_ez = dm.transform[1]
        self._t_ez = np.zeros(dynamics.N_STATES)
        self._t_ez[kept] = t_ez
        self._ez_ref = (float(t_ez @ ref0), float(t_ez @ dref))

    def _compute(self, obs: Observation) -> float:
        g = self.gains
        if redesign_due(obs.t, None if self.lin is None else self.lin.t,
                        g.relinearization_period):
            self.redesign(obs)
        h = obs.set_height
        x = obs.state
        u_ss = self._u_ss[0] + self._u_ss[1] * h
        # ndarray.dot, not @: the same inner product without the matmul dispatch.
        feedback = -(float(self._kt.dot(x)) - (self._kt_ref[0] + self._kt_ref[1] * h))
        self._last_u = u_ss + feedback
        d = self._diagnostics
        d['u_ss'] = u_ss
        d['feedback'] = feedback
        d['e_z'] = float(self._t_ez.dot(x)) - (self._ez_ref[0] + self._ez_ref[1] * h)
        d['relinearizations'] = float(self.relinearizations)
        d['design_failures'] = float(self.design_failures)
        if self._k_new:   # K changes only at a redesign
            for i, k in enumerate(self.k, 1):
                d[f'K_{i}'] = float(k)
            self._k_new = False
        return self._last_u

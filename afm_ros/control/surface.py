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
The LQ-designed sliding surface of the paper's SMC (Sec. 3.2, Eqs. 21-27, 30), made well-posed.

Every ``relinearization_period`` the controller's model is linearized about the observed
state (Eq. 21) and brought to the regular form of Eq. 22 (:mod:`.linearize`); the slopes of
the sliding surface s = x2 + K_LQ x1 (Eq. 23) come from the LQ problem of Eqs. 24-27,
K_LQ = R1^-1 A12' P, solved on scaled coordinates, and give::

    s = g . (x[kept] - ref)          g = [K_LQ, 1] T  (ref: docs/CONTROL.md 1.2)

The ``full`` design (the paper's) is tried as asked and, when it is ill-posed, reported
(logged once, ``design_report``, ``design_fallbacks``) and replaced by the reduced design.
The reaching condition s s_dot < 0 (Eq. 30) is checked from consecutive values of s on one
surface; after s first enters the boundary layer |s| <= phi, a tick outside the layer where
|s| does not decrease is a violation. The reaching law is the subclass's: the paper's
(:mod:`.smc`) or the sampled one (:mod:`.discrete_smc`).
"""

from __future__ import annotations

from abc import abstractmethod
from collections import deque
from dataclasses import dataclass
import logging
import math

import numpy as np

from afm_ros.control import linearize as lz
from afm_ros.control.base import Controller, Observation
from afm_ros.control.common import redesign_due
from afm_ros.model import dynamics
from afm_ros.model.params import PlantParams
from afm_ros.params import param, ParameterError

LOG = logging.getLogger(__name__)
#: Designs kept in ``SurfaceController.history``: a 1e6-period run redesigns 1e5 times, and
#: every tick's K_LQ is in the diagnostics (recorded) anyway.
HISTORY_DESIGNS = 1000


@dataclass(frozen=True, kw_only=True)
class SurfaceParams:
    """What every LQ-designed sliding surface takes (Eqs. 23-29; docs/CONTROL.md)."""

    design: str = param('', 'any', 'reduced: x1 = [theta, e_z, theta_dot] (default); full: '
                        "the paper's whole-state design, reported and replaced when "
                        'ill-posed', choices=('reduced', 'full'))
    q1: tuple[float, ...] = param('1', 'nonnegative', 'Q1 diagonal on the scaled x1 (3 '
                                  'entries, reduced; 6, full), Eq. 25')
    r1: float = param('1', 'positive', 'R1 on the scaled x2 = z_dot, Eq. 25')
    switching_gain: float = param('N', 'nonnegative', 'M of Eq. 29')
    boundary_layer: float = param('m/s', 'positive', 'phi of Eq. 29 (s is in m/s)')
    relinearization_period: float = param('s', 'positive', 'time between redesigns')

    def validate(self, prefix: str) -> None:
        """Check Q1 has one weight per x1 coordinate and weights e_z."""
        coords = lz.COORDINATES[self.design][:-1]
        if len(self.q1) != len(coords):
            raise ParameterError(
                f'{prefix}.q1: has {len(self.q1)} entries; design {self.design!r} needs '
                f'{len(coords)}, one per x1 = [{", ".join(coords)}]')
        if self.q1[coords.index('e_z')] <= 0.0:
            raise ParameterError(f'{prefix}.q1: the e_z weight must be > 0 (the height error '
                                 f'is what the surface regulates), got {self.q1!r}')


@dataclass
class Surface:
    """One design: s = g . (x[kept] - ref); K (SI and scaled) in design coordinates."""

    lin: lz.Linearization
    design: lz.DesignModel
    k: np.ndarray
    k_scaled: np.ndarray
    p: np.ndarray
    gradient: np.ndarray       #: g (7,) over the plant state, zero off ``kept``
    full_ok: bool

    def __post_init__(self) -> None:
        self._index = lz.INDEX[self.design.kind]
        self._g_kept = self.gradient[self._index]

    def value(self, x: np.ndarray, ref: np.ndarray) -> float:
        """Return s for plant state x."""
        return float(self._g_kept @ (x[self._index] - ref))


class SurfaceController(Controller):
    """
    The LQ-designed sliding surface of Eqs. 21-27, redesigned every relinearization period.

    What the optimal SMC (:class:`afm_ros.control.smc.OptimalSmcController`) and the
    discrete SMC (:class:`afm_ros.control.discrete_smc.DiscreteSmcController`) share: the
    design, its fallbacks and reports, the K_LQ diagnostics and the reaching check of
    Eq. 30. A subclass gives the reaching law (``_compute``, ending with :meth:`_end_tick`)
    and what it precomputes per surface (``_cache_surface``).
    """

    gains: SurfaceParams

    def __init__(self, gains: SurfaceParams, model: PlantParams, period: float,
                 saturation: float) -> None:
        super().__init__(gains, model, period, saturation)
        #: (sigma, omega) of the controller's model (:func:`afm_ros.control.linearize.scales`)
        self.scales = lz.scales(self.model, self.derived)
        coords = lz.COORDINATES[self.gains.design][:-1]
        #: Slots of each design kind's x1 coordinates among the configured design's.
        self._slots = {kind: np.array([coords.index(c) for c in names[:-1]])
                       for kind, names in lz.COORDINATES.items()
                       if set(names[:-1]) <= set(coords)}
        self._k_keys = [f'K_LQ{kind}_{i}' for i in range(1, len(coords) + 1)
                        for kind in ('', '_scaled')]

    def reset(self) -> None:
        """Start a new run: no surface, no warm start, no reaching history, logs re-armed."""
        super().reset()
        self.surface: Surface | None = None
        #: (t, K_LQ) of the last HISTORY_DESIGNS redesigns (memory flat in run length)
        self.history: deque[tuple[float, np.ndarray]] = deque(maxlen=HISTORY_DESIGNS)
        self.design_report = ''
        self.relinearizations = 0
        self.design_fallbacks = 0
        self.violations = 0
        self.reached = False
        self._last_u = 0.0
        self._prev_state: np.ndarray | None = None
        self._logged: set[str] = set()
        self._k_diagnostics: dict[str, float] = {}
        self._k_new = False
        self._p_last: dict[str, np.ndarray] = {}     #: last P per design kind (warm start)
        self._weights: dict[str, tuple[np.ndarray, np.ndarray]] = {}   #: (Q1, R1) per kind
        # Per surface, fixed between redesigns: g . ref = _ref_base + g_z h_ref (ref is
        # affine in the set height, docs/CONTROL.md 1.2), and for equivalent_control
        # 'linearized' g . f_lin(x) = _lin_base + (g A) . x, g . B.
        self._ref_base = 0.0
        self._g_z = 0.0
        self._lin_base = 0.0
        self._g_a = np.zeros(0)
        self._g_b = 0.0
        self._prev_gx = 0.0     #: g . x of the previous tick on the current surface

    # -- design ---------------------------------------------------------------------
    def _weights_of(self, kind: str, q1: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Return (Q1, R1) of design ``kind``, built once (q1 per kind is fixed by the gains)."""
        weights = self._weights.get(kind)
        if weights is None:
            weights = self._weights[kind] = (np.diag(q1), np.array([[self.gains.r1]]))
        return weights

    def _solve(self, lin: lz.Linearization, kind: str, q1: np.ndarray
               ) -> tuple[lz.DesignModel, tuple[np.ndarray, np.ndarray] | None, list[str]]:
        """
        Return (design model, (K~, P) or None, problems) of design ``kind`` at ``lin``.

        K~ (1, n1) the scaled LQ slopes of Eq. 27, P (n1, n1) the Riccati solution; None
        with the ``problems`` that make the design ill-posed.
        """
        dm = lz.design_model(lin, self.model, self.derived, kind)
        a11, a12 = dm.partition()
        problems = []
        nyquist = math.pi / self.period
        # rho(A11) <= ||A11||_F: the eigenvalues are needed only when the bound is above.
        if lz.above_nyquist_bound(a11, dm.omega, nyquist):
            smallest, largest = (dm.omega * m for m in lz.eigen_range(a11))
            if largest > nyquist:
                # A surface that weights modes the sampled controller cannot act on.
                problems.append(
                    f'ill-conditioned: A11 has modes up to {largest:.2g} rad/s (|lambda| '
                    f'spans {math.log10(largest / smallest):.0f} decades), above the Nyquist '
                    f'rate pi/T = {nyquist:.2g} rad/s of the control period')
        # The paper's full design keeps the checked path: its PBH test is what names the
        # numerically uncontrollable particle/bristle modes (margin 1e-10, docs/CONTROL.md).
        weights = self._weights_of(kind, q1)
        k, p, more = lz.lq_gain(a11, a12, weights[0], weights[1], dm.names[:-1],
                                p0=self._p_last.get(kind), fast=kind == 'reduced')
        problems += more
        if problems or k is None or p is None:   # lq_gain: K and P None iff problems
            return dm, None, problems
        self._p_last[kind] = p
        return dm, (k, p), problems

    def _reduced_fast(self, obs: Observation, q1: np.ndarray
                      ) -> tuple[lz.Linearization, lz.DesignModel,
                                 tuple[np.ndarray, np.ndarray]] | None:
        """
        Return (lin, reduced design model, (K~, P)) from one kernel call, or None.

        :func:`afm_ros.control.linearize.reduced_design`: the answer :meth:`_solve` gives
        when its fast path certifies at once (the same kernels, the same bits), without
        its ~20 small numpy calls; None sends the redesign down the general path.
        """
        weights = self._weights_of('reduced', q1)
        found = lz.reduced_design(self.packed, obs.t, obs.state, self._last_u,
                                  obs.stage_position, self.derived, *self.scales,
                                  self.period, weights[0], weights[1],
                                  self._p_last.get('reduced'))
        if found is None:
            return None
        lin, dm, k, p = found
        self._p_last['reduced'] = p
        return lin, dm, (k, p)

    def redesign(self, obs: Observation) -> Surface:
        """Linearize at ``obs`` and design the surface; keep the last one if that fails."""
        g = self.gains
        q1 = np.asarray(g.q1, dtype=float)
        gain: tuple[np.ndarray, np.ndarray] | None = None
        fast = self._reduced_fast(obs, q1) if g.design == 'reduced' else None
        if fast is None:
            lin = lz.linearize(self.packed, obs.t, obs.state, self._last_u,
                               obs.stage_position)
        else:
            lin, dm, gain = fast
        self.relinearizations += 1
        full_ok = False
        if g.design == 'full':
            dm, gain, problems = self._solve(lin, 'full', q1)
            full_ok = gain is not None
            if gain is None:
                self.design_fallbacks += 1
                self._report(obs.t, 'full-state design (paper) is ill-posed: '
                             + '; '.join(problems) + '. Falling back to the reduced design '
                             '(x1 = [theta, e_z, theta_dot]) with the Q1 weights of those '
                             'coordinates, K = 0 for y_p, y_p_dot, b_p')
                kept = ('theta', 'e_z', 'theta_dot')
                q1 = q1[[lz.COORDINATES['full'].index(c) for c in kept]]
        if gain is None:
            dm, gain, problems = self._solve(lin, 'reduced', q1)
            if gain is None:
                self.design_fallbacks += 1
                if self.surface is not None:
                    self._report(obs.t, 'reduced design failed: ' + '; '.join(problems)
                                 + '. Keeping the previous surface')
                    return self.surface
                # Height-only surface: de_z/dt = z_dot, K~ = sqrt(q/r) solves Eq. 27.
                self._report(obs.t, 'reduced design failed: ' + '; '.join(problems)
                             + '. Using the height-only surface s = z_dot + K e_z')
                k = np.zeros((1, 3))
                k[0, 1] = math.sqrt(q1[1] / g.r1)
                gain = k, np.diag([0.0, math.sqrt(q1[1] * g.r1), 0.0])
        k, p = gain
        k_scaled = np.ascontiguousarray(k, dtype=float).ravel()
        k_si, gradient = lz.surface_gradient(k_scaled, dm.sigma, dm.transform,
                                             lz.INDEX[dm.kind], len(obs.state))  # [K, 1] T
        surface = Surface(lin=lin, design=dm, k=k_si, k_scaled=k_scaled, p=p,
                          gradient=gradient, full_ok=full_ok)
        self.surface = surface
        self._cache_surface(surface)
        k_full = self.k_full(surface)
        self.history.append((obs.t, k_full))
        # Published with every tick's diagnostics; they change only here.
        values = np.empty(2 * len(k_full))     # K_LQ_1, K_LQ_scaled_1, K_LQ_2, ...
        values[0::2] = k_full
        values[1::2] = self._configured(surface, k_scaled)
        self._k_diagnostics = dict(zip(self._k_keys, values.tolist()))
        self._k_new = True
        return surface

    def k_full(self, surface: Surface) -> np.ndarray:
        """K_LQ in the coordinates of the configured design (zeros where it fell back)."""
        return self._configured(surface, surface.k)

    def _configured(self, surface: Surface, values: np.ndarray) -> np.ndarray:
        """``values`` over the surface's design coordinates, in the configured design's."""
        out = np.zeros(len(lz.COORDINATES[self.gains.design]) - 1)
        out[self._slots[surface.design.kind]] = values
        return out

    def _report(self, t: float, message: str) -> None:
        self.design_report = f't = {t:.6g} s: {message}'
        key = message.split(':')[0]
        if key not in self._logged:   # once per kind of failure; counts are diagnostics
            self._logged.add(key)
            LOG.warning('%s: %s', self.name, self.design_report)

    def _cache_reference(self, sf: Surface) -> None:
        """Precompute g . ref (affine in the set height) and g . x_prev of a new surface."""
        ref0 = lz.reference(sf.lin, sf.design.kind, self.derived,
                            self.model.geometry.set_height, 0.0)
        self._ref_base = float(sf._g_kept @ ref0)
        self._g_z = float(sf.gradient[dynamics.Z])
        if self._prev_state is not None:   # the reaching check compares on one surface
            self._prev_gx = float(sf.gradient @ self._prev_state)

    @abstractmethod
    def _cache_surface(self, sf: Surface) -> None:
        """Precompute what each tick of the reaching law needs of a new surface ``sf``."""

    # -- control --------------------------------------------------------------------
    def _surface_at(self, obs: Observation) -> Surface:
        """Return the surface of tick ``obs.t``: redesigned when none is or one is due."""
        sf = self.surface
        if sf is None or redesign_due(obs.t, sf.lin.t, self.gains.relinearization_period):
            return self.redesign(obs)
        return sf

    def _end_tick(self, x: np.ndarray, s: float, gx: float, g_ref: float, u: float) -> float:
        """
        Close a tick on the current surface and return ``u``, the unsaturated command [N].

        Counts the reaching condition (Eq. 30), keeps x and g . x for the next tick, and
        writes the counters and (after a redesign) the K_LQ values after the caller's own
        diagnostics.
        """
        self._check_reaching(s, g_ref)
        self._prev_state = x.copy()
        self._prev_gx = gx
        self._last_u = u
        d = self._diagnostics
        d['reaching_violations'] = float(self.violations)
        d['reached'] = float(self.reached)
        d['relinearizations'] = float(self.relinearizations)
        d['design_fallbacks'] = float(self.design_fallbacks)
        if self._k_new:
            d.update(self._k_diagnostics)   # they change only at a redesign
            self._k_new = False
        return u

    def _check_reaching(self, s: float, g_ref: float) -> None:
        """Count ticks outside the boundary layer where |s| did not decrease (Eq. 30)."""
        phi = self.gains.boundary_layer
        if self._prev_state is not None and self.reached:
            s_prev = self._prev_gx - g_ref   # the previous state on the current surface
            if abs(s_prev) > phi and s_prev * (s - s_prev) >= 0.0:
                self.violations += 1
        if abs(s) <= phi:
            self.reached = True

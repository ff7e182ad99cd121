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
Discrete-time optimal sliding mode with a lumped-disturbance estimate (issue 13).

The surface is the paper's (Eqs. 23-27, :mod:`.smc`): every ``relinearization_period``
the controller's model is linearized at the observed state (Eq. 21), and the LQ problem of
Eqs. 24-27 on the reduced regular form gives s = g . (x[kept] - ref). What changes is the
reaching law: it is designed for the sampled system the controller actually drives (a
zero-order hold of period T), not for the continuous one (docs/CONTROL.md section 4).

Sampled prediction. About the observed state x_k the linearized kept dynamics are
x_dot = f(x_k, 0) + A (x - x_k) + B u (A = df/dx on the kept states at the redesign point,
f and B of the model at x_k: the successive linearization of Eq. 21 refreshed each tick),
whose exact ZOH step is::

    x_k+1 = x_k + Gamma (f(x_k, 0) + B u_k),   Gamma = int_0^T exp(A tau) dtau

so s_k+1 = s_k + h . (f_k + B u_k) + d_k with h = g Gamma and d_k what the model misses
(model error, the fast particle/bristle states left out, unmodelled forces). The command
puts s_k+1 on the reaching law s_k+1 = rho s_k - M |h . B| sat(s_k / phi), with the
previous tick's estimate of d::

    u_k = (rho s_k - s_k - h . f_k - d^_k) / (h . B) - M sat(s_k / phi) sign(h . B)
    d^_k+1 = d^_k + L (g . (x_k+1 - x^_k+1) - d^_k)     x^_k+1: the prediction above

On the nominal linear model, s_k+1 = (rho - M |h . B| / phi) s_k + (d - d^_k) inside the
boundary layer, and d - d^ decays as (1 - L)^k: the closed loop of the sampled system has
the eigenvalues rho - M |h . B| / phi, 1 - L and the sampled sliding dynamics
(:func:`sampled_poles`). A constant d is cancelled exactly; a slowly varying one leaves
s = O(T^2) (Su, Drakunov and Ozguner, IEEE TAC 45(3), 2000).
"""

from __future__ import annotations

from dataclasses import dataclass
import math

from numba import njit
import numpy as np

from afm_ros.control import linearize as lz
from afm_ros.control.base import Observation
from afm_ros.control.common import boundary_layer_switch_jit, saturate_jit
from afm_ros.control.smallmat import matmul_into, matvec
from afm_ros.control.surface import Surface, SurfaceController, SurfaceParams
from afm_ros.model import KERNEL_OPTIONS
from afm_ros.model.params import PlantParams
from afm_ros.params import param

#: Taylor terms of :func:`zoh_gamma` at ||A t|| <= 1/2: 0.5^17 / 17! ~ 2e-20.
TAYLOR_ORDER = 16


@dataclass(frozen=True, kw_only=True)
class DiscreteSmcParams(SurfaceParams):
    """Gains of the discrete-time optimal sliding mode (docs/CONTROL.md section 4)."""

    reaching_ratio: float = param('1', 'unit_interval', 'rho: s_k+1 = rho s_k on the '
                                  'nominal sampled model outside the switching term')
    estimator_gain: float = param('1', 'unit_interval', 'L: d^ += L (innovation); 1 is '
                                  'the one-step-delayed estimate, 0 switches it off')


@njit(**KERNEL_OPTIONS)
def zoh_gamma(a: np.ndarray, sigma: np.ndarray, period: float) -> np.ndarray:
    """
    Return Gamma = int_0^T exp(A tau) dtau (n, n) [s] of x_dot = A x, for a ZOH of ``period``.

    Scaling and squaring on the states scaled by ``sigma`` (n,) (the entries of A span many
    decades in SI, not once scaled): Taylor series of Phi = exp(A t) and Gamma(t) at
    t = T / 2^j with ||A t||_1 <= 1/2 (terms to order :data:`TAYLOR_ORDER`, truncation
    below 1e-15 relative), then j doublings Gamma(2t) = (I + Phi(t)) Gamma(t),
    Phi(2t) = Phi(t)^2. A numba kernel: ~3 us for the 4 x 4 of the reduced design, where
    the same steps in numpy took ~140 us (one Python call per small product); scipy's
    expm of the Van Loan block gives the same to rounding at ~8 ms per 8 x 8 call here.
    """
    n = a.shape[0]
    scaled = np.empty((n, n))
    for i in range(n):
        for j in range(n):
            scaled[i, j] = a[i, j] * sigma[j] / sigma[i]
    norm = 0.0
    for j in range(n):
        column = 0.0
        for i in range(n):
            column += abs(scaled[i, j])
        norm = max(norm, column)
    norm *= period
    doublings = max(0, math.ceil(math.log2(norm / 0.5))) if norm > 0.5 else 0
    t = period / 2.0 ** doublings
    at = scaled * t
    term = np.eye(n)
    work = np.empty((n, n))
    phi = np.eye(n)
    gamma = np.eye(n)           # sum of (A t)^k / (k + 1)!, times t below
    for k in range(1, TAYLOR_ORDER + 1):
        matmul_into(work, term, at, 1.0 / k)
        term, work = work, term
        for r in range(n):
            for c in range(n):
                phi[r, c] += term[r, c]
                gamma[r, c] += term[r, c] / (k + 1)
    gamma *= t
    for _ in range(doublings):
        matmul_into(work, phi, gamma, 1.0)
        gamma += work
        matmul_into(work, phi, phi, 1.0)
        phi, work = work, phi
    for r in range(n):
        for c in range(n):
            gamma[r, c] *= sigma[r] / sigma[c]
    return gamma


@njit(**KERNEL_OPTIONS)
def kept_zoh(a_full: np.ndarray, index: np.ndarray, sigma: np.ndarray, period: float,
             g_kept: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Return (Gamma, h = g Gamma) of the kept block A[index, index] (:func:`zoh_gamma`)."""
    n = index.shape[0]
    a = np.empty((n, n))
    for i in range(n):
        for j in range(n):
            a[i, j] = a_full[index[i], index[j]]
    gamma = zoh_gamma(a, sigma, period)
    return gamma, matvec(gamma.T, g_kept)


#: The prediction of a controller that has not ticked yet (:func:`sampled_law`).
_NO_PREDICTION = np.zeros(0)
_NO_PREDICTION.flags.writeable = False


@njit(**KERNEL_OPTIONS)
def sampled_law(packed: np.ndarray, x: np.ndarray, stage_position: float, index: np.ndarray,
                g_kept: np.ndarray, gradient: np.ndarray, gamma: np.ndarray, h: np.ndarray,
                predicted: np.ndarray, disturbance: float, estimator_gain: float,
                reaching_ratio: float, g_ref: float, boundary_layer: float,
                switching_gain: float, saturation: float
                ) -> tuple[float, float, float, float, float, float, float, np.ndarray]:
    """
    Return one tick of the sampled reaching law and estimate (module docstring).

    On the surface g (``g_kept`` over the kept states ``index``, ``gradient`` over all
    seven) with ZOH ``gamma`` and h = g Gamma: the innovation of the last tick's
    ``predicted`` kept state (empty before the first tick) updates ``disturbance`` d^; then
    s = g . x - ``g_ref``, f and B of the model at x
    (:func:`afm_ros.control.linearize.drift_and_input`), u_eq, the
    switching term (:func:`afm_ros.control.common.boundary_layer_switch`) and the next
    prediction under the saturated command. Returns (u unsaturated [N], s [m/s], g . x,
    u_eq [N], switching [N], h . B, d^ [m/s], x^_k+1 on the kept states). One compiled
    call: with the same steps in numpy a tick took 20.9 us, with it 7.2 us
    (``benchmarks/controller_speed.py``, medians).
    """
    n = index.shape[0]
    if predicted.shape[0] == n:
        innovation = 0.0
        for i in range(n):
            innovation += g_kept[i] * (x[index[i]] - predicted[i])
        disturbance += estimator_gain * (innovation - disturbance)
    gx = 0.0
    for i in range(x.shape[0]):
        gx += gradient[i] * x[i]
    s = gx - g_ref
    f_zero, b_vec = lz.drift_and_input(packed, x, stage_position)
    h_b = 0.0
    h_f = 0.0
    for i in range(n):
        h_b += h[i] * b_vec[index[i]]
        h_f += h[i] * f_zero[index[i]]
    u_eq = ((reaching_ratio - 1.0) * s - h_f - disturbance) / h_b
    switching = boundary_layer_switch_jit(s, boundary_layer, switching_gain, h_b)
    u = u_eq + switching
    applied = saturate_jit(u, saturation)
    nxt = np.empty(n)
    for i in range(n):
        acc = 0.0
        for j in range(n):
            k = index[j]
            acc += gamma[i, j] * (f_zero[k] + b_vec[k] * applied)
        nxt[i] = x[index[i]] + acc
    return u, s, gx, u_eq, switching, h_b, disturbance, nxt


class DiscreteSmcController(SurfaceController):
    """Sampled reaching law and disturbance estimate on the paper's surface; see the module."""

    name = 'discrete_smc'
    Params = DiscreteSmcParams
    gains: DiscreteSmcParams

    def __init__(self, gains: DiscreteSmcParams, model: PlantParams, period: float,
                 saturation: float) -> None:
        super().__init__(gains, model, period, saturation)
        #: Per design kind: the kept states' scales.
        self._kept_sigma = {kind: self.scales[0][index] for kind, index in lz.INDEX.items()}

    def reset(self) -> None:
        """Start a new run: the surface's state, and no disturbance estimate or prediction."""
        super().reset()
        self.disturbance = 0.0              #: d^ [m/s]: lumped disturbance of s per period
        self.gamma = np.zeros((0, 0))       #: ZOH Gamma of the current surface (kept states)
        self._h = np.zeros(0)               #: g Gamma over the kept states
        self._predicted: np.ndarray | None = None   #: x^_k+1 on the kept states

    def _cache_surface(self, sf: Surface) -> None:
        """Precompute what each tick needs of a new surface: reference terms, ZOH step."""
        self._cache_reference(sf)
        self.gamma, self._h = kept_zoh(sf.lin.a, sf._index, self._kept_sigma[sf.design.kind],
                                       self.period, sf._g_kept)

    def _compute(self, obs: Observation) -> float:
        g = self.gains
        x = obs.state
        sf = self._surface_at(obs)
        predicted = self._predicted
        g_ref = self._ref_base + self._g_z * obs.set_height
        u, s, gx, u_eq, switching, h_b, self.disturbance, self._predicted = sampled_law(
            self.packed, x, obs.stage_position, sf._index, sf._g_kept, sf.gradient,
            self.gamma, self._h, _NO_PREDICTION if predicted is None else predicted,
            self.disturbance, g.estimator_gain, g.reaching_ratio, g_ref,
            g.boundary_layer, g.switching_gain, self.saturation)
        d = self._diagnostics
        d['s'] = s
        d['u_eq'] = u_eq
        d['switching'] = switching
        d['b_s'] = h_b
        d['disturbance'] = self.disturbance
        return self._end_tick(x, s, gx, g_ref, u)

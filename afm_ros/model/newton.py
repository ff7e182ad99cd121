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
Simplified Newton iteration of the Radau IIA stages and its starting guess.

RADAU5's iteration (Hairer & Wanner, Solving ODEs II, Sec. IV.8) on the transformed stage
increments W = T^-1 Z with the factors of :func:`afm_ros.model.linalg._factor`; it starts
from the previous step's collocation polynomial extrapolated to the new stages
(:func:`_extrapolate`). The contraction rate theta decides whether the caller keeps J
(THETA_KEEP_J) and, when convergence is predicted to fail, how far to shrink the step.
"""
from __future__ import annotations

import math

from numba import njit
import numpy as np

from afm_ros.model import KERNEL_OPTIONS
from afm_ros.model.dynamics import rhs_into
from afm_ros.model.linalg import _solve
from afm_ros.model.tableau import ALPHA, BETA, C, GAMMA, T, TI

NEWTON_MAXITER = 7
#: Keep J after a step whose Newton contraction rate is at most this (RADAU5's THET).
THETA_KEEP_J = 0.05
EPS = np.finfo(float).eps
#: Newton outcomes (:func:`_newton`).
CONVERGED, SLOW, DIVERGED = 0, 1, 2


@njit(**KERNEL_OPTIONS)
def _extrapolate(z_prev: np.ndarray, h_old: float, h: float, z: np.ndarray) -> None:
    """
    Newton's start: the last step's collocation polynomial at the new stages.

    The polynomial takes the values 0, Z_1, Z_2, Z_3 (increments from the last step's
    start) at s = 0, c_1, c_2, 1 (s in units of h_old); the new stages sit at
    s = 1 + c_i h / h_old, and their increments are from the new start, u(1) = Z_3.
    """
    r = h / h_old
    for i in range(3):
        s = 1.0 + C[i] * r
        # The three basis values first, then one pass over the state: the same operations
        # as summing into z per basis function, but the divisions no longer wait on
        # stores to z (which the compiler cannot prove apart from z_prev).
        l0 = _basis(s, 0)
        l1 = _basis(s, 1)
        l2 = _basis(s, 2)
        for k in range(z.shape[1]):
            acc = -z_prev[2, k]
            acc += l0 * z_prev[0, k]
            acc += l1 * z_prev[1, k]
            acc += l2 * z_prev[2, k]
            z[i, k] = acc


@njit(**KERNEL_OPTIONS)
def _basis(s: float, j: int) -> float:
    """Lagrange basis l_j(s) on the nodes 0, c_1, c_2, c_3 with l_j(0) = 0 (j: c_j+1)."""
    lj = s / C[j]
    for m in range(3):
        if m != j:
            lj *= (s - C[m]) / (C[j] - C[m])
    return lj


@njit(**KERNEL_OPTIONS)
def _newton(t: float, x: np.ndarray, h: float, p: np.ndarray, u: float, vel: float,
            yc0: float, t0: float, z: np.ndarray, mats: np.ndarray, lu_c: np.ndarray,
            piv: np.ndarray, sc: np.ndarray, tol: float, faccon: float, scr: np.ndarray,
            dc: np.ndarray) -> tuple[int, int, float, float, int, float]:
    """
    Simplified Newton on the transformed stages W = T^-1 Z (RADAU5's iteration).

    Updates z (3, n) in place; scr (10, n) and dc (n,) complex are scratch. ``faccon``
    is the last step's theta / (1 - theta) (> 0); the first iteration's stopping test
    uses faccon ** 0.8, as RADAU5 does, computed only when the test needs its value (the
    pow is ~20 ns, and the bounds of the test settle most first iterations without it).
    Returns (outcome, iterations, theta, faccon, n_rhs, step factor after a failure).
    """
    n = x.shape[0]
    w = scr[0:3]
    for k in range(3):
        for i in range(n):
            w[k, i] = TI[k, 0] * z[0, i] + TI[k, 1] * z[1, i] + TI[k, 2] * z[2, i]
    f = scr[3:6]
    dr = scr[6]
    xs = scr[7]
    isc = scr[8]  # 1 / sc: the norm multiplies (scr[8:] is the error estimate's, later)
    for i in range(n):
        isc[i] = 1.0 / sc[i]
    gh, ah, bh = GAMMA / h, ALPHA / h, BETA / h
    theta = THETA_KEEP_J
    dyno_old = 1.0
    thq_old = 1.0
    for it in range(NEWTON_MAXITER):
        for j in range(3):
            for i in range(n):
                xs[i] = x[i] + z[j, i]
            rhs_into(f[j], t + C[j] * h, xs, p, u, vel, yc0, t0)
        acc = 0.0
        for i in range(n):
            g0 = TI[0, 0] * f[0, i] + TI[0, 1] * f[1, i] + TI[0, 2] * f[2, i]
            g1 = TI[1, 0] * f[0, i] + TI[1, 1] * f[1, i] + TI[1, 2] * f[2, i]
            g2 = TI[2, 0] * f[0, i] + TI[2, 1] * f[1, i] + TI[2, 2] * f[2, i]
            dr[i] = g0 - gh * w[0, i]
            dc[i] = complex(g1 - (ah * w[1, i] - bh * w[2, i]),
                            g2 - (bh * w[1, i] + ah * w[2, i]))
            acc += dr[i] + g1 + g2
        if not math.isfinite(acc):
            return DIVERGED, it + 1, 1.0, 1.0, 3 * (it + 1), 0.5
        _solve(mats[1], piv[0], dr)
        _solve(lu_c, piv[1], dc)
        acc = 0.0
        for i in range(n):
            a, b, c = dr[i] * isc[i], dc[i].real * isc[i], dc[i].imag * isc[i]
            acc += a * a + b * b + c * c
        dyno = math.sqrt(acc / (3 * n))
        if not math.isfinite(dyno):
            return DIVERGED, it + 1, 1.0, 1.0, 3 * (it + 1), 0.5
        if it >= 1:
            thq = dyno / dyno_old
            theta = thq if it == 1 else math.sqrt(thq * thq_old)
            thq_old = thq
            if theta >= 0.99:
                return DIVERGED, it + 1, theta, faccon, 3 * (it + 1), 0.5
            faccon = theta / (1.0 - theta)
            left = NEWTON_MAXITER - 1 - it
            dyth = faccon * dyno * theta ** left / tol
            if dyth >= 1.0:  # predicted not to converge within the iterations left
                q = max(1e-4, min(20.0, dyth))
                return SLOW, it + 1, theta, faccon, 3 * (it + 1), 0.8 * q ** (-1.0 / (4.0 + left))
        dyno_old = max(dyno, EPS)
        for i in range(n):
            w[0, i] += dr[i]
            w[1, i] += dc[i].real
            w[2, i] += dc[i].imag
        for k in range(3):
            for i in range(n):
                z[k, i] = T[k, 0] * w[0, i] + T[k, 1] * w[1, i] + T[k, 2] * w[2, i]
        if it == 0:
            # faccon ** 0.8 * dyno <= tol? faccon ** 0.8 >= min(faccon, 1) (faccon <= 1:
            # faccon ** 0.8 >= faccon; above 1: >= 1), so the test fails without the pow
            # when min(faccon, 1) * dyno > tol, the same decision bit for bit.
            if min(faccon, 1.0) * dyno > tol:
                continue
            faccon = faccon ** 0.8
        if faccon * dyno <= tol:
            return CONVERGED, it + 1, theta, faccon, 3 * (it + 1), 1.0
    return DIVERGED, NEWTON_MAXITER, theta, faccon, 3 * NEWTON_MAXITER, 0.5

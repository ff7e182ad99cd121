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
Fast solver of the small CARE of a redesign (Eq. 27): Newton-Kleinman with certificates.

The sliding-surface design (3 states, 1 input) and the LQR (4 states) solve
P A + A'P - P B R^-1 B'P + Q = 0 every redesign, on scaled models whose coefficients
change little from one redesign to the next. Newton-Kleinman (Kleinman 1968) solves it as
a sequence of Lyapunov equations: with K_k = R^-1 B'P_k and A_k = A - B K_k,

    A_k' P_k+1 + P_k+1 A_k + Q + K_k' R K_k = 0,

each one a Kronecker linear system of n^2 unknowns (9 or 16 here), solved by Gaussian
elimination in a numba kernel. If K_0 is stabilizing, every K_k is and P_k decreases
monotonically to the stabilizing solution, quadratically near it. K_0 comes from the
previous redesign's P (warm start: 1-3 steps along a run) or, without one or when the warm
start fails, from Bass's method (the Lyapunov equation of the anti-stable A + beta I, any
beta > rho(A)), which stabilizes any controllable (A, B).

The answer is certified, not trusted: Newton converged (relative step of P below
:data:`STEP_TOLERANCE`), its relative Riccati residual is below the caller's tolerance
(Frobenius norms, which bound the spectral ones), P > 0 (Cholesky pivots), and the closed
loop A - B K is stable, proven by the Lyapunov inequality (A - B K)'P + P (A - B K) < 0
(Cholesky again; when Q is singular this inequality is not strict and the caller checks
the eigenvalues instead). A stabilizing solution implies (A, B) stabilizable, so the PBH
test is not needed on success. Any failure returns a status; the caller then takes the
checked path (:func:`afm_ros.control.linearize.lq_gain`), which names the problem.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from numba import njit
import numpy as np

from afm_ros.control.smallmat import matmul
from afm_ros.model import KERNEL_OPTIONS  # (also sets the compiled-kernel cache folder)

#: Newton stops when ||P_k+1 - P_k||_F <= STEP_TOLERANCE ||P_k+1||_F, or when a step below
#: STAGNATION ||P_k+1||_F is no smaller than the one before (rounding reached).
STEP_TOLERANCE = 1e-13
STAGNATION = 1e-9
#: Newton steps allowed (from Bass's K_0 ~10-20 are typical, warm starts 1-3).
MAX_ITERATIONS = 60

# Status codes of :func:`care_newton`.
OK = 0
SINGULAR = 1        #: a Lyapunov system or Bass's Z was singular (or not finite)
NOT_CONVERGED = 2   #: no convergence within MAX_ITERATIONS
RESIDUAL = 3        #: converged but the residual exceeds the tolerance
NOT_POSITIVE = 4    #: P is not positive definite
LYAPUNOV = 5        #: P > 0 but (A - BK)'P + P(A - BK) < 0 does not hold (check eigenvalues)
STATUS = ('ok', 'singular Lyapunov system', 'Newton-Kleinman did not converge',
          'residual above tolerance', 'P not positive definite',
          'closed loop not certified by the Lyapunov inequality')


@njit(**KERNEL_OPTIONS)
def _solve(m: np.ndarray, rhs: np.ndarray) -> tuple[np.ndarray, bool]:
    """Return (X, ok) of m X = rhs by Gaussian elimination with partial pivoting."""
    n = m.shape[0]
    a = m.copy()
    x = rhs.copy()
    scale = 0.0
    for i in range(n):
        for j in range(n):
            scale = max(scale, abs(a[i, j]))
    if not scale > 0.0 or not math.isfinite(scale):
        return x, False
    for col in range(n):
        piv = col
        for i in range(col + 1, n):
            if abs(a[i, col]) > abs(a[piv, col]):
                piv = i
        if abs(a[piv, col]) <= 1e-14 * scale:
            return x, False
        if piv != col:
            for j in range(n):
                a[col, j], a[piv, j] = a[piv, j], a[col, j]
            for j in range(x.shape[1]):
                x[col, j], x[piv, j] = x[piv, j], x[col, j]
        for i in range(col + 1, n):
            f = a[i, col] / a[col, col]
            if f != 0.0:
                for j in range(col, n):
                    a[i, j] -= f * a[col, j]
                for j in range(x.shape[1]):
                    x[i, j] -= f * x[col, j]
    for col in range(n - 1, -1, -1):
        for j in range(x.shape[1]):
            acc = x[col, j]
            for k in range(col + 1, n):
                acc -= a[col, k] * x[k, j]
            x[col, j] = acc / a[col, col]
    for i in range(n):
        for j in range(x.shape[1]):
            if not math.isfinite(x[i, j]):
                return x, False
    return x, True


@njit(**KERNEL_OPTIONS)
def _lyapunov(ac: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, bool]:
    """Return (X, ok): the symmetric solution of ac' X + X ac + w = 0 (Kronecker form)."""
    n = ac.shape[0]
    m = np.zeros((n * n, n * n))
    rhs = np.empty((n * n, 1))
    for i in range(n):
        for j in range(n):
            r = i * n + j    # X[i, j], row-major
            rhs[r, 0] = -w[i, j]
            for k in range(n):
                m[r, k * n + j] += ac[k, i]   # (ac' X)[i, j]
                m[r, i * n + k] += ac[k, j]   # (X ac)[i, j]
    v, ok = _solve(m, rhs)
    x = np.empty((n, n))
    for i in range(n):
        for j in range(n):
            x[i, j] = 0.5 * (v[i * n + j, 0] + v[j * n + i, 0])
    return x, ok


@njit(**KERNEL_OPTIONS)
def _positive_definite(s: np.ndarray) -> bool:
    """Return whether the symmetric s is positive definite (Cholesky pivots > 0)."""
    n = s.shape[0]
    low = np.zeros((n, n))
    for j in range(n):
        d = s[j, j]
        for k in range(j):
            d -= low[j, k] * low[j, k]
        if not d > 0.0:
            return False
        low[j, j] = math.sqrt(d)
        for i in range(j + 1, n):
            acc = s[i, j]
            for k in range(j):
                acc -= low[i, k] * low[j, k]
            low[i, j] = acc / low[j, j]
    return True


@njit(**KERNEL_OPTIONS)
def _bass_start(a: np.ndarray, brb: np.ndarray) -> tuple[np.ndarray, bool]:
    """
    Return (P_0, ok) with R^-1 B'P_0 stabilizing (Bass's method; needs (A, B) controllable).

    For beta > rho(A), A + beta I is anti-stable and (A + beta I) Z + Z (A + beta I)' =
    2 B R^-1 B' has Z > 0; then A - B R^-1 B' Z^-1 satisfies A_c Z + Z A_c' = -2 beta Z.
    """
    n = a.shape[0]
    beta = 1.0 + np.sqrt(np.sum(a * a))   # ||A||_F >= rho(A)
    ac = -(a + beta * np.eye(n)).T
    z, ok = _lyapunov(ac, 2.0 * brb)
    if not ok:
        return z, False
    p0, ok = _solve(z, np.eye(n))
    return 0.5 * (p0 + p0.T), ok


@njit(**KERNEL_OPTIONS)
def _newton(a: np.ndarray, b: np.ndarray, q: np.ndarray, r: np.ndarray, r_inv: np.ndarray,
            p: np.ndarray) -> tuple[np.ndarray, int, int]:
    """Return (P, status, steps): Newton-Kleinman from P_0 = ``p`` until P stops moving."""
    previous = math.inf
    for steps in range(1, MAX_ITERATIONS + 1):
        k = matmul(r_inv, matmul(b.T, p))
        pn, ok = _lyapunov(a - matmul(b, k), q + matmul(matmul(k.T, r), k))
        if not ok:
            return pn, SINGULAR, steps
        step = np.sqrt(np.sum((pn - p) ** 2)) / np.sqrt(np.sum(pn * pn))
        p = pn
        # Quadratic convergence ends at the rounding level of the Lyapunov solves: a step
        # that no longer shrinks there is convergence too (the residual is checked after).
        if step <= STEP_TOLERANCE or (step <= STAGNATION and step >= previous):
            return p, OK, steps
        previous = step
    return p, NOT_CONVERGED, MAX_ITERATIONS


@njit(**KERNEL_OPTIONS)
def _certify(a: np.ndarray, b: np.ndarray, q: np.ndarray, brb: np.ndarray, p: np.ndarray,
             k: np.ndarray, tolerance: float) -> tuple[int, float]:
    """Return (status, relative residual) of a converged Newton iterate P, K = R^-1 B'P."""
    pa = matmul(p, a)
    res = pa + pa.T - matmul(matmul(p, brb), p) + q
    scale = max(np.sqrt(np.sum(pa * pa)), np.sqrt(np.sum(q * q)), 1e-300)
    residual = np.sqrt(np.sum(res * res)) / scale
    if not residual <= tolerance:
        return RESIDUAL, residual
    if not _positive_definite(p):
        return NOT_POSITIVE, residual
    ac = a - matmul(b, k)
    if not _positive_definite(-(matmul(ac.T, p) + matmul(p, ac))):
        return LYAPUNOV, residual
    return OK, residual


@njit(**KERNEL_OPTIONS)
def care_newton(a: np.ndarray, b: np.ndarray, q: np.ndarray, r: np.ndarray,
                p0: np.ndarray, warm: bool, tolerance: float
                ) -> tuple[np.ndarray, np.ndarray, int, int, float]:
    """
    Solve the CARE P A + A'P - P B R^-1 B'P + Q = 0 by certified Newton-Kleinman.

    Parameters
    ----------
    a : ndarray, shape (n, n)
        State matrix (scaled, dimensionless).
    b : ndarray, shape (n, m)
        Input matrix.
    q : ndarray, shape (n, n)
        Symmetric state weight, >= 0.
    r : ndarray, shape (m, m)
        Symmetric input weight, > 0.
    p0 : ndarray, shape (n, n)
        Warm start (the previous solution), used when ``warm``.
    warm : bool
        Start from ``p0``; if that does not certify, restart from Bass's method.
    tolerance : float
        Largest relative Riccati residual accepted.

    Returns
    -------
    (P (n, n), K = R^-1 B'P (m, n), status, Newton steps, relative residual); the status
    is one of the module's codes: :data:`OK` when every certificate holds,
    :data:`LYAPUNOV` when all but the closed-loop one do (the caller checks eigenvalues).

    """
    n = a.shape[0]
    r_inv, ok = _solve(r, np.eye(r.shape[0]))
    if not ok:
        return p0, np.zeros((b.shape[1], n)), SINGULAR, 0, math.inf
    brb = matmul(matmul(b, r_inv), b.T)
    total = 0
    p, k = p0, np.zeros((b.shape[1], n))
    status, residual = SINGULAR, math.inf
    for attempt in range(2):
        if attempt == 0:
            if not warm:
                continue
            start = p0.copy()
        else:
            start, ok = _bass_start(a, brb)
            if not ok:
                return start, k, SINGULAR, total, math.inf
        p, status, steps = _newton(a, b, q, r, r_inv, start)
        total += steps
        k = matmul(r_inv, matmul(b.T, p))
        if status == OK:
            status, residual = _certify(a, b, q, brb, p, k, tolerance)
            if status == OK or status == LYAPUNOV:
                break
    return p, k, status, total, residual


class CareSolution(NamedTuple):
    """What :func:`solve` found: P, K, and how (status code, Newton steps, residual)."""

    p: np.ndarray
    k: np.ndarray
    status: int
    steps: int
    residual: float

    @property
    def ok(self) -> bool:
        """Whether P is the certified stabilizing solution."""
        return self.status == OK


def warm_start(p0: np.ndarray | None, n: int) -> tuple[np.ndarray, bool]:
    """
    Return (P_0, warm) of :func:`care_newton` for an n x n CARE: ``p0`` when it fits.

    A non-finite ``p0`` is passed on: it fails to certify, and Bass's start takes over.
    """
    if p0 is not None and p0.shape == (n, n):
        return np.ascontiguousarray(p0, dtype=float), True
    return np.zeros((n, n)), False


def kernel_tolerance(tolerance: float, n: int) -> float:
    """Return the Frobenius residual bound of :func:`care_newton` that implies ``tolerance``."""
    return tolerance / math.sqrt(n)


def solve(a: np.ndarray, b: np.ndarray, q: np.ndarray, r: np.ndarray,
          p0: np.ndarray | None = None, tolerance: float = 1e-8) -> CareSolution:
    """
    Solve the CARE by :func:`care_newton`, warm-started from ``p0`` when it is given.

    ``tolerance`` bounds the relative residual in spectral norm, as the checked path of
    :func:`afm_ros.control.linearize.lq_gain` does; the kernel's Frobenius residual is held
    to tolerance / sqrt(n), which implies it. When Q is singular the Lyapunov certificate
    cannot be strict, and the closed-loop eigenvalues decide instead.
    """
    a = np.ascontiguousarray(a, dtype=float)
    b = np.ascontiguousarray(b, dtype=float)
    q = np.ascontiguousarray(q, dtype=float)
    r = np.ascontiguousarray(r, dtype=float)
    n = a.shape[0]
    start, warm = warm_start(p0, n)
    result = CareSolution(*care_newton(a, b, q, r, start, warm,
                                       kernel_tolerance(tolerance, n)))
    if result.status == LYAPUNOV:
        if np.linalg.eigvals(a - b @ result.k).real.max() < 0.0:
            return result._replace(status=OK)
        if warm:   # the warm start may have found a non-stabilizing solution: start cold
            return solve(a, b, q, r, None, tolerance)
    return result

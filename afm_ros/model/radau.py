"""
Compiled Radau IIA (order 5) integrator for the stiff plant, one control period at a time.

Why a dedicated integrator: the plant's Jacobian spans 8-9 decades (vertical mode 2.4e4
rad/s, LuGre bristle 5.6e10 rad/s) and slips last nanoseconds, so an L-stable implicit
method with a fresh Jacobian is needed, and per-step Python overhead would dominate (see
benchmarks/plant_speed.py). The method is the 3-stage Radau IIA collocation method (Hairer
& Wanner, Solving ODEs II, Sec. IV.8) with a simplified Newton iteration on the real
3n x 3n system, Hairer's embedded error estimate and the standard step-size controller.

The period's inputs (control force, stage velocity) are constants of the right-hand side,
and the last step is cut to end exactly at ``t1``: no part of one period's input leaks
into the next (zero-order hold).
"""
from __future__ import annotations

import math

from numba import njit
import numpy as np

from afm_ros.model.dynamics import jacobian, N_STATES, rhs

S6 = math.sqrt(6.0)
C = np.array([(4.0 - S6) / 10.0, (4.0 + S6) / 10.0, 1.0])
A = np.array([
    [(88.0 - 7.0 * S6) / 360.0, (296.0 - 169.0 * S6) / 1800.0, (-2.0 + 3.0 * S6) / 225.0],
    [(296.0 + 169.0 * S6) / 1800.0, (88.0 + 7.0 * S6) / 360.0, (-2.0 - 3.0 * S6) / 225.0],
    [(16.0 - S6) / 36.0, (16.0 + S6) / 36.0, 1.0 / 9.0],
])
#: Error estimate (Hairer & Wanner IV.8, eq. 8.20): gamma0 = 1/MU, e = E / MU.
MU = 3.0 + 3.0 ** (2.0 / 3.0) - 3.0 ** (1.0 / 3.0)
E = np.array([-13.0 - 7.0 * S6, -13.0 + 7.0 * S6, -1.0]) / 3.0
NEWTON_MAXITER = 6
EPS = np.finfo(float).eps

#: Status codes of :func:`integrate_period`.
OK, TOO_MANY_STEPS, STEP_TOO_SMALL, NOT_FINITE = 0, 1, 2, 3
#: Columns of the step log: t, then the state.
LOG_COLUMNS = 1 + N_STATES


@njit(cache=True)
def _lu_factor(m: np.ndarray, piv: np.ndarray) -> None:
    """In-place LU factorization with partial pivoting."""
    n = m.shape[0]
    for k in range(n):
        p = k
        big = abs(m[k, k])
        for i in range(k + 1, n):
            if abs(m[i, k]) > big:
                big = abs(m[i, k])
                p = i
        piv[k] = p
        if p != k:
            for j in range(n):
                tmp = m[k, j]
                m[k, j] = m[p, j]
                m[p, j] = tmp
        if m[k, k] == 0.0:
            continue
        inv = 1.0 / m[k, k]
        for i in range(k + 1, n):
            m[i, k] *= inv
            f = m[i, k]
            if f != 0.0:
                for j in range(k + 1, n):
                    m[i, j] -= f * m[k, j]


@njit(cache=True)
def _lu_solve(m: np.ndarray, piv: np.ndarray, b: np.ndarray) -> None:
    """Solve in place with the factors of :func:`_lu_factor`."""
    n = m.shape[0]
    for k in range(n):
        p = piv[k]
        if p != k:
            tmp = b[k]
            b[k] = b[p]
            b[p] = tmp
    for i in range(n):
        s = b[i]
        for j in range(i):
            s -= m[i, j] * b[j]
        b[i] = s
    for i in range(n - 1, -1, -1):
        s = b[i]
        for j in range(i + 1, n):
            s -= m[i, j] * b[j]
        b[i] = s / m[i, i]


@njit(cache=True)
def _norm(v: np.ndarray, scale: np.ndarray) -> float:
    acc = 0.0
    for i in range(v.shape[0]):
        r = v[i] / scale[i % scale.shape[0]]
        acc += r * r
    return math.sqrt(acc / v.shape[0])


# nogil: the plant node publishes the previous tick's stream topics from a second thread
# while this runs (afm_ros/nodes/plant_node.py).
@njit(cache=True, nogil=True)
def integrate_period(t0: float, t1: float, x0: np.ndarray, h0: float, p: np.ndarray,
                     u: float, vel: float, yc0: float, rtol: float, atol: np.ndarray,
                     scale: np.ndarray, max_steps: int, log: np.ndarray):
    """
    Advance x0 from t0 to exactly t1 with inputs held; log every accepted step.

    Parameters
    ----------
    t0 : float
        Period start [s].
    t1 : float
        Period end [s]; the last step lands on it exactly.
    x0 : ndarray, shape (7,)
        State at t0.
    h0 : float
        First trial step [s].
    p : ndarray
        Packed parameters (:func:`afm_ros.model.dynamics.pack`).
    u : float
        Control force [N], held.
    vel : float
        Stage velocity [m/s], held.
    yc0 : float
        Stage position at t0 [m].
    rtol : float
        Relative tolerance.
    atol : ndarray, shape (7,)
        Absolute tolerances.
    scale : ndarray, shape (7,)
        Typical state magnitudes (Jacobian steps).
    max_steps : int
        Step limit.
    log : ndarray, shape (max_steps + 1, 8)
        Receives (t, x) at t0 and after each accepted step.

    Returns
    -------
    (status, t, x, h_next, n_accepted, n_rejected, n_rhs)

    """
    n = N_STATES
    x = x0.copy()
    t = t0
    h = min(h0, t1 - t0)
    big = np.empty((3 * n, 3 * n))
    eim = np.empty((n, n))
    piv = np.empty(3 * n, dtype=np.int64)
    piv1 = np.empty(n, dtype=np.int64)
    z = np.empty(3 * n)
    res = np.empty(3 * n)
    err = np.empty(n)
    sc = np.empty(n)
    n_acc = 0
    n_rej = 0
    n_rhs = 0
    log[0, 0] = t
    log[0, 1:] = x
    tol = max(10.0 * EPS / rtol, min(0.03, rtol ** 0.5))
    rejected = False
    while t < t1:
        if n_acc + n_rej >= max_steps:
            return TOO_MANY_STEPS, t, x, h, n_acc, n_rej, n_rhs
        # A few ulps of t (a slip's arrest needs ~1e-13 s steps at any t), not a fraction.
        if h < 16.0 * EPS * abs(t) or h < 1e-22 or t + h == t:
            return STEP_TOO_SMALL, t, x, h, n_acc, n_rej, n_rhs
        last = False
        if t + h >= t1 - 1e-9 * h:
            h = t1 - t
            last = True
        f0 = rhs(t, x, p, u, vel, yc0, t0)
        jac = jacobian(t, x, p, u, vel, yc0, t0, scale)
        n_rhs += 1 + n + 1
        for i in range(n):
            sc[i] = atol[i] + rtol * abs(x[i])
        # Newton matrix I - h (A kron J).
        for bi in range(3):
            for bj in range(3):
                a = h * A[bi, bj]
                for i in range(n):
                    for j in range(n):
                        big[bi * n + i, bj * n + j] = -a * jac[i, j]
        for i in range(3 * n):
            big[i, i] += 1.0
        _lu_factor(big, piv)
        z[:] = 0.0
        converged = False
        rate = -1.0
        old = -1.0
        for k in range(NEWTON_MAXITER):
            fs0 = rhs(t + C[0] * h, x + z[0:n], p, u, vel, yc0, t0)
            fs1 = rhs(t + C[1] * h, x + z[n:2 * n], p, u, vel, yc0, t0)
            fs2 = rhs(t + C[2] * h, x + z[2 * n:3 * n], p, u, vel, yc0, t0)
            n_rhs += 3
            for bi in range(3):
                for i in range(n):
                    res[bi * n + i] = -z[bi * n + i] + h * (
                        A[bi, 0] * fs0[i] + A[bi, 1] * fs1[i] + A[bi, 2] * fs2[i])
            ok = True
            for i in range(3 * n):
                if not math.isfinite(res[i]):
                    ok = False
            if not ok:
                break
            _lu_solve(big, piv, res)
            z += res
            dnorm = _norm(res, sc)
            if old >= 0.0:
                rate = dnorm / old
            if rate >= 0.0 and (rate >= 1.0 or
                                rate ** (NEWTON_MAXITER - k) / (1.0 - rate) * dnorm > tol):
                break
            if dnorm == 0.0 or (rate >= 0.0 and rate / (1.0 - rate) * dnorm < tol):
                converged = True
                break
            old = dnorm
        if not converged:
            h *= 0.5
            rejected = True
            n_rej += 1
            continue
        x_new = x + z[2 * n:3 * n]
        # Error estimate: (I - h/MU J)^-1 (h/MU f0 + sum_i E_i Z_i / MU).
        for i in range(n):
            for j in range(n):
                eim[i, j] = -h / MU * jac[i, j]
            eim[i, i] += 1.0
        _lu_factor(eim, piv1)
        for i in range(n):
            err[i] = h / MU * f0[i] + (E[0] * z[i] + E[1] * z[n + i] + E[2] * z[2 * n + i]) / MU
        _lu_solve(eim, piv1, err)
        for i in range(n):
            sc[i] = atol[i] + rtol * max(abs(x[i]), abs(x_new[i]))
        enorm = _norm(err, sc)
        if enorm > 1.0 and (rejected or n_acc == 0):
            fe = rhs(t, x + err, p, u, vel, yc0, t0)
            n_rhs += 1
            for i in range(n):
                err[i] = h / MU * fe[i] + (E[0] * z[i] + E[1] * z[n + i]
                                           + E[2] * z[2 * n + i]) / MU
            _lu_solve(eim, piv1, err)
            enorm = _norm(err, sc)
        if not math.isfinite(enorm):
            h *= 0.25
            rejected = True
            n_rej += 1
            continue
        safety = 0.9 * (2 * NEWTON_MAXITER + 1) / (2 * NEWTON_MAXITER + k + 1)
        if enorm > 1.0:
            h *= max(0.2, safety * enorm ** -0.25)
            rejected = True
            n_rej += 1
            continue
        for i in range(n):
            if not math.isfinite(x_new[i]):
                return NOT_FINITE, t, x, h, n_acc, n_rej, n_rhs
        t = t1 if last else t + h
        x = x_new
        n_acc += 1
        log[n_acc, 0] = t
        log[n_acc, 1:] = x
        factor = 10.0 if enorm == 0.0 else min(10.0, safety * enorm ** -0.25)
        if rejected:
            factor = min(1.0, factor)
        h_trial = h * factor
        rejected = False
        if last:
            return OK, t, x, h_trial, n_acc, n_rej, n_rhs
        h = h_trial
    return OK, t, x, h, n_acc, n_rej, n_rhs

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
Compiled Radau IIA (order 5) integrator for the stiff plant, one control period at a time.

Why a dedicated integrator: the plant's Jacobian spans 8-9 decades (vertical mode 2.4e4
rad/s, LuGre bristle 5.6e10 rad/s) and slips last nanoseconds, so an L-stable implicit
method is needed, and per-step Python overhead would dominate (benchmarks/plant_speed.py).

Method: the 3-stage Radau IIA collocation method in the form of Hairer & Wanner's RADAU5
(Solving ODEs II, Sec. IV.8). The simplified-Newton matrix I - h (A x J) (21 x 21) is
split by T, the eigenvectors of A^-1 (T^-1 A^-1 T = [[gamma, 0, 0], [0, alpha, -beta],
[0, beta, alpha]]), into one real 7 x 7 system (gamma/h I - J) and one complex one
((alpha + i beta)/h I - J), each reduced to 4 x 4 by the position rows (RADAU5's M1
option, :mod:`afm_ros.model.linalg`). Newton starts from the previous step's collocation
polynomial, extrapolated; the error estimate is Hairer's embedded one (IV.8, eq. 8.20,
with the extra solve after a first or rejected step); the step size comes from the
predictive controller of Gustafsson (eq. 8.25), clamped to [h/5, 8 h], and after a Newton
failure to the step that failed (relaxed 1.5x per accepted step).

Reuse, with the workspace of :func:`new_workspace` owned by the caller and carried from one
period to the next. The Jacobian J is kept after every step whose Newton iteration
contracted by theta <= THETA_KEEP_J, the two factorizations as long as h is unchanged (the
controller's new h is kept equal to the old when it is within [1, 1.2] h, as in RADAU5).
This holds across a period boundary: the control force enters the right-hand side
additively and the stage velocity only through the stage position y_c(t), which is
continuous at the boundary, so J(t1, x) is the same under the old and the new inputs; only
f(t1, x) is recomputed. What invalidates the reuse:

- inside the kernel: a Newton iteration that converged slowly (theta > THETA_KEEP_J: new J
  at the next step), diverged or was predicted to fail, and an error-test rejection (both:
  new J unless it is fresh at this point; refactor for the new h); and, before a step, a
  particle speed |y_p_dot| more than JAC_V_RATIO from the one J was taken at (the bristle
  rows of J scale with it);
- from the caller (:func:`invalidate`): any jump of the state, e.g. the stage-velocity
  impulse of :func:`afm_ros.model.dynamics.stage_velocity_step`, or of t or of the stage
  position set from outside; new parameters need a new workspace. It discards J, the
  factors, the polynomial Newton starts from and the controller's memory (a cold start).

Reuse changes only the cost: Newton converges to the same collocation solution from any
start and with any usable J, and f(t0, x0) and the error estimate are always fresh. Newton
stops when its predicted remaining error is below sqrt(10 rtol) of the error scale (1e-3
at rtol 1e-7; RADAU5's FNEWT rule on its internal tolerance would give ~0.03).

The last step of a period is cut to end exactly at ``t1`` (zero-order hold: no part of one
period's input leaks into the next); steps are shortened to divide the rest of the period
evenly (no sliver at its end, and the same h from one quiet period to the next), and the
step the controller wanted is carried into the next period. Inside, time runs from t0
(the right-hand side depends on t - t0 only), so the step floor is a few ulps of that.

Event location at LuGre's |v| kink (y_p_dot = 0, where the bristle eigenvalue jumps by
~5e10 1/s): steps are cut to end on the crossing of the collocation polynomial, J is taken
on the side of the motion after it (:mod:`afm_ros.model.kinks`, which also has the
measured gain). The DMT kink (h = a0) is not located: it is crossed at the snap-in only.

Modules: the coefficients C, A, T, E in :mod:`afm_ros.model.tableau`; the reduced real and
complex LU in :mod:`afm_ros.model.linalg`; the Newton iteration and its start in
:mod:`afm_ros.model.newton`; the error estimate and the step-size control in
:mod:`afm_ros.model.stepcontrol`; the kink location in :mod:`afm_ros.model.kinks`. This
module holds the workspace and the step loop. All are kernel sources of the cache key
(:data:`afm_ros.model.KERNEL_SOURCES`).
"""
from __future__ import annotations

import math

from numba import njit
import numpy as np

from afm_ros.model import KERNEL_OPTIONS
from afm_ros.model.dynamics import N_STATES, rhs_into, separation_and_force, YP_DOT
from afm_ros.model.jacobian import jacobian_into
from afm_ros.model.kinks import (
    _crossing,
    _lands_on_crossing,
    KINK_DELTA,
    KINK_GAP,
    KINK_MIN_STEP,
    KINK_REFINE,
    KINK_SLIVER,
)
from afm_ros.model.linalg import _factor
from afm_ros.model.newton import _extrapolate, _newton, CONVERGED, EPS, THETA_KEEP_J
from afm_ros.model.stepcontrol import _error_norm, _split, _step_quotient, KEEP_H, SAFETY

#: Status codes of :func:`integrate_period`.
OK, TOO_MANY_STEPS, STEP_TOO_SMALL, NOT_FINITE = 0, 1, 2, 3
#: Columns of the step log: t, then the state.
LOG_COLUMNS = 1 + N_STATES
#: Scalars of the workspace ``work``: the step wanted next, the last accepted step, the h
#: the factors are for (0: none), J usable, polynomial usable, Gustafsson's last accepted
#: h and error, Newton's carried contraction factor, no step accepted since a cold start;
#: the side of the |v| kink the state is on (+-1; 0: v's sign), the located kinks (a
#: running count, never reset), two switches (1.0 on): locate kinks, cap the growth
#: after a Newton failure; and the particle velocity y_p_dot J was evaluated at.
(W_H, W_HOLD, W_HLU, W_JAC, W_POLY, W_HACC, W_ERRACC, W_FACCON, W_FIRST, W_SIDE, W_KINKS,
 W_LOCATE, W_CAP, W_VJAC) = range(14)
N_WORK = 14
#: A kept J is refreshed before a step once |y_p_dot| has moved by more than this factor
#: from where J was taken (either way), when either speed is above JAC_V_FLOOR [m/s]: the
#: bristle rows of J scale with |v| (d(db/dt)/db = -sigma0 |v| / (sigma0 g(v)), Eq. 19),
#: so through a slip's release and arrest a kept J goes stale within a few steps and
#: Newton fails on it. Measured (docs/MODEL.md, "Measured cost model").
JAC_V_RATIO, JAC_V_FLOOR = 1.5, 1e-8


#: (work, mats, lu_c, piv, z_prev): see :func:`new_workspace`.
Workspace = tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]


def new_workspace(h0: float) -> Workspace:
    """
    Arrays :func:`integrate_period` keeps its state in from one period to the next.

    Returns (work (14,), mats (2, 7, 7) [J, real LU], lu_c (7, 7) complex, piv (2, 7) int,
    z_prev (3, 7) [stage increments of the last accepted step]); ``h0`` the first step [s].
    """
    n = N_STATES
    ws = (np.zeros(N_WORK), np.zeros((2, n, n)), np.zeros((n, n), dtype=np.complex128),
          np.zeros((2, n), dtype=np.int64), np.zeros((3, n)))
    ws[0][W_H] = h0
    ws[0][W_LOCATE] = ws[0][W_CAP] = 1.0
    invalidate(ws)
    return ws


def invalidate(ws: Workspace) -> None:
    """Cold start at the next period: J, factors, polynomial, controller memory dropped."""
    work = ws[0]
    work[W_HLU] = work[W_JAC] = work[W_POLY] = work[W_HACC] = work[W_ERRACC] = 0.0
    work[W_SIDE] = 0.0
    work[W_FACCON] = work[W_FIRST] = 1.0


# nogil: the plant node publishes the previous tick's stream topics from a second thread
# while this runs (afm_ros/nodes/plant_node.py).
@njit(nogil=True, **KERNEL_OPTIONS)
def integrate_period(t0: float, duration: float, x0: np.ndarray, p: np.ndarray, u: float,
                     vel: float, yc0: float, rtol: float, atol: np.ndarray,
                     scale: np.ndarray, max_steps: int, log: np.ndarray, work: np.ndarray,
                     mats: np.ndarray, lu_c: np.ndarray, piv: np.ndarray,
                     z_prev: np.ndarray
                     ) -> tuple[int, float, np.ndarray, int, int, int, int, int]:
    """
    Advance x0 over [t0, t0 + duration] with inputs held; log every accepted step.

    Parameters
    ----------
    t0, duration : float
        Period start and length [s]; the last step lands on its end exactly. The length,
        not an end time: at t0 ~ 1e3 s, t1 - t0 would carry ~1e-13 s of rounding, and the
        steps (and the result) would depend on t0.
    x0 : ndarray, shape (7,)
        State at t0 (order of :data:`afm_ros.model.dynamics.STATE_NAMES`).
    p : ndarray
        Packed parameters (:func:`afm_ros.model.dynamics.pack`).
    u, vel, yc0 : float
        Control force [N] and stage velocity [m/s], held; stage position at t0 [m].
    rtol : float
        Relative tolerance.
    atol, scale : ndarray, shape (7,)
        Absolute tolerances; typical state magnitudes (finite-difference Jacobian steps).
    max_steps : int
        Limit of attempted steps.
    log : ndarray, shape (max_steps + 1, 8)
        Receives (t, x) at t0 and after each accepted step.
    work, mats, lu_c, piv, z_prev
        The workspace of :func:`new_workspace`, updated in place; work[W_H] is the next
        period's first trial step.

    Returns
    -------
    (status, t, x, n_accepted, n_rejected, n_rhs, n_jac, n_lu): n_rhs counts the
    right-hand sides of Newton and the error estimate, n_jac the Jacobians, n_lu the pairs
    of factorizations (real and complex).

    """
    n = x0.shape[0]
    x = x0.copy()
    # Time since t0 inside: the right-hand side depends on t only through t - t0, and at
    # t ~ 1e3 s an absolute t resolves 1e-13 s no better than a slip's arrest needs.
    t = 0.0
    span = duration
    t1 = t0 + duration
    z = np.empty((3, n))
    sc = np.empty(n)
    scr = np.empty((10, n))  # scratch of the Newton iteration and the error estimate
    dc = np.empty(n, dtype=np.complex128)
    xj = np.empty(n)
    n_acc = n_rej = n_jac = n_lu = 0
    log[0, 0] = t0
    log[0, 1:] = x
    # Newton's stopping tolerance in units of the error scale sc (RADAU5's FNEWT): sqrt(10
    # rtol), 1e-3 at rtol 1e-7 (scipy's and RADAU5's formula sqrt(rtol) is 3.2e-4 here;
    # RADAU5 applies it to its internal rtol, 0.1 rtol^(2/3), 21x ours: ~0.03 of sc).
    tol = max(10.0 * EPS / rtol, min(0.03, (10.0 * rtol) ** 0.5))
    f0 = np.empty(n)
    rhs_into(f0, t, x, p, u, vel, yc0, 0.0)
    n_rhs = 1
    h_want = work[W_H]
    h = _split(h_want, span - t)
    fresh = False  # J evaluated at the current (t, x)
    rejected = False
    h_fail = 0.0  # a step at which Newton failed: caps the growth after it
    # Event location at the |v| kink (module docstring): the side of v = 0 the solution is
    # on (J is evaluated on it), the step wanted before a cut to a crossing (0: none
    # pending), whether this attempt ends at a crossing, redos towards it, last kink.
    locate = work[W_LOCATE] != 0.0
    side = work[W_SIDE] if work[W_SIDE] != 0.0 else math.copysign(1.0, x[YP_DOT])
    h_pre = 0.0
    cut = False
    n_cut = 0
    t_kink = -1.0
    while True:
        if n_acc + n_rej >= max_steps:
            work[W_H] = h
            work[W_SIDE] = side
            return TOO_MANY_STEPS, t0 + t, x, n_acc, n_rej, n_rhs, n_jac, n_lu
        # A few ulps of the time since t0: a slip's arrest needs ~1e-13 s steps at any t.
        if h < 16.0 * EPS * t or h < 1e-22 or t + h == t:
            work[W_H] = h
            work[W_SIDE] = side
            return STEP_TOO_SMALL, t0 + t, x, n_acc, n_rej, n_rhs, n_jac, n_lu
        end_kink = False  # the crossing is at this (last) step's end: taken there
        if work[W_POLY] != 0.0:
            _extrapolate(z_prev, work[W_HOLD], h, z)
            # The crossing the extrapolated polynomial predicts: end the step there.
            if locate and not cut and n_cut < KINK_REFINE and t - t_kink >= KINK_GAP:
                s_c = _crossing(x[YP_DOT], z[:, YP_DOT], side)
                if s_c > 0.0:
                    h_c = s_c * h
                    if h_c < KINK_DELTA * h or h_c < KINK_MIN_STEP:
                        # At the start already: continue on the other side.
                        side = -side
                        work[W_JAC] = 0.0
                        work[W_HACC] = 0.0
                        h_fail = 0.0
                        t_kink = t
                        work[W_KINKS] += 1.0
                    elif t + h_c >= span - KINK_SLIVER * h and h >= span - t:
                        end_kink = True
                    else:
                        if h_pre == 0.0:
                            h_pre = h_want
                        h = h_c
                        cut = True
                        _extrapolate(z_prev, work[W_HOLD], h, z)
        else:
            z[:] = 0.0
        if work[W_JAC] != 0.0:
            # Kept J: refreshed when the particle speed it was taken at has moved too far.
            av, aj = abs(x[YP_DOT]), abs(work[W_VJAC])
            if max(av, aj) > JAC_V_FLOOR and (av > JAC_V_RATIO * aj or JAC_V_RATIO * av < aj):
                work[W_JAC] = 0.0
        if work[W_JAC] == 0.0:
            work[W_VJAC] = x[YP_DOT]
            # Just past a kink v is ~0 on either side: J of the side the motion goes to
            # (the sign bit of a zero picks the slope of |v|, afm_ros.model.jacobian).
            for i in range(n):
                xj[i] = x[i]
            if side * x[YP_DOT] <= 0.0:
                xj[YP_DOT] = math.copysign(0.0, side)
            jacobian_into(mats[0], t, xj, p, u, vel, yc0, 0.0, scale)
            n_jac += 1
            work[W_JAC] = 1.0
            work[W_HLU] = 0.0
            fresh = True
        if abs(h - work[W_HLU]) > 1e-6 * h:
            _factor(mats[0], h, mats, lu_c, piv)
            work[W_HLU] = h
            n_lu += 1
        for i in range(n):
            sc[i] = atol[i] + rtol * abs(x[i])
        outcome, newt, theta, faccon, nr, shrink = _newton(
            t, x, h, p, u, vel, yc0, 0.0, z, mats, lu_c, piv, sc, tol,
            max(work[W_FACCON], EPS), scr, dc)
        n_rhs += nr
        landed = False
        if outcome == CONVERGED and locate and not end_kink:
            # The step's own polynomial: a crossing inside is redone to end on it.
            s_r = _crossing(x[YP_DOT], z[:, YP_DOT], side)
            if cut:
                landed = _lands_on_crossing(x[YP_DOT], z[:, YP_DOT], side)
            redo = (not landed and s_r > 0.0 and s_r < 1.0 - KINK_DELTA
                    and s_r * h >= KINK_MIN_STEP and n_cut < KINK_REFINE
                    and t - t_kink >= KINK_GAP)
            if redo and not cut and t + s_r * h >= span - KINK_SLIVER * h \
                    and h >= span - t:
                redo = False
                end_kink = True
            if redo:
                if h_pre == 0.0:
                    h_pre = h_want
                h *= s_r
                cut = True
                n_cut += 1
                n_rej += 1
                continue
        if outcome != CONVERGED:
            h_fail = 0.9 * h
            work[W_FACCON] = 1.0
            h_want = h * shrink
        else:
            work[W_FACCON] = faccon
            for i in range(n):
                sc[i] = atol[i] + rtol * max(abs(x[i]), abs(x[i] + z[2, i]))
            err, nr = _error_norm(t, x, h, f0, z, mats, piv, p, u, vel, yc0, 0.0, sc,
                                  rejected or work[W_FIRST] != 0.0, scr)
            n_rhs += nr
            if not math.isfinite(err):
                err = 1e6
            quot = _step_quotient(h, err, newt, work[W_HACC], work[W_ERRACC])
            if err < 1.0:
                for i in range(n):
                    x[i] += z[2, i]
                    if not math.isfinite(x[i]):
                        work[W_SIDE] = side
                        return NOT_FINITE, t0 + t, x, n_acc, n_rej, n_rhs, n_jac, n_lu
                last = h >= span - t
                t = span if last else t + h
                n_acc += 1
                log[n_acc, 0] = t1 if last else t0 + t
                log[n_acc, 1:] = x
                z_prev[:] = z
                work[W_HOLD] = h
                work[W_POLY] = 1.0
                work[W_FIRST] = 0.0
                work[W_HACC] = h
                work[W_ERRACC] = max(1e-2, err)
                if theta > THETA_KEEP_J:
                    work[W_JAC] = 0.0
                h_new = h / quot
                if rejected:
                    h_new = min(h_new, h)
                if h_fail > 0.0 and work[W_CAP] != 0.0:
                    # Where a slip arrests Newton fails at steps far below the error's:
                    # regrowing 8x per step fails again. Measured with kinks located (same
                    # inputs): per slip period 2518 rhs against 2546 without the cap (1 um/s
                    # slice), 5852 against 5913 (default run); quiet periods equal.
                    h_new = min(h_new, max(h, h_fail))
                    h_fail *= 1.5
                rejected = False
                fresh = False
                if theta <= THETA_KEEP_J and 1.0 <= h_new / h <= KEEP_H:
                    h_new = h  # keep the factors
                if landed or end_kink:
                    # A located kink: the other side from here, with its own J, the step
                    # the smooth solution took before the cut, no controller memory and no
                    # growth cap (neither describes the solution past the kink).
                    side = -side
                    work[W_JAC] = 0.0
                    work[W_HACC] = 0.0
                    if h_pre > 0.0:
                        work[W_POLY] = 0.0
                    h_fail = 0.0
                    h_new = max(h_new, h_pre)
                    t_kink = t
                    work[W_KINKS] += 1.0
                    h_pre = 0.0
                    n_cut = 0
                else:
                    # The side v ended on (a step cut short of the crossing keeps it; one
                    # past it, left to the error control, takes the new one).
                    side = math.copysign(1.0, x[YP_DOT]) if x[YP_DOT] != 0.0 else side
                    if not cut:
                        h_pre = 0.0
                        n_cut = 0
                cut = False
                if last:
                    if h < h_want:
                        # Cut to land on t1: carry the step wanted before the cut, unless
                        # this step's own error (unclamped) asks for less.
                        free = err ** 0.25 / SAFETY
                        h_new = min(h_want, max(h_new, h / free if free > 0.0 else h_want))
                    work[W_H] = h_new
                    work[W_SIDE] = side
                    return OK, t1, x, n_acc, n_rej, n_rhs, n_jac, n_lu
                h_want = h_new
                rhs_into(f0, t, x, p, u, vel, yc0, 0.0)
                n_rhs += 1
                h = _split(h_want, span - t)
                continue
            h_want = 0.1 * h if work[W_FIRST] != 0.0 else h / quot
        # Rejected (Newton failed or error test): new J unless it is fresh here.
        rejected = True
        cut = False
        n_rej += 1
        if not fresh:
            work[W_JAC] = 0.0
        h = _split(h_want, span - t)


@njit(nogil=True, **KERNEL_OPTIONS)
def log_extremes(log: np.ndarray, n_rows: int, yc0: float, vel: float,
                 p: np.ndarray) -> np.ndarray:
    """
    Extremes over the first ``n_rows`` rows of a period's log.

    Returns [separation min, separation max, max |y_p_dot|, max normal force] (m, m, m/s,
    N); the stage moves as yc0 + vel (t - t_0) over the period.
    """
    hf = separation_and_force(log[:n_rows], yc0, vel, p)
    out = np.array([np.inf, -np.inf, 0.0, -np.inf])
    for i in range(n_rows):
        out[0] = min(out[0], hf[i, 0])
        out[1] = max(out[1], hf[i, 0])
        out[2] = max(out[2], abs(log[i, 1 + YP_DOT]))
        out[3] = max(out[3], hf[i, 1])
    return out

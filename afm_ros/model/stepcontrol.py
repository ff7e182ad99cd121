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
Error estimate and step-size control of the Radau IIA integrator.

The scaled norm of Hairer's embedded error estimate (Solving ODEs II, Sec. IV.8, eq. 8.20,
refined by one more solve after a first or rejected step), the step quotient of the
standard and of Gustafsson's predictive controller (eq. 8.25), clamped to
[h/FAC_SHRINK, FAC_GROW h], and the split of the rest of a control period into equal steps.
"""
from __future__ import annotations

import math

from numba import njit
import numpy as np

from afm_ros.model import KERNEL_OPTIONS
from afm_ros.model.dynamics import rhs_into
from afm_ros.model.linalg import _solve
from afm_ros.model.newton import NEWTON_MAXITER
from afm_ros.model.tableau import E

SAFETY = 0.9
#: h_new / h within [1/FAC_SHRINK, FAC_GROW]; the factors are kept for a ratio in [1, KEEP_H].
FAC_SHRINK, FAC_GROW, KEEP_H = 5.0, 8.0, 1.2


@njit(**KERNEL_OPTIONS)
def _error_norm(t: float, x: np.ndarray, h: float, f0: np.ndarray, z: np.ndarray,
                mats: np.ndarray, piv: np.ndarray, p: np.ndarray, u: float, vel: float,
                yc0: float, t0: float, sc: np.ndarray, extra: bool, scr: np.ndarray
                ) -> tuple[float, int]:
    """Hairer's scaled error estimate; ``extra``: refine by one solve (first/rejected)."""
    n = x.shape[0]
    xs, e, ze = scr[7], scr[8], scr[9]
    for i in range(n):
        ze[i] = (E[0] * z[0, i] + E[1] * z[1, i] + E[2] * z[2, i]) / h
        e[i] = f0[i] + ze[i]
    _solve(mats[1], piv[0], e)
    err = _rms(e, sc)
    n_rhs = 0
    if err >= 1.0 and extra:
        for i in range(n):
            xs[i] = x[i] + e[i]
        rhs_into(e, t, xs, p, u, vel, yc0, t0)  # e is read no more: it takes f(x + e)
        n_rhs = 1
        for i in range(n):
            e[i] += ze[i]
        _solve(mats[1], piv[0], e)
        err = _rms(e, sc)
    return err, n_rhs


@njit(**KERNEL_OPTIONS)
def _rms(v: np.ndarray, sc: np.ndarray) -> float:
    acc = 0.0
    for i in range(v.shape[0]):
        acc += (v[i] / sc[i]) ** 2
    return math.sqrt(acc / v.shape[0])


@njit(**KERNEL_OPTIONS)
def _step_quotient(h: float, err: float, newt: int, h_acc: float, err_acc: float) -> float:
    """Return h / h_new from the error: standard, and Gustafsson's after an acceptance."""
    fac = min(SAFETY, SAFETY * (2 * NEWTON_MAXITER + 1) / (2 * NEWTON_MAXITER + newt))
    quot = max(1.0 / FAC_GROW, min(FAC_SHRINK, err ** 0.25 / fac))
    if h_acc > 0.0 and err < 1.0:
        gus = h_acc / h * (err * err / err_acc) ** 0.25 / SAFETY
        quot = max(quot, max(1.0 / FAC_GROW, min(FAC_SHRINK, gus)))
    return quot


@njit(**KERNEL_OPTIONS)
def _split(h_want: float, rest: float) -> float:
    """Return the step: the rest of the period in equal parts no longer than ``h_want``."""
    if h_want >= rest:
        return rest
    return rest / max(1.0, math.ceil(rest / h_want - 1e-6))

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
Small dense LU kernels of the Radau IIA Newton iteration (real and complex, 7 x 7).

:func:`_factor` forms and factors the two systems the transformation T of
:mod:`afm_ros.model.tableau` splits I - h (A x J) into: gamma/h I - J (real) and
(alpha + i beta)/h I - J (complex). Hand-written loops instead of LAPACK: at n = 7 the
call overhead of numba's LAPACK bindings exceeds the arithmetic, and one kernel compiles
for both dtypes.
"""
from __future__ import annotations

from numba import njit
import numpy as np

from afm_ros.model.tableau import ALPHA, BETA, GAMMA


@njit(cache=True)
def _lu_factor(m: np.ndarray, piv: np.ndarray) -> None:
    """In-place LU with partial pivoting; compiled for the real and the complex system."""
    n = m.shape[0]
    for k in range(n):
        # Pivot on |re| + |im|: as good a choice, and no square root (2x on the complex LU).
        p = k
        big = abs(m[k, k].real) + abs(m[k, k].imag)
        for i in range(k + 1, n):
            a = abs(m[i, k].real) + abs(m[i, k].imag)
            if a > big:
                big = a
                p = i
        piv[k] = p
        if p != k:
            for j in range(n):
                tmp = m[k, j]
                m[k, j] = m[p, j]
                m[p, j] = tmp
        if m[k, k] == 0.0:
            continue  # singular: the solve gives non-finite values, Newton then fails
        inv = 1.0 / m[k, k]
        for i in range(k + 1, n):
            f = m[i, k] * inv
            m[i, k] = f
            for j in range(k + 1, n):
                m[i, j] -= f * m[k, j]


@njit(cache=True)
def _lu_solve(m: np.ndarray, piv: np.ndarray, b: np.ndarray) -> None:
    """Solve in place with the factors of :func:`_lu_factor` (real or complex)."""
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
def _factor(jac: np.ndarray, h: float, mats: np.ndarray, lu_c: np.ndarray,
            piv: np.ndarray) -> None:
    """Factor gamma/h I - J (into mats[1]) and (alpha + i beta)/h I - J (into lu_c)."""
    n = jac.shape[0]
    for i in range(n):
        for j in range(n):
            mats[1, i, j] = -jac[i, j]
            lu_c[i, j] = -jac[i, j]
        mats[1, i, i] += GAMMA / h
        lu_c[i, i] += complex(ALPHA / h, BETA / h)
    _lu_factor(mats[1], piv[0])
    _lu_factor(lu_c, piv[1])

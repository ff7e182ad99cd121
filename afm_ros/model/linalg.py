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
Small dense LU kernels of the Radau IIA Newton iteration (real and complex).

:func:`_factor` forms and factors the two systems the transformation T of
:mod:`afm_ros.model.tableau` splits I - h (A x J) into: s I - J with s = gamma/h (real) and
s = (alpha + i beta)/h (complex). Both are reduced to 4 x 4 by the plant's second-order
structure, as RADAU5 does for problems with ``M1`` position rows (Hairer & Wanner, Solving
ODEs II, Sec. IV.8, the ``IWORK(9)`` option): the rows of theta, y_p and z in the
right-hand side are their velocities exactly (:func:`afm_ros.model.dynamics.rhs`), so in
(s I - J) d = r those rows read s d_q - d_v = r_q, d_q = (r_q + d_v) / s, and eliminating
d_q leaves the system of the other four unknowns (theta', y_p', b_p, z')::

    (s I - J_rr - J_rq P / s) d_r = r_r + J_rq r_q / s

(P picks the velocity of each position). This is Gaussian elimination on the sI diagonal
of the position rows, whose multipliers J_rq / s do not grow the entries beyond J's own
(the reduced entries are J_rq / s next to s - J_rr). Cost: the 4 x 4 LU pair and its
solves, against 7 x 7 (measured in docs/MODEL.md, "Measured cost model"). The rows of J
for the positions are not read (exact: 0 and 1; the finite-difference J of
``jkr_feedback`` carries rounding there).

Hand-written loops instead of LAPACK: at this size the call overhead of numba's LAPACK
bindings exceeds the arithmetic, and one kernel compiles for both dtypes.
"""
from __future__ import annotations

from numba import njit
import numpy as np

from afm_ros.model import KERNEL_OPTIONS
from afm_ros.model.tableau import ALPHA, BETA, GAMMA

#: The positions (theta, y_p, z), their velocities, and the unknowns of the reduced system
#: (theta', y_p', b_p, z'), as indices of :data:`afm_ros.model.dynamics.STATE_NAMES`
#: (asserted in test_radau); VEL_IN_REST: where each velocity sits among REST.
POS = (0, 1, 2)
VEL = (3, 4, 6)
REST = (3, 4, 5, 6)
VEL_IN_REST = (0, 1, 3)
N_RED = 4
#: The first unknown of the reduced system: REST is R0, R0 + 1, ... (the kernels use offsets).
R0 = REST[0]
assert REST == tuple(range(R0, R0 + N_RED)) and POS == (0, 1, 2), 'linalg offsets'


@njit(**KERNEL_OPTIONS)
def _reduce(jac: np.ndarray, s: complex, m: np.ndarray) -> None:
    """
    Write the reduced system of s I - J into ``m`` (7, 7) and factor it in place.

    Layout the solve reads: m[:4, :4] the LU of the 4 x 4 matrix of the module docstring;
    m[4 + i, a] = J[REST[a], POS[i]] / s (the coupling of position i into unknown a);
    m[4, 4] = 1 / s; m[a, 4] (a < 4) = 1 / the a-th pivot, written by :func:`_factor`
    after the LU (the solves multiply by it). ``s`` is real or complex as ``m``.
    """
    sinv = 1.0 / s
    for a in range(N_RED):
        ra = R0 + a  # offsets for REST and POS, as in _solve
        for b in range(N_RED):
            m[a, b] = -jac[ra, R0 + b]
        m[a, a] += s
        c = jac[ra, 0] * sinv
        m[4, a] = c
        m[a, VEL_IN_REST[0]] -= c
        c = jac[ra, 1] * sinv
        m[5, a] = c
        m[a, VEL_IN_REST[1]] -= c
        c = jac[ra, 2] * sinv
        m[6, a] = c
        m[a, VEL_IN_REST[2]] -= c
    m[4, 4] = sinv


@njit(**KERNEL_OPTIONS)
def _solve(m: np.ndarray, piv: np.ndarray, b: np.ndarray) -> None:
    """
    Solve (s I - J) d = b in place (b, shape (7,)) with the factors of :func:`_factor`.

    ``m`` is mats[1] with piv[0] (real) or lu_c with piv[1] (complex).
    """
    # REST is the contiguous block R0..R0+3 and POS is 0, 1, 2 (asserted at import): plain
    # offsets instead of tuple look-ups, which numba indexes through a stack copy when the
    # index is a loop variable. The same operations in the same order.
    for a in range(N_RED):
        acc = b[R0 + a]
        for i in range(3):
            acc += m[4 + i, a] * b[i]
        b[R0 + a] = acc
    # The LU solve on the REST entries of b, in place.
    for k in range(N_RED):
        p = piv[k]
        if p != k:
            tmp = b[R0 + k]
            b[R0 + k] = b[R0 + p]
            b[R0 + p] = tmp
    for i in range(N_RED):
        acc = b[R0 + i]
        for j in range(i):
            acc -= m[i, j] * b[R0 + j]
        b[R0 + i] = acc
    for i in range(N_RED - 1, -1, -1):
        acc = b[R0 + i]
        for j in range(i + 1, N_RED):
            acc -= m[i, j] * b[R0 + j]
        b[R0 + i] = acc * m[i, 4]  # 1 / the pivot (_factor)
    sinv = m[4, 4]
    b[0] = (b[0] + b[VEL[0]]) * sinv
    b[1] = (b[1] + b[VEL[1]]) * sinv
    b[2] = (b[2] + b[VEL[2]]) * sinv


@njit(**KERNEL_OPTIONS)
def _lu_factor_reduced(m: np.ndarray, piv: np.ndarray) -> None:
    """
    LU with partial pivoting of m[:4, :4] in place, the reciprocal pivots into m[:4, 4].

    Real or complex. Pivots on |re| + |im| (as good a choice as the modulus, and no square
    root: 2x on the complex LU). The reciprocal of each pivot is stored as it is computed
    for the elimination (the solves multiply by it), not in a separate pass (four more
    divisions, complex ones in the complex system).
    """
    for k in range(N_RED):
        p = k
        big = abs(m[k, k].real) + abs(m[k, k].imag)
        for i in range(k + 1, N_RED):
            a = abs(m[i, k].real) + abs(m[i, k].imag)
            if a > big:
                big = a
                p = i
        piv[k] = p
        if p != k:
            for j in range(N_RED):
                tmp = m[k, j]
                m[k, j] = m[p, j]
                m[p, j] = tmp
        inv = 1.0 / m[k, k]  # a zero pivot raises, as the separate pass did
        m[k, N_RED] = inv
        for i in range(k + 1, N_RED):
            f = m[i, k] * inv
            m[i, k] = f
            for j in range(k + 1, N_RED):
                m[i, j] -= f * m[k, j]


@njit(**KERNEL_OPTIONS)
def _factor(jac: np.ndarray, h: float, mats: np.ndarray, lu_c: np.ndarray,
            piv: np.ndarray) -> None:
    """Factor gamma/h I - J (into mats[1], piv[0]) and (alpha + i beta)/h I - J (lu_c)."""
    _reduce(jac, GAMMA / h, mats[1])
    _reduce(jac, complex(ALPHA / h, BETA / h), lu_c)
    # The reciprocal pivots go in the free column 4 of rows 0-3: the solves multiply.
    _lu_factor_reduced(mats[1], piv[0])
    _lu_factor_reduced(lu_c, piv[1])

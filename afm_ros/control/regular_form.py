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
The regular form of Eq. 22 of a linearization, as one compiled kernel.

:func:`afm_ros.control.linearize.design_model` calls :func:`regular_form` at every
redesign: ~15 small numpy operations (fancy indexing, products, an inverse), a few
microseconds each from Python, are one kernel call here. The transform is
T = T1 T0 with T0 = I + c E (the e_z row: e_z = z + H' sin(theta0) theta to first order)
and T1 = I + N (the shear x1 -= beta x2 that zeroes B1); both are I plus a nilpotent
(E^2 = N^2 = 0), so T^-1 = (I - c E)(I - N) exactly, without a matrix inverse.
"""

from __future__ import annotations

from numba import njit
import numpy as np

from afm_ros.model import KERNEL_OPTIONS  # (also sets the compiled-kernel cache folder)


@njit(**KERNEL_OPTIONS)
def regular_form(a_full: np.ndarray, b_full: np.ndarray, index: np.ndarray, ez: int,
                 th: int, c: float, sigma: np.ndarray
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
    """
    Return (T, A, B, B1 residue) of xi = T x[index], xi_dot = A xi + B u (Eq. 22).

    Parameters
    ----------
    a_full : ndarray, shape (7, 7)
        df/dx of the linearization (SI).
    b_full : ndarray, shape (7,)
        df/du [per N].
    index : ndarray of int, shape (n,)
        Plant states kept, the actuated rate z_dot last.
    ez : int
        Row of the e_z coordinate.
    th : int
        Column of theta among the kept states.
    c : float
        H' sin(theta0) [m/rad]: d e_z / d theta.
    sigma : ndarray, shape (n,)
        Typical magnitude of each coordinate (scaling of the B1 residue).

    Returns
    -------
    T (n, n), A = T A_kept T^-1 (n, n), B = T b_kept (n,) with B1 set to zero, and
    max |B1 / sigma_1| / |B2 / sigma_2|: what rounding left of B1 before zeroing.

    """
    n = index.shape[0]
    a_k = np.empty((n, n))
    b_k = np.empty(n)
    for i in range(n):
        b_k[i] = b_full[index[i]]
        for j in range(n):
            a_k[i, j] = a_full[index[i], index[j]]
    b_t0 = b_k.copy()
    b_t0[ez] += c * b_k[th]
    transform = np.eye(n)
    inverse = np.eye(n)
    for i in range(n - 1):
        transform[i, n - 1] = -b_t0[i] / b_t0[n - 1]
        inverse[i, n - 1] = b_t0[i] / b_t0[n - 1]
    for i in range(n):
        transform[i, th] += c * transform[i, ez]       # T1 T0
    for j in range(n):
        inverse[ez, j] -= c * inverse[th, j]           # (I - c E)(I - N)
    a = transform @ a_k @ inverse
    b = transform @ b_k
    residue = 0.0
    for i in range(n - 1):
        residue = max(residue, abs(b[i] / sigma[i]))
        b[i] = 0.0
    residue /= abs(b[n - 1] / sigma[n - 1])
    return transform, a, b, residue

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
Coefficients of the 3-stage Radau IIA method (order 5) and their eigen-decomposition.

C and A are the collocation nodes and the Butcher matrix (Hairer & Wanner, Solving ODEs II,
Table IV.5.6); T diagonalizes A^-1 into the real eigenvalue gamma and the complex pair
alpha +- i beta (RADAU5's transformation, Sec. IV.8), which splits the simplified-Newton
matrix of :mod:`afm_ros.model.newton` into one real and one complex system
(:func:`afm_ros.model.linalg._factor`). E are the weights of the embedded error estimate
(eq. 8.20, :mod:`afm_ros.model.stepcontrol`). Plain numpy, evaluated once at import: the
kernels freeze these arrays as compile-time constants, so this file is one of the kernel
sources the cache is keyed on (:data:`afm_ros.model.KERNEL_SOURCES`).
"""
from __future__ import annotations

import math

import numpy as np

S6 = math.sqrt(6.0)
C = np.array([(4.0 - S6) / 10.0, (4.0 + S6) / 10.0, 1.0])
A = np.array([
    [(88.0 - 7.0 * S6) / 360.0, (296.0 - 169.0 * S6) / 1800.0, (-2.0 + 3.0 * S6) / 225.0],
    [(296.0 + 169.0 * S6) / 1800.0, (88.0 + 7.0 * S6) / 360.0, (-2.0 - 3.0 * S6) / 225.0],
    [(16.0 - S6) / 36.0, (16.0 + S6) / 36.0, 1.0 / 9.0],
])


def _transformation(a: np.ndarray) -> tuple[np.ndarray, float, float, float]:
    """T = [v, Re w, Im w] from A^-1's real eigenvector v and w of alpha - i beta."""
    lam, vec = np.linalg.eig(np.linalg.inv(a))
    real = int(np.argmin(np.abs(lam.imag)))
    cplx = int(np.argmin(lam.imag))  # beta > 0 is the negative imaginary part
    v = vec[:, real].real / vec[2, real].real
    w = vec[:, cplx] / vec[2, cplx]  # scale: unit last component (any scale works)
    return np.column_stack([v, w.real, w.imag]), lam[real].real, lam[cplx].real, \
        -lam[cplx].imag


T, GAMMA, ALPHA, BETA = _transformation(A)
TI = np.linalg.inv(T)
#: Error estimate (IV.8, eq. 8.20): err = (gamma/h I - J)^-1 (f0 + sum_i E_i Z_i / h).
E = np.array([-13.0 - 7.0 * S6, -13.0 + 7.0 * S6, -1.0]) / 3.0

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
Products of the small dense matrices of a redesign (3 x 3 to 7 x 7), as loops.

Inside a numba kernel ``a @ b`` calls BLAS, whose call dominates at these sizes: the
Newton-Kleinman CARE makes ~30 such products a redesign, and 4 warm Newton steps took
27 us with ``@`` against 9 us with these loops (measured on a 2-vCPU AMD EPYC: ~0.6 us
saved a product); the ZOH Gamma makes ~20. Each entry is the plain sum over k in
ascending order, so a result does not depend on the BLAS build.

:mod:`.regular_form` keeps BLAS: with these loops, inlined into the one-kernel redesign
of :func:`afm_ros.control.linearize.reduced_design`, its T A T^-1 rounded a cancelling
entry to 1e-22 where the separately called kernel gave 0, and the two paths are tested
to give the same bits.
"""

from __future__ import annotations

from numba import njit
import numpy as np

from afm_ros.model import KERNEL_OPTIONS  # (also sets the compiled-kernel cache folder)


@njit(**KERNEL_OPTIONS)
def matmul_into(out: np.ndarray, a: np.ndarray, b: np.ndarray, scale: float) -> None:
    """Write ``scale * (a @ b)`` into ``out`` (m, n); ``a`` (m, l), ``b`` (l, n)."""
    for i in range(a.shape[0]):
        for j in range(b.shape[1]):
            acc = 0.0
            for k in range(a.shape[1]):
                acc += a[i, k] * b[k, j]
            out[i, j] = acc * scale


@njit(**KERNEL_OPTIONS)
def matmul(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Return ``a @ b`` of 2-D ``a`` (m, l) and ``b`` (l, n)."""
    out = np.empty((a.shape[0], b.shape[1]))
    matmul_into(out, a, b, 1.0)
    return out


@njit(**KERNEL_OPTIONS)
def matvec(a: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Return ``a @ x`` of 2-D ``a`` (m, n) and 1-D ``x`` (n,)."""
    out = np.empty(a.shape[0])
    for i in range(a.shape[0]):
        acc = 0.0
        for k in range(a.shape[1]):
            acc += a[i, k] * x[k]
        out[i] = acc
    return out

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
Location of LuGre's |v| kink inside the Radau IIA steps (the event y_p_dot = 0).

At v = y_p_dot = 0 (Eq. 19: db/dt = v - |v| b sigma0/g(v),
so d(db/dt)/dv = 1 - sign(v) b sigma0/g jumps, and with it the stiff bristle eigenvalue
sigma1 (1 -+ b sigma0/g)/m_p ~ 5e10 1/s). A step across it with the J of one side makes
the simplified Newton diverge unless h is ~1/(that eigenvalue): without location each of
the stuck particle's velocity crossings (micro-oscillations of 1e-9..5e-8 m/s driven by
the torsion ringing and the height control, ~0.7 per period at 1 um/s) collapsed the
step from ~100 ns to 0.005-0.04 ns and cost ~20 attempts. With it:

- before a step, the extrapolated collocation polynomial's first root of v in the step
  (:func:`_crossing`) cuts the step to end there; after Newton, the step's own
  polynomial is checked the same way, and a crossing inside it (not predicted, or a
  prediction off by more than KINK_DELTA of the step) is redone to end on it;
- a step that lands on the crossing (:func:`_lands_on_crossing`) is a located kink: the
  side flips (J is evaluated with v = +0.0 or -0.0, the side of the motion after it:
  the slope of |v| the sign bit selects, :mod:`afm_ros.model.jacobian`), the next step is
  the one wanted before the cut, and Gustafsson's memory, the Newton-failure growth cap
  and the polynomial (extrapolating a cut step ~100x is no start) are dropped;
- Zeno guard: no location within KINK_GAP of the last located kink or for a crossing
  nearer than KINK_MIN_STEP or KINK_DELTA of the step to the step's start (there the
  side just flips); a crossing within KINK_SLIVER of the step before the period's end is
  taken at the end.

Measured (1 um/s slice after the snap-in, 2000 periods, same inputs): quiet periods 8.3
accepted + 0.4 rejected steps, 68 rhs, 1.2 J, 3.4 LU (was 16.1 + 5.4, 144, 3.5, 14.4);
slips 239 + 38 steps, 2518 rhs (was 255 + 46, 2759). Default run (60 periods): quiet
8.0 + 0.5 steps, 79 rhs (was 12.4 + 3.5, 122); slip periods 5852 rhs (was 6290).
Stuck stretches are also more accurate (test_radau). The DMT kink (h = a0) is not
located: it is crossed at the snap-in only, no period after it reaches h >= a0 (default
run and slice).

The kernels here evaluate the v component of a step's collocation cubic and find its
crossing; the decisions (cut, redo, flip the side) are taken in
:func:`afm_ros.model.radau.integrate_period`.
"""
from __future__ import annotations

from numba import njit
import numpy as np

from afm_ros.model import KERNEL_OPTIONS
from afm_ros.model.tableau import C

#: Event location at y_p_dot = 0: a crossing closer than KINK_MIN_STEP [s] to the step's
#: start (or to the last located kink) is left to the error control (Zeno guard); one
#: within KINK_SLIVER of the step before the period's end is taken at the end; a step cut
#: to the crossing lands on it when the crossing of its own polynomial is within
#: KINK_DELTA of its end (fraction of the step); KINK_REFINE redos at most per crossing.
KINK_MIN_STEP, KINK_SLIVER, KINK_DELTA, KINK_REFINE, KINK_GAP = 1e-13, 1e-3, 1e-2, 3, 1e-10


@njit(**KERNEL_OPTIONS)
def _poly(v0: float, zv: np.ndarray, s: float) -> float:
    """Evaluate the collocation cubic through (0, v0), (c_i, v0 + zv[i]) at s [h]."""
    out = v0
    for j in range(3):
        lj = s / C[j]
        for m in range(3):
            if m != j:
                lj *= (s - C[m]) / (C[j] - C[m])
        out += lj * zv[j]
    return out


@njit(**KERNEL_OPTIONS)
def _crossing(v0: float, zv: np.ndarray, side: float) -> float:
    """
    First s in (0, 1] where the cubic of :func:`_poly` leaves ``side`` (side * v < 0).

    Sampled at s = k/8 (the first sign change), then bisected to 1e-13; -1.0 if none.
    """
    lo = 0.0
    for k in range(1, 9):
        hi = k / 8.0
        if side * _poly(v0, zv, hi) < 0.0:
            for _ in range(44):
                mid = 0.5 * (lo + hi)
                if side * _poly(v0, zv, mid) < 0.0:
                    hi = mid
                else:
                    lo = mid
            return hi
        lo = hi
    return -1.0


@njit(**KERNEL_OPTIONS)
def _lands_on_crossing(v0: float, zv: np.ndarray, side: float) -> bool:
    """Whether the cubic's crossing is within KINK_DELTA of s = 1 (either side of it)."""
    s = _crossing(v0, zv, side)
    if s >= 0.0:
        return s >= 1.0 - KINK_DELTA
    # Not crossed yet: the distance to the crossing from the slope at s = 1.
    d = 1e-6
    slope = (_poly(v0, zv, 1.0) - _poly(v0, zv, 1.0 - d)) / d
    end = _poly(v0, zv, 1.0)
    return side * slope < 0.0 and abs(end) <= KINK_DELTA * abs(slope)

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
Tip/particle interaction (DMT, Eq. 13) and JKR contact depths (Eq. 18, corrected).

Scalar functions compiled with numba (``njit``) so the integrator can call them without
Python overhead; each stays callable from Python. SI units; forces positive when repulsive
(compressive), negative when attractive.
"""
from __future__ import annotations

import math

from numba import njit

from afm_ros.model import KERNEL_OPTIONS


@njit(**KERNEL_OPTIONS)
def dmt_force(h: float, hamaker: float, radius: float, modulus: float, a0: float) -> float:
    """
    Derjaguin/DMT force along the centre line at surface separation ``h`` (Eq. 13).

    Van der Waals attraction -H R/(6 h^2) for h >= a0; below a0 the attraction is frozen at
    its a0 value and the Hertz repulsion (4/3) E* sqrt(R) (a0 - h)^(3/2) is added. The force
    is continuous at a0 (its slope is not).

    Parameters
    ----------
    h : float
        Surface separation [m].
    hamaker : float
        Hamaker constant [J].
    radius : float
        Effective radius R~ [m].
    modulus : float
        Effective modulus E* [Pa].
    a0 : float
        Interatomic distance [m].

    """
    if h >= a0:
        return -hamaker * radius / (6.0 * h * h)
    d = a0 - h  # > 0: d * sqrt(d) is d^(3/2) without a pow call (~4 % of a slip)
    return (-hamaker * radius / (6.0 * a0 * a0)
            + 4.0 / 3.0 * modulus * math.sqrt(radius) * (d * math.sqrt(d)))


@njit(**KERNEL_OPTIONS)
def dmt_force_dh(h: float, hamaker: float, radius: float, modulus: float, a0: float
                 ) -> float:
    """
    Slope dF/dh of :func:`dmt_force` [N/m] (Eq. 13 differentiated; same parameters).

    H R/(3 h^3) for h >= a0, -2 E* sqrt(R) (a0 - h)^(1/2) below. At h = a0 exactly it is
    the van der Waals side's slope, because :func:`dmt_force` takes that branch there.
    """
    if h >= a0:
        return hamaker * radius / (3.0 * h * h * h)
    return -2.0 * modulus * math.sqrt(radius) * math.sqrt(a0 - h)


@njit(**KERNEL_OPTIONS)
def jkr_contact_radius(load: float, radius: float, modulus: float, work: float) -> float:
    """
    JKR contact radius a for normal ``load`` (Johnson, Kendall, Roberts 1971).

    a^3 = (R/K) [F + 3 pi w R + sqrt(6 pi w R F + (3 pi w R)^2)], K = (4/3) E*. Below the
    pull-off load -1.5 pi w R there is no equilibrium: the surfaces separate and 0 is
    returned.
    """
    k = 4.0 / 3.0 * modulus
    adh = 3.0 * math.pi * work * radius
    disc = 2.0 * adh * load + adh * adh
    if disc < 0.0:
        return 0.0
    cube = radius / k * (load + adh + math.sqrt(disc))
    return cube ** (1.0 / 3.0)


@njit(**KERNEL_OPTIONS)
def jkr_depth(load: float, radius: float, modulus: float, work: float) -> float:
    """
    JKR penetration depth delta = a^2/R - (2/3) sqrt(6 pi w a / K) (Eq. 18, item 9).

    The paper writes 3 pi w a under the root; 6 pi w a is the standard form, which gives
    the textbook zero-load depth a0^2/(3R). Returns 0 below the pull-off load.
    """
    a = jkr_contact_radius(load, radius, modulus, work)
    if a == 0.0:
        return 0.0
    k = 4.0 / 3.0 * modulus
    return a * a / radius - 2.0 / 3.0 * math.sqrt(6.0 * math.pi * work * a / k)


def jkr_pull_off_force(radius: float, work: float) -> float:
    """JKR pull-off (most tensile) load -1.5 pi w R [N]."""
    return -1.5 * math.pi * work * radius

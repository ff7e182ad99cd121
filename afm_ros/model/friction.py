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
LuGre friction between particle and substrate (Eq. 19; Canudas de Wit et al. 1995).

The paper's Eq. 15 multiplies this force by sign(v); LuGre already carries the sign, so
the product is an option only (docs/MODEL.md, item 6). Compiled with numba, callable from
Python.
"""
from __future__ import annotations

import math

from numba import njit

from afm_ros.model import KERNEL_OPTIONS

#: Above this r^2, exp(-r^2) is below half the least subnormal and rounds to 0.0 (exp(-x)
#: is 0 for x > 745.14): :func:`gauss` returns that 0.0 without calling exp, whose
#: underflow path costs ~17 ns against ~7 ns for an ordinary argument (measured, numba on
#: this machine class). In a slip |v| / v_s ~ 1e4, so every Stribeck term of a slip took it.
GAUSS_ZERO = 746.0


@njit(**KERNEL_OPTIONS)
def gauss(r: float) -> float:
    """Return exp(-r^2), the same bits as ``math.exp(-r * r)`` (0.0 past GAUSS_ZERO)."""
    rr = r * r
    if rr > GAUSS_ZERO:
        return 0.0
    return math.exp(-rr)


@njit(**KERNEL_OPTIONS)
def stribeck_force(v: float, f_c: float, f_s: float, v_s: float) -> float:
    """Stribeck curve magnitude F_c + (F_s - F_c) exp(-(v/v_s)^2) [N] (sigma_0 g(v))."""
    r = v / v_s
    return f_c + (f_s - f_c) * gauss(r)


@njit(**KERNEL_OPTIONS)
def bristle_rate(v: float, b: float, sigma0: float, f_c: float, f_s: float,
                 v_s: float) -> float:
    """Bristle deflection rate db/dt = v - |v| b / g(v), g = stribeck/sigma_0 [m/s]."""
    return v - abs(v) * b * sigma0 / stribeck_force(v, f_c, f_s, v_s)


@njit(**KERNEL_OPTIONS)
def lugre_force(v: float, b: float, sigma0: float, sigma1: float, v_d: float,
                f_v: float, f_c: float, f_s: float, v_s: float) -> float:
    """
    Friction force on the particle, opposing +v when positive [N].

    F = sigma_0 b + sigma_1 exp(-(v/v_d)^2) db/dt + F_v v.
    """
    r = v / v_d
    return (sigma0 * b + sigma1 * gauss(r)
            * bristle_rate(v, b, sigma0, f_c, f_s, v_s) + f_v * v)


@njit(**KERNEL_OPTIONS)
def stribeck_force_dv(v: float, f_c: float, f_s: float, v_s: float) -> float:
    """Slope d/dv of :func:`stribeck_force`: -2 v/v_s^2 (F_s - F_c) exp(-(v/v_s)^2) [N s/m]."""
    r = v / v_s
    return -2.0 * r / v_s * (f_s - f_c) * gauss(r)


@njit(**KERNEL_OPTIONS)
def bristle_rate_partials(v: float, b: float, sigma0: float, f_c: float, f_s: float,
                          v_s: float) -> tuple[float, float]:
    """
    Partial derivatives (d/dv [1], d/db [1/s]) of :func:`bristle_rate` (Eq. 19).

    With S = sigma_0 g(v): d/dv = 1 - sigma_0 b (sgn(v)/S - |v| S'/S^2),
    d/db = -sigma_0 |v|/S. The kink of |v| at v = 0 takes the side of v's sign bit
    (+0.0 the right-hand slope, -0.0 the left), the branch ``abs`` takes for that value.
    """
    _, d_v, d_b = _bristle_terms(v, b, sigma0, f_c, f_s, v_s)
    return d_v, d_b


@njit(**KERNEL_OPTIONS)
def _bristle_terms(v: float, b: float, sigma0: float, f_c: float, f_s: float,
                   v_s: float) -> tuple[float, float, float]:
    """
    Return (db/dt [m/s], its d/dv [1], its d/db [1/s]) from one Stribeck exp (Eq. 19).

    The rate with the operations of :func:`bristle_rate` (same value, bit for bit), the
    partials as :func:`bristle_rate_partials` documents them.
    """
    r = v / v_s
    e = gauss(r)  # one exp for S and S' (the Jacobian is on the integrator's path)
    s = f_c + (f_s - f_c) * e
    ds = -2.0 * r / v_s * (f_s - f_c) * e
    a = abs(v)
    rate = v - a * b * sigma0 / s
    d_v = 1.0 - sigma0 * b * (math.copysign(1.0, v) / s - a * ds / (s * s))
    return rate, d_v, -sigma0 * a / s


@njit(**KERNEL_OPTIONS)
def lugre_partials(v: float, b: float, sigma0: float, sigma1: float, v_d: float,
                   f_v: float, f_c: float, f_s: float, v_s: float
                   ) -> tuple[float, float, float, float]:
    """
    Partial derivatives of :func:`lugre_force` and :func:`bristle_rate` (Eq. 19).

    Returns (dF/dv [N s/m], dF/db [N/m], dz'/dv [1], dz'/db [1/s]), z' the bristle rate
    and the last two as :func:`bristle_rate_partials`. With E = exp(-(v/v_d)^2):
    dF/dv = sigma_1 (E' z' + E dz'/dv) + F_v, dF/db = sigma_0 + sigma_1 E dz'/db.
    """
    r = v / v_d
    e = gauss(r)
    # The rate and its partials share the Stribeck exp (it was computed twice).
    rate, rate_v, rate_b = _bristle_terms(v, b, sigma0, f_c, f_s, v_s)
    d_v = sigma1 * (-2.0 * r / v_d * e * rate + e * rate_v) + f_v
    return d_v, sigma0 + sigma1 * e * rate_b, rate_v, rate_b


def steady_state_friction(v: float, f_c: float, f_s: float, v_s: float,
                          f_v: float) -> float:
    """Steady-state LuGre friction at constant v: sign(v) stribeck(v) + F_v v [N]."""
    return math.copysign(stribeck_force(v, f_c, f_s, v_s), v) + f_v * v

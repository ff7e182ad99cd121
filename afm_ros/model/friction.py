"""
LuGre friction between particle and substrate (Eq. 19; Canudas de Wit et al. 1995).

The paper's Eq. 15 multiplies this force by sign(v); LuGre already carries the sign, so
the product is an option only (MODEL_NOTES item 6). Compiled with numba, callable from
Python.
"""
from __future__ import annotations

import math

from numba import njit


@njit(cache=True)
def stribeck_force(v: float, f_c: float, f_s: float, v_s: float) -> float:
    """Stribeck curve magnitude F_c + (F_s - F_c) exp(-(v/v_s)^2) [N] (sigma_0 g(v))."""
    r = v / v_s
    return f_c + (f_s - f_c) * math.exp(-r * r)


@njit(cache=True)
def bristle_rate(v: float, b: float, sigma0: float, f_c: float, f_s: float,
                 v_s: float) -> float:
    """Bristle deflection rate db/dt = v - |v| b / g(v), g = stribeck/sigma_0 [m/s]."""
    return v - abs(v) * b * sigma0 / stribeck_force(v, f_c, f_s, v_s)


@njit(cache=True)
def lugre_force(v: float, b: float, sigma0: float, sigma1: float, v_d: float,
                f_v: float, f_c: float, f_s: float, v_s: float) -> float:
    """
    Friction force on the particle, opposing +v when positive [N].

    F = sigma_0 b + sigma_1 exp(-(v/v_d)^2) db/dt + F_v v.
    """
    r = v / v_d
    return (sigma0 * b + sigma1 * math.exp(-r * r)
            * bristle_rate(v, b, sigma0, f_c, f_s, v_s) + f_v * v)


def steady_state_friction(v: float, f_c: float, f_s: float, v_s: float,
                          f_v: float) -> float:
    """Steady-state LuGre friction at constant v: sign(v) stribeck(v) + F_v v [N]."""
    return math.copysign(stribeck_force(v, f_c, f_s, v_s), v) + f_v * v

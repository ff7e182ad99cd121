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
Equations of motion of the tip/particle/substrate system (paper Sec. 2, corrected).

State vector (SI), docs/MODEL.md item 5::

    x = [theta, y_p, z, theta_dot, y_p_dot, b_p, z_dot]
         rad    m    m  rad/s      m/s      m    m/s

theta: torsion angle; y_p: particle displacement along the push (y); z: vertical
deflection of the cantilever base c, up, from the rest position that puts the apex
centre at h_set; b_p: LuGre bristle deflection. The base moves laterally as prescribed
by the stage: y_c(t) = y_c0 + V (t - t0) over a control period (item 1). The control
force u acts vertically on the base (Eq. 8, item 1).

Geometry (items 2, 4): apex centre y_a = y_c - H' sin(theta),
z_a = h_set + z + H'(1 - cos(theta)); particle centre (D_set + y_p, R_p); n is the unit
vector from apex centre to particle centre; h = |d| - (R_t + R_p). The DMT force F acts
as +F n on the particle and -F n on the tip.

Dynamics (Lagrange, tip centre of mass at H'/2, inertia I = I_t + I_c about c)::

    I th'' + m_t (H'/2) sin(th) z''  = Q_th - k_th th - c_th th'
    m_t (H'/2) sin(th) th'' + M z''  = -F n_z + u - k_z z - c_z z' - m_t (H'/2) cos(th) th'^2
    m_p y_p''                        = F n_y - F_LuGre          (Eq. 15, item 6)
    b_p'                             = y_p' - |y_p'| b_p / g    (Eq. 19)

with Q_th = F H' (n_y cos(th) - n_z sin(th)) the generalized force of -F n on theta (Eq. 9)
and M = m_t + m_c.
"""
from __future__ import annotations

import math

from numba import njit
import numpy as np

from afm_ros.model import KERNEL_OPTIONS
from afm_ros.model.contact import dmt_force, jkr_depth
from afm_ros.model.derived import DerivedConstants
from afm_ros.model.friction import bristle_rate, gauss, lugre_force
from afm_ros.model.params import PlantParams

N_STATES = 7
STATE_NAMES = ('theta', 'y_p', 'z', 'theta_dot', 'y_p_dot', 'b_p', 'z_dot')
STATE_UNITS = ('rad', 'm', 'm', 'rad/s', 'm/s', 'm', 'm/s')
THETA, YP, Z, THETA_DOT, YP_DOT, BP, Z_DOT = range(N_STATES)

# Indices into the packed parameter vector (numba needs flat float arrays).
(P_KZ, P_KTH, P_HL, P_MZ, P_ITH, P_CZ, P_CTH, P_MT, P_MP, P_HSET, P_DSET, P_RT, P_RP,
 P_HTP, P_ETP, P_RTP, P_A0, P_S0, P_S1, P_VD, P_FV, P_FC, P_FS, P_VS, P_EPS, P_RPS,
 P_WTP, P_WPS, P_ADH, P_FRICTION_SIGN, P_SETPOINT_HEIGHT, P_JKR_FEEDBACK) = range(32)
N_PARAMS = 32

#: Output channels of :func:`interaction` (order of the returned vector).
OUTPUT_NAMES = ('separation', 'normal_force', 'friction_force', 'jkr_depth_tp',
                'jkr_depth_ps', 'apex_height', 'apex_y', 'substrate_load',
                'push_force_y', 'push_force_z')
(O_H, O_F, O_FR, O_DTP, O_DPS, O_ZA, O_YA, O_FPS, O_FY, O_FZ) = range(len(OUTPUT_NAMES))


def pack(p: PlantParams, d: DerivedConstants) -> np.ndarray:
    """Pack parameters and derived constants into the flat vector the kernels take."""
    v = np.zeros(N_PARAMS)
    fr, it = p.friction, p.interaction
    v[P_KZ], v[P_KTH], v[P_HL] = d.k_z, d.k_theta, d.tip_lever
    v[P_MZ], v[P_ITH], v[P_CZ], v[P_CTH] = d.mass_z, d.inertia_theta, d.c_z, d.c_theta
    v[P_MT], v[P_MP] = p.cantilever.tip_mass, d.m_p
    v[P_HSET], v[P_DSET] = p.geometry.set_height, d.d_set
    v[P_RT], v[P_RP] = p.tip.radius, p.particle.radius
    v[P_HTP], v[P_ETP], v[P_RTP], v[P_A0] = it.hamaker_tp, d.e_tp, d.r_tp, \
        it.interatomic_distance
    v[P_S0], v[P_S1], v[P_VD], v[P_FV] = fr.bristle_stiffness, fr.bristle_damping, \
        fr.damping_velocity, fr.viscous_damping
    v[P_FC], v[P_FS], v[P_VS] = fr.coulomb_force, fr.static_force, fr.stribeck_velocity
    v[P_EPS], v[P_RPS], v[P_WTP], v[P_WPS], v[P_ADH] = d.e_ps, d.r_ps, d.w_tp, d.w_ps, \
        d.adhesion_ps
    v[P_FRICTION_SIGN] = 1.0 if p.options.friction_sign == 'paper' else 0.0
    v[P_SETPOINT_HEIGHT] = 1.0 if p.options.contact_height == 'setpoint' else 0.0
    v[P_JKR_FEEDBACK] = 1.0 if p.options.jkr_feedback else 0.0
    return v


#: Below this |theta| [rad] :func:`sincos` sums the Taylor series instead of calling libm.
SINCOS_SMALL = 1e-3


@njit(**KERNEL_OPTIONS)
def sincos(th: float) -> tuple[float, float]:
    """
    Return (sin(theta), cos(theta)); for |theta| < SINCOS_SMALL from their Taylor series.

    The torsion angle stays ~1e-6 rad, where libm's sin and cos cost ~12 ns together and
    the series ~2 ns (measured). Each is summed as 1 or theta plus a correction far below
    its ulp's reach: the terms left out are below 1e-28 relative at 1e-3 rad, so the
    result is the correctly rounded value (what libm returns there) except within that
    distance of a rounding midpoint.
    """
    if abs(th) >= SINCOS_SMALL:
        return math.sin(th), math.cos(th)
    t2 = th * th
    s = th + th * (t2 * (-1.0 / 6.0 + t2 * (1.0 / 120.0 - t2 * (1.0 / 5040.0))))
    c = 1.0 + t2 * (-0.5 + t2 * (1.0 / 24.0 - t2 * (1.0 / 720.0 - t2 * (1.0 / 40320.0))))
    return s, c


@njit(**KERNEL_OPTIONS)
def _separation(dy: float, z_a: float, delta_ps: float, p: np.ndarray
                ) -> tuple[float, float, float, float]:
    """Return (dz, dist, h, F): the centre-line offset and distance, the gap, DMT (Eq. 13)."""
    dz = p[P_RP] - delta_ps - z_a
    dist = math.sqrt(dy * dy + dz * dz)
    h = dist - (p[P_RT] + p[P_RP])
    return dz, dist, h, dmt_force(h, p[P_HTP], p[P_RTP], p[P_ETP], p[P_A0])


@njit(**KERNEL_OPTIONS)
def _contact(x: np.ndarray, yc: float, p: np.ndarray
             ) -> tuple[float, float, float, float, float, float, float]:
    """Return (h, F, n_y, n_z, z_a, y_a, delta_ps) for state x at stage position yc."""
    s, c = sincos(x[THETA])
    hl = p[P_HL]
    y_a = yc - hl * s
    z_a = p[P_HSET] + x[Z] + hl * (1.0 - c)
    if p[P_SETPOINT_HEIGHT] != 0.0:
        z_a = p[P_HSET]  # the paper's Eqs. 11-12 (item 2): height does not enter contact
    dy = p[P_DSET] + x[YP] - y_a
    delta_ps = 0.0
    if p[P_JKR_FEEDBACK] == 0.0:
        # The integrator's path: one pass, straight-line code (no loop around it).
        dz, dist, h, f = _separation(dy, z_a, delta_ps, p)
        return h, f, dy / dist, dz / dist, z_a, y_a, delta_ps
    f = 0.0
    dist = 1.0
    h = 0.0
    # With feedback (item 10), a fixed-point solve for the particle sinking delta_ps into
    # the substrate, which lowers the particle centre.
    for _ in range(40):
        dz, dist, h, f = _separation(dy, z_a, delta_ps, p)
        new = jkr_depth(p[P_ADH] - f * dz / dist, p[P_RPS], p[P_EPS], p[P_WPS])
        if abs(new - delta_ps) < 1e-18:
            delta_ps = new
            break
        delta_ps = new
    dz = p[P_RP] - delta_ps - z_a
    return h, f, dy / dist, dz / dist, z_a, y_a, delta_ps


@njit(**KERNEL_OPTIONS)
def accelerations(x: np.ndarray, s: float, c: float, f: float, n_y: float, n_z: float,
                  u: float, p: np.ndarray) -> tuple[float, float]:
    """
    Return (theta'' [rad/s^2], z'' [m/s^2]) at state x: the mass matrix solved (Eqs. 8, 9).

    ``s``, ``c`` = sin, cos of theta (the caller has them); ``f`` [N], ``(n_y, n_z)`` the
    DMT force and unit normal of :func:`_contact`; ``u`` [N] the control force. Shared by
    :func:`rhs` and the analytic Jacobian (its dA/dtheta term), so both use the same
    floating-point operations.
    """
    th, thd = x[THETA], x[THETA_DOT]
    hl = p[P_HL]
    q_th = f * hl * (n_y * c - n_z * s) - p[P_KTH] * th - p[P_CTH] * thd
    coup = p[P_MT] * 0.5 * hl
    q_z = -f * n_z + u - p[P_KZ] * x[Z] - p[P_CZ] * x[Z_DOT] - coup * c * thd * thd
    m12 = coup * s
    det = p[P_ITH] * p[P_MZ] - m12 * m12
    return (p[P_MZ] * q_th - m12 * q_z) / det, (p[P_ITH] * q_z - m12 * q_th) / det


@njit(**KERNEL_OPTIONS)
def rhs(t: float, x: np.ndarray, p: np.ndarray, u: float, vel: float, yc0: float,
        t0: float) -> np.ndarray:
    """
    Time derivative of the state (see module docstring).

    ``u`` [N] and the stage velocity ``vel`` [m/s] are held over the period that starts at
    ``t0`` [s] with the stage at ``yc0`` [m]. Returns a new array; the integrator calls
    :func:`rhs_into` (the same operations, no allocation).
    """
    out = np.empty(N_STATES)
    rhs_into(out, t, x, p, u, vel, yc0, t0)
    return out


@njit(**KERNEL_OPTIONS)
def rhs_into(out: np.ndarray, t: float, x: np.ndarray, p: np.ndarray, u: float,
             vel: float, yc0: float, t0: float) -> None:
    """
    Write the time derivative of :func:`rhs` into ``out`` (shape (7,)); no allocation.

    ``out`` must not be ``x`` (the state is read after the first components are written).
    """
    yc = yc0 + vel * (t - t0)
    h, f, ny, nz, z_a, y_a, dps = _contact(x, yc, p)
    v, b = x[YP_DOT], x[BP]
    s, c = sincos(x[THETA])  # as _contact's (the compiler shares them)
    thdd, zdd = accelerations(x, s, c, f, ny, nz, u, p)
    # lugre_force's sum with the bristle rate evaluated once (it is also out[BP]): the
    # same operations in the same order as friction.lugre_force, so the same bits.
    rate = bristle_rate(v, b, p[P_S0], p[P_FC], p[P_FS], p[P_VS])
    r = v / p[P_VD]
    fr = p[P_S0] * b + p[P_S1] * gauss(r) * rate + p[P_FV] * v
    if p[P_FRICTION_SIGN] != 0.0:
        fr = fr * np.sign(v)  # the paper's literal Eq. 15 (item 6)
    out[THETA] = x[THETA_DOT]
    out[YP] = v
    out[Z] = x[Z_DOT]
    out[THETA_DOT] = thdd
    out[YP_DOT] = (f * ny - fr) / p[P_MP]
    out[BP] = rate
    out[Z_DOT] = zdd


def generalized_momenta(x: np.ndarray, p: np.ndarray, stage_velocity: float
                        ) -> tuple[float, float]:
    """
    Momenta conjugate to theta and z, dT/d(theta_dot) and dT/d(z_dot).

    p_theta = I th' + m_t (H'/2) (z' sin(th) - V cos(th)), p_z = M z' + m_t (H'/2) sin(th) th'.
    """
    coup = p[P_MT] * 0.5 * p[P_HL]
    th = x[THETA]
    p_th = p[P_ITH] * x[THETA_DOT] + coup * (
        x[Z_DOT] * math.sin(th) - stage_velocity * math.cos(th))
    p_z = p[P_MZ] * x[Z_DOT] + coup * math.sin(th) * x[THETA_DOT]
    return p_th, p_z


def stage_velocity_step(x: np.ndarray, p: np.ndarray, dv: float) -> np.ndarray:
    """
    State just after the stage velocity jumps by ``dv`` [m/s] (an impulsive base push).

    The base acceleration is a Dirac pulse; the generalized forces stay finite, so the
    momenta of :func:`generalized_momenta` are continuous: [[I, m12], [m12, M]] [dth', dz']
    = [m_t (H'/2) cos(th) dv, 0]. Positions do not jump. (The paper has no such term: its
    Eq. 9 omits the base acceleration; a 50 um/s step kicks th' by about 22 rad/s.)
    """
    coup = p[P_MT] * 0.5 * p[P_HL]
    th = x[THETA]
    m12 = coup * math.sin(th)
    det = p[P_ITH] * p[P_MZ] - m12 * m12
    rhs_th = coup * math.cos(th) * dv
    out = x.copy()
    out[THETA_DOT] += p[P_MZ] * rhs_th / det
    out[Z_DOT] += -m12 * rhs_th / det
    return out


@njit(**KERNEL_OPTIONS)
def interaction(x: np.ndarray, yc: float, p: np.ndarray) -> np.ndarray:
    """
    Interaction outputs at state x, stage position yc; channels :data:`OUTPUT_NAMES`.

    JKR depths are outputs (item 10): tip/particle under load F while in contact
    (h < a0), else 0; particle/substrate under the load A_adh - F n_z (item 11).
    """
    h, f, ny, nz, z_a, y_a, dps = _contact(x, yc, p)
    out = np.empty(len(OUTPUT_NAMES))
    out[O_H] = h
    out[O_F] = f
    fr = lugre_force(x[YP_DOT], x[BP], p[P_S0], p[P_S1], p[P_VD], p[P_FV], p[P_FC],
                     p[P_FS], p[P_VS])
    out[O_FR] = fr
    out[O_DTP] = jkr_depth(f, p[P_RTP], p[P_ETP], p[P_WTP]) if h < p[P_A0] else 0.0
    load = p[P_ADH] - f * nz
    out[O_DPS] = jkr_depth(load, p[P_RPS], p[P_EPS], p[P_WPS])
    out[O_ZA] = z_a
    out[O_YA] = y_a
    out[O_FPS] = load
    out[O_FY] = f * ny
    out[O_FZ] = f * nz
    return out


@njit(nogil=True, **KERNEL_OPTIONS)
def separation_and_force(log: np.ndarray, yc0: float, vel: float, p: np.ndarray
                         ) -> np.ndarray:
    """
    (h, F) at every row (t, x...) of an integrator log over one period, shape (n, 2).

    The stage moves as yc0 + vel (t - t_0) over the period; only the contact geometry is
    evaluated (the period's extremes need no JKR depths).
    """
    out = np.empty((log.shape[0], 2))
    t0 = log[0, 0]
    for i in range(log.shape[0]):
        h, f, ny, nz, z_a, y_a, dps = _contact(log[i, 1:], yc0 + vel * (log[i, 0] - t0), p)
        out[i, 0] = h
        out[i, 1] = f
    return out


@njit(**KERNEL_OPTIONS)
def jacobian(t: float, x: np.ndarray, p: np.ndarray, u: float, vel: float, yc0: float,
             t0: float, scale: np.ndarray) -> np.ndarray:
    """Forward-difference Jacobian d rhs / d x, steps relative to the state ``scale``."""
    f0 = rhs(t, x, p, u, vel, yc0, t0)
    jac = np.empty((N_STATES, N_STATES))
    xp = x.copy()
    for j in range(N_STATES):
        step = 1.5e-8 * max(abs(x[j]), scale[j])
        xp[j] = x[j] + step
        step = xp[j] - x[j]
        fj = rhs(t, xp, p, u, vel, yc0, t0)
        for i in range(N_STATES):
            jac[i, j] = (fj[i] - f0[i]) / step
        xp[j] = x[j]
    return jac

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
Jacobian d rhs / d x of the plant's right-hand side, in closed form (Eqs. 5-19, corrected).

The integrator writes it into its workspace with :func:`jacobian_into`, the controllers'
linearization calls :func:`jacobian`; :func:`input_vector` is d rhs / d u. The
finite-difference form stays available as :func:`jacobian_fd`
(:func:`afm_ros.model.dynamics.jacobian`, 8 right-hand sides) and is what the
``jkr_feedback`` option uses: there the contact is an inner fixed-point solve for
delta_ps (docs/MODEL.md, item 10) whose derivative this module does not carry.

Derivation (notation of :mod:`afm_ros.model.dynamics` and docs/MODEL.md, "Equations as
implemented"). The contact geometry depends on theta, y_p and z only, through
d = (d_y, d_z) = (D_set + y_p - y_c + H' sin th, R_p - z_a) (Eqs. 5, 6, 11, 12)::

    d d_y = (H' cos th, 1, 0) d(th, y_p, z)
    d d_z = (-H' sin th, 0, -1) d(th, y_p, z)     (0 with contact_height: setpoint)
    dh    = n_y d d_y + n_z d d_z                 (h = |d| - R_t - R_p)
    dn_y  = n_z w,  dn_z = -n_y w,                w = (n_z d d_y - n_y d d_z) / |d|
    dF    = F'(h) dh                              (Eq. 13: H R~/(3 h^3), or
                                                   -2 E* sqrt(R~) (a0 - h)^(1/2) below a0)

Generalized forces (Eqs. 8, 9; item 1)::

    dQ_th = H' [dF (n_y c - n_z s) + F w (n_z c + n_y s)]
            - [F H' (n_y s + n_z c) + k_th] d th - c_th d th'
    dQ_z  = -dF n_z - F dn_z - k_z dz - c_z dz' + m_t (H'/2) (s th'^2 d th - 2 c th' d th')

The mass matrix A(th) = [[I, m12], [m12, M]], m12 = m_t (H'/2) sin th, gives
(th'', z'') = A^-1 Q, so d(th'', z'') = A^-1 (dQ - dA (th'', z'')), and dA/dth has
m_t (H'/2) cos th off the diagonal only. The particle (Eq. 15): m_p d y_p'' =
dF n_y + F dn_y - dF_LuGre, with the LuGre partials of
:func:`afm_ros.model.friction.lugre_partials` (Eq. 19). ``friction_sign: paper``
multiplies F_LuGre by sign(v), whose derivative is 0 away from v = 0; at v = 0 the product
is 0 (``np.sign(0) = 0``) and so is its derivative here.

Kinks: at h = a0 exactly the van der Waals slope (the branch :func:`dmt_force` takes);
at v = 0 the side of |v| given by v's sign bit (+0.0: the right-hand slope). The
stage position y_c = y_c0 + V (t - t_0) only shifts d_y: t, V, y_c0 and t_0 enter through
the point of evaluation.
"""
from __future__ import annotations

import math

from numba import njit
import numpy as np

from afm_ros.model import dynamics as dy
from afm_ros.model import KERNEL_OPTIONS
from afm_ros.model.contact import dmt_force_dh
from afm_ros.model.friction import lugre_partials


@njit(**KERNEL_OPTIONS)
def jacobian_into(jac: np.ndarray, t: float, x: np.ndarray, p: np.ndarray, u: float,
                  vel: float, yc0: float, t0: float, scale: np.ndarray) -> None:
    """
    Write d rhs / d x at (t, x) into ``jac`` (shape (7, 7), overwritten; no allocation).

    Arguments as :func:`jacobian`. With ``jkr_feedback`` the finite-difference Jacobian
    is copied in (that path allocates).
    """
    if p[dy.P_JKR_FEEDBACK] != 0.0:
        jac[:, :] = dy.jacobian(t, x, p, u, vel, yc0, t0, scale)
        return
    yc = yc0 + vel * (t - t0)
    h, f, ny, nz, z_a, y_a, dps = dy._contact(x, yc, p)
    dist = h + (p[dy.P_RT] + p[dy.P_RP])
    df = dmt_force_dh(h, p[dy.P_HTP], p[dy.P_RTP], p[dy.P_ETP], p[dy.P_A0])
    th, thd, v, b = x[dy.THETA], x[dy.THETA_DOT], x[dy.YP_DOT], x[dy.BP]
    s, c = dy.sincos(th)
    hl = p[dy.P_HL]
    coup = p[dy.P_MT] * 0.5 * hl
    m12 = coup * s
    ith, mz = p[dy.P_ITH], p[dy.P_MZ]
    det = ith * mz - m12 * m12
    # The accelerations themselves, for the dA/dtheta term: the code dynamics.rhs runs.
    thdd, zdd = dy.accelerations(x, s, c, f, ny, nz, u, p)
    height = 0.0 if p[dy.P_SETPOINT_HEIGHT] != 0.0 else 1.0  # z_a enters d_z (item 2)
    inv_mp = 1.0 / p[dy.P_MP]
    jac[:, :] = 0.0
    jac[dy.THETA, dy.THETA_DOT] = 1.0
    jac[dy.YP, dy.YP_DOT] = 1.0
    jac[dy.Z, dy.Z_DOT] = 1.0
    # Columns theta, y_p, z: through the contact geometry, plus the explicit terms.
    for j in (dy.THETA, dy.YP, dy.Z):
        if j == dy.THETA:
            ddy, ddz = hl * c, -height * hl * s
        elif j == dy.YP:
            ddy, ddz = 1.0, 0.0
        else:
            ddy, ddz = 0.0, -height
        dh = ny * ddy + nz * ddz
        w = (nz * ddy - ny * ddz) / dist
        dny = nz * w
        dnz = -ny * w
        dfh = df * dh
        dq_th = hl * (dfh * (ny * c - nz * s) + f * (dny * c - dnz * s))
        dq_z = -dfh * nz - f * dnz
        if j == dy.THETA:
            dq_th += -f * hl * (ny * s + nz * c) - p[dy.P_KTH]
            dq_z += coup * s * thd * thd
            # -dA/dtheta (theta'', z''): the mass matrix depends on theta.
            dq_th -= coup * c * zdd
            dq_z -= coup * c * thdd
        elif j == dy.Z:
            dq_z -= p[dy.P_KZ]
        jac[dy.THETA_DOT, j] = (mz * dq_th - m12 * dq_z) / det
        jac[dy.Z_DOT, j] = (ith * dq_z - m12 * dq_th) / det
        jac[dy.YP_DOT, j] = (dfh * ny + f * dny) * inv_mp
    # Columns theta' and z': damping and the centripetal term.
    dq_th = -p[dy.P_CTH]
    dq_z = -2.0 * coup * c * thd
    jac[dy.THETA_DOT, dy.THETA_DOT] = (mz * dq_th - m12 * dq_z) / det
    jac[dy.Z_DOT, dy.THETA_DOT] = (ith * dq_z - m12 * dq_th) / det
    dq_z = -p[dy.P_CZ]
    jac[dy.THETA_DOT, dy.Z_DOT] = -m12 * dq_z / det
    jac[dy.Z_DOT, dy.Z_DOT] = ith * dq_z / det
    # Columns y_p' and b_p: LuGre (Eq. 19) on the particle (Eq. 15) and the bristle.
    fr_v, fr_b, rate_v, rate_b = lugre_partials(v, b, p[dy.P_S0], p[dy.P_S1], p[dy.P_VD],
                                                p[dy.P_FV], p[dy.P_FC], p[dy.P_FS],
                                                p[dy.P_VS])
    if p[dy.P_FRICTION_SIGN] != 0.0:
        sg = np.sign(v)  # item 6; d sign / dv = 0 away from v = 0
        fr_v *= sg
        fr_b *= sg
    jac[dy.YP_DOT, dy.YP_DOT] = -fr_v * inv_mp
    jac[dy.YP_DOT, dy.BP] = -fr_b * inv_mp
    jac[dy.BP, dy.YP_DOT] = rate_v
    jac[dy.BP, dy.BP] = rate_b


@njit(**KERNEL_OPTIONS)
def jacobian(t: float, x: np.ndarray, p: np.ndarray, u: float, vel: float, yc0: float,
             t0: float, scale: np.ndarray) -> np.ndarray:
    """
    Exact d rhs / d x of :func:`afm_ros.model.dynamics.rhs`, shape (7, 7).

    Parameters
    ----------
    t : float
        Time [s].
    x : ndarray, shape (7,)
        State, order of :data:`~afm_ros.model.dynamics.STATE_NAMES` (SI).
    p : ndarray, shape (32,)
        Packed parameters (:func:`~afm_ros.model.dynamics.pack`).
    u : float
        Control force on the base [N] (does not enter d rhs / d x).
    vel, yc0, t0 : float
        Stage velocity [m/s], its position [m] at the period start ``t0`` [s].
    scale : ndarray, shape (7,)
        Typical state magnitudes; used only by the ``jkr_feedback`` fallback
        (:func:`jacobian_fd`).

    Returns
    -------
    ndarray, shape (7, 7)
        jac[i, j] = d rhs_i / d x_j, in the units of rhs_i per unit of x_j.

    """
    jac = np.empty((dy.N_STATES, dy.N_STATES))
    jacobian_into(jac, t, x, p, u, vel, yc0, t0, scale)
    return jac


@njit(**KERNEL_OPTIONS)
def input_vector(x: np.ndarray, p: np.ndarray) -> np.ndarray:
    """
    Input column d rhs / d u at state x, shape (7,) [per N] (exact: rhs is affine in u).

    u acts on the base (Eq. 8, item 1), so only the accelerations respond, through the
    inverse mass matrix: (theta'', z'') gains (-m12, I) / (I M - m12^2) per newton.
    """
    m12 = p[dy.P_MT] * 0.5 * p[dy.P_HL] * math.sin(x[dy.THETA])
    det = p[dy.P_ITH] * p[dy.P_MZ] - m12 * m12
    out = np.zeros(dy.N_STATES)
    out[dy.THETA_DOT] = -m12 / det
    out[dy.Z_DOT] = p[dy.P_ITH] / det
    return out


jacobian_fd = dy.jacobian  # forward differences, 8 rhs (the jkr_feedback path)

__all__ = ['input_vector', 'jacobian', 'jacobian_fd', 'jacobian_into']

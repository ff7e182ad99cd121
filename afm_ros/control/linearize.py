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
Successive linearization and the sliding-surface design model (paper Sec. 3.2).

The controller's own model (its :class:`PlantParams`, packed for
:func:`afm_ros.model.dynamics.rhs`) is linearized about the current operating point
(Eq. 21): x_dot ~ f0 + A (x - x0) + B (u - u0). The input enters the model affinely, so
B(x) = f(x, 1) - f(x, 0) is exact.

A :class:`DesignModel` brings a linearization into the regular form of Eq. 22 with the
actuated rate x2 = z_dot last (docs/MODEL.md, Deviations item 5) and the height
coordinate replaced by the apex height error e_z = z_a - h_ref:

- ``reduced`` (default, docs/CONTROL.md 1.1-1.2, items 16-17): singular perturbation, zeroth order:
  the fast particle/bristle states (y_p, y_p_dot, b_p, modes at 1e9-1e11 rad/s) are
  replaced by their quasi-steady state. For a sticking particle that is "no deviation"
  (the bristles, sigma_0 = 1e5 N/m, are four decades stiffer than the tip contact), so
  x1 = [theta, e_z, theta_dot'], x2 = z_dot.
- ``full``: the paper's design on the whole state, x1 = [theta, y_p, e_z, theta_dot',
  y_p_dot', b_p'] (the primes: minus beta_i z_dot, the regular-form shear).

The Riccati equation is solved on scaled coordinates x~ = x / sigma and scaled time
tau = omega t (:func:`scales`): unscaled, the entries of A span 16 decades.
:func:`lq_gain` solves it and checks the answer (stabilizability, residual, P > 0,
closed-loop stability) instead of trusting it: first by the certified Newton-Kleinman of
:mod:`.care` (warm-started from the previous redesign), and by scipy's solver with every
check when that fails.
"""

from __future__ import annotations

from dataclasses import dataclass
import math

from numba import njit
import numpy as np
import scipy.linalg

from afm_ros.control import care
from afm_ros.control.regular_form import regular_form
from afm_ros.control.smallmat import matvec
from afm_ros.model import dynamics, KERNEL_OPTIONS
from afm_ros.model.derived import DerivedConstants
from afm_ros.model.jacobian import jacobian
from afm_ros.model.params import PlantParams
from afm_ros.model.plant import STATE_SCALE

#: Design coordinates of each design model, x2 = z_dot last (Eq. 22).
COORDINATES = {
    'reduced': ('theta', 'e_z', 'theta_dot', 'z_dot'),
    'full': ('theta', 'y_p', 'e_z', 'theta_dot', 'y_p_dot', 'b_p', 'z_dot'),
}
#: Plant states (indices of :data:`dynamics.STATE_NAMES`) behind each design coordinate.
KEPT = {
    'reduced': (dynamics.THETA, dynamics.Z, dynamics.THETA_DOT, dynamics.Z_DOT),
    'full': tuple(range(dynamics.N_STATES)),
}
#: A mode whose PBH margin sigma_min([A11 - lambda I, A12]) / ||[A11, A12]|| is below this
#: counts as uncontrollable (relative to double precision on the scaled model).
PBH_TOLERANCE = 1e-8
#: A Riccati solution whose relative residual exceeds this is rejected.
RESIDUAL_TOLERANCE = 1e-8

#: KEPT as index arrays, built once (numpy indexing by a list converts it at every call).
INDEX = {kind: np.array(kept) for kind, kept in KEPT.items()}
for _index in INDEX.values():
    _index.flags.writeable = False
#: (row of e_z, column of theta) of each design model's transform.
_EZ_THETA = {kind: (COORDINATES[kind].index('e_z'), KEPT[kind].index(dynamics.THETA))
             for kind in KEPT}


@dataclass(frozen=True)
class Linearization:
    """x_dot ~ f0 + A (x - x0) + B (u - u0) at stage position ``stage_position`` (Eq. 21)."""

    t: float
    x0: np.ndarray          #: operating point (7,), order of dynamics.STATE_NAMES
    u0: float               #: input there [N]
    stage_position: float   #: y_c [m]
    f0: np.ndarray          #: f(x0, u0) (7,)
    a: np.ndarray           #: df/dx (7, 7)
    b: np.ndarray           #: df/du (7,)


@njit(**KERNEL_OPTIONS)
def drift_and_input(packed: np.ndarray, x: np.ndarray, stage_position: float
                    ) -> tuple[np.ndarray, np.ndarray]:
    """Return (f(x, 0), B(x)) of the model: drift and input vector (exact, u is affine)."""
    f_zero = dynamics.rhs(0.0, x, packed, 0.0, 0.0, stage_position, 0.0)
    f_one = dynamics.rhs(0.0, x, packed, 1.0, 0.0, stage_position, 0.0)
    return f_zero, f_one - f_zero


@njit(**KERNEL_OPTIONS)
def _operating_point(packed: np.ndarray, x0: np.ndarray, u0: float, stage_position: float
                     ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Return (f(x0, u0), A, B) of :func:`linearize` (one compiled call)."""
    f_zero, b = drift_and_input(packed, x0, stage_position)
    a = jacobian(0.0, x0, packed, u0, 0.0, stage_position, 0.0, STATE_SCALE)
    return f_zero + b * u0, a, b


def linearize(packed: np.ndarray, t: float, x0: np.ndarray, u0: float,
              stage_position: float) -> Linearization:
    """
    Linearize the model about (x0, u0) at the stage position ``stage_position`` (Eq. 21).

    A is the plant's own Jacobian (:func:`afm_ros.model.jacobian.jacobian`, the entry point
    the integrator uses; state scale :data:`STATE_SCALE`), B the exact input vector
    f(x0, 1) - f(x0, 0): 3 kernel calls in all (central differences took 14).
    """
    x0 = np.array(x0, dtype=float)
    f0, a, b = _operating_point(packed, x0, float(u0), float(stage_position))
    return Linearization(t=t, x0=x0, u0=u0, stage_position=stage_position, f0=f0, a=a, b=b)


def scales(model: PlantParams, derived: DerivedConstants) -> tuple[np.ndarray, float]:
    """
    Return (sigma, omega): typical magnitude of each plant state and the time scale.

    Lengths scale with a0 (contact is lost beyond a0), the torsion angle with a0/H' (an
    apex displacement of a0), the bristle with F_s/sigma_0 (its deflection at
    breakaway), rates with omega times that; omega = sqrt(k_theta/I), the torsion mode
    (the fastest mode of the reduced model) [rad/s].
    """
    a0 = model.interaction.interatomic_distance
    omega = math.sqrt(derived.k_theta / derived.inertia_theta)
    angle = a0 / derived.tip_lever
    bristle = model.friction.static_force / model.friction.bristle_stiffness
    sigma = np.array([angle, a0, a0, omega * angle, omega * a0, bristle, omega * a0])
    return sigma, omega


@njit(**KERNEL_OPTIONS)
def _scaled(a: np.ndarray, b: np.ndarray, sigma: np.ndarray, omega: float
            ) -> tuple[np.ndarray, np.ndarray]:
    """Return (A~, B~) of A, B on x~ = x / sigma, tau = omega t (:meth:`DesignModel.scaled`)."""
    return a * sigma.reshape(1, -1) / sigma.reshape(-1, 1) / omega, b / sigma / omega


@njit(**KERNEL_OPTIONS)
def above_nyquist_bound(a11: np.ndarray, omega: float, nyquist: float) -> bool:
    """
    Return whether omega ||A11~||_F > ``nyquist`` [rad/s], A11~ scaled by omega.

    rho(A11~) <= ||A11~||_F: only above this bound can a mode be faster than the Nyquist
    rate, and the eigenvalues must decide.
    """
    return omega * math.sqrt(np.sum(a11 * a11)) > nyquist


@njit(**KERNEL_OPTIONS)
def _to_physical(k_scaled: np.ndarray, sigma: np.ndarray) -> np.ndarray:
    """Return K = sigma_x2 K~ / sigma_x1 (:meth:`DesignModel.to_physical`)."""
    n1 = k_scaled.shape[0]
    out = np.empty(n1)
    for i in range(n1):
        out[i] = sigma[n1] * k_scaled[i] / sigma[i]
    return out


@njit(**KERNEL_OPTIONS)
def surface_gradient(k_scaled: np.ndarray, sigma: np.ndarray, transform: np.ndarray,
                     index: np.ndarray, n_states: int) -> tuple[np.ndarray, np.ndarray]:
    """
    Return (K in SI, g over the plant state) of scaled slopes K~ on a design model.

    K = :meth:`DesignModel.to_physical` (K~), and g = [K, 1] T (``transform``) on the kept
    states ``index``, zero on the others (n_states entries): s = g . (x - ref).
    """
    k_si = _to_physical(k_scaled, sigma)
    n1 = k_si.shape[0]
    combined = matvec(transform[:n1].T, k_si)
    gradient = np.zeros(n_states)
    for j in range(n1 + 1):
        gradient[index[j]] = combined[j] + transform[n1, j]
    return k_si, gradient


@dataclass(frozen=True)
class DesignModel:
    """
    Regular form (Eq. 22) of a linearization: xi = T (x[kept] - ref), xi_dot = A xi + B u.

    ``a``, ``b`` are in physical units; :meth:`scaled` gives them on xi~ = xi / sigma,
    tau = omega t. ``b`` is zero but for its last entry B2 (up to rounding: ``b1_residue``).
    """

    kind: str
    names: tuple[str, ...]
    kept: tuple[int, ...]
    transform: np.ndarray
    a: np.ndarray
    b: np.ndarray
    sigma: np.ndarray
    omega: float
    b1_residue: float

    def scaled(self) -> tuple[np.ndarray, np.ndarray]:
        """Return (A~, B~) of the scaled model; the input stays in N (B~ per N)."""
        return _scaled(self.a, self.b, self.sigma, self.omega)

    def partition(self) -> tuple[np.ndarray, np.ndarray]:
        """Return (A11~, A12~) of the scaled model: the internal dynamics of Eq. 24."""
        a, _ = self.scaled()
        return a[:-1, :-1], a[:-1, -1:]

    def to_physical(self, k_scaled: np.ndarray) -> np.ndarray:
        """Map scaled surface slopes (s~ = x2~ + K~ x1~) to s = x2 + K x1 in SI."""
        return _to_physical(np.ascontiguousarray(k_scaled, dtype=float).ravel(), self.sigma)


def design_model(lin: Linearization, model: PlantParams, derived: DerivedConstants,
                 kind: str = 'reduced') -> DesignModel:
    """Return the ``reduced`` or ``full`` regular-form design model of ``lin``."""
    if kind not in COORDINATES:
        raise ValueError(f'unknown design model {kind!r}; choices: {", ".join(COORDINATES)}')
    index = INDEX[kind]
    ez, th = _EZ_THETA[kind]
    sigma_all, omega = scales(model, derived)
    sigma = sigma_all[index]
    # e_z = h_set + z + H'(1 - cos theta) - h_ref, linearized at theta0; then the shear
    # x1 -= beta x2 that makes B1 = 0 (one kernel: :mod:`.regular_form`).
    c = derived.tip_lever * math.sin(lin.x0[dynamics.THETA])
    transform, a, b, residue = regular_form(lin.a, lin.b, index, ez, th, c, sigma)
    return _design(kind, transform, a, b, residue, sigma, omega)


def _design(kind: str, transform: np.ndarray, a: np.ndarray, b: np.ndarray, residue: float,
            sigma: np.ndarray, omega: float) -> DesignModel:
    """Return the DesignModel of design ``kind`` from its regular form (T, A, B, residue)."""
    return DesignModel(kind=kind, names=COORDINATES[kind], kept=KEPT[kind],
                       transform=transform, a=a, b=b, sigma=sigma, omega=omega,
                       b1_residue=residue)


@njit(**KERNEL_OPTIONS)
def _reduced_design(packed: np.ndarray, x0: np.ndarray, u0: float, stage_position: float,
                    index: np.ndarray, ez: int, th: int, tip_lever: float,
                    sigma: np.ndarray, omega: float, nyquist: float, q: np.ndarray,
                    r: np.ndarray, p0: np.ndarray, warm: bool, tolerance: float
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray,
                               np.ndarray, float, np.ndarray, np.ndarray, int, int]:
    """
    Linearize, take the reduced regular form and solve its CARE: one compiled call.

    The steps of :func:`linearize`, :func:`design_model` (``reduced``), the Nyquist bound
    of the surface's ``_solve`` and :func:`afm_ros.control.care.solve`'s kernel, on the
    same kernels in the same order. Returns (f0, A, B, T, A_rf, B_rf, B1 residue, P, K,
    status, Newton-Kleinman steps); status -1 when ``omega ||A11~||_F`` exceeds
    ``nyquist`` (the eigenvalues must decide), else
    :func:`afm_ros.control.care.care_newton`'s.
    """
    f0, a_full, b_full = _operating_point(packed, x0, u0, stage_position)
    c = tip_lever * math.sin(x0[dynamics.THETA])
    transform, a, b, residue = regular_form(a_full, b_full, index, ez, th, c, sigma)
    a_s, _ = _scaled(a, b, sigma, omega)
    m = index.shape[0] - 1
    a11 = np.ascontiguousarray(a_s[:m, :m])
    a12 = np.ascontiguousarray(a_s[:m, m:])
    if above_nyquist_bound(a11, omega, nyquist):
        return f0, a_full, b_full, transform, a, b, residue, p0, np.zeros((1, m)), -1, 0
    p, k, status, steps, _ = care.care_newton(a11, a12, q, r, p0, warm, tolerance)
    return f0, a_full, b_full, transform, a, b, residue, p, k, status, steps


def reduced_design(packed: np.ndarray, t: float, x0: np.ndarray, u0: float,
                   stage_position: float, derived: DerivedConstants, sigma_all: np.ndarray,
                   omega: float, period: float, q: np.ndarray, r: np.ndarray,
                   p0: np.ndarray | None
                   ) -> tuple[Linearization, DesignModel, np.ndarray, np.ndarray] | None:
    """
    Return (linearization, reduced design model, K~, P) of the common case, or None.

    The same answer as :func:`linearize`, :func:`design_model` and :func:`lq_gain`'s fast
    path (``sigma_all``, ``omega``: :func:`scales`; ``p0`` the warm start), in one kernel
    call instead of ~20 small numpy ones. None when that path would not certify at once
    (A11 near the Nyquist rate pi / ``period``, or a CARE status other than ok): the
    caller then takes the general path, which reports why.
    """
    x0 = np.array(x0, dtype=float)
    sigma = sigma_all[INDEX['reduced']]
    n1 = len(KEPT['reduced']) - 1
    start, warm = care.warm_start(p0, n1)
    ez, th = _EZ_THETA['reduced']
    f0, a_full, b_full, transform, a, b, residue, p, k, status, _ = _reduced_design(
        packed, x0, float(u0), float(stage_position), INDEX['reduced'], ez, th,
        derived.tip_lever, sigma, omega, math.pi / period, q, r, start, warm,
        care.kernel_tolerance(RESIDUAL_TOLERANCE, n1))
    if status != care.OK:
        return None
    lin = Linearization(t=t, x0=x0, u0=u0, stage_position=stage_position, f0=f0, a=a_full,
                        b=b_full)
    return lin, _design('reduced', transform, a, b, residue, sigma, omega), k, p


def reference(lin: Linearization, kind: str, derived: DerivedConstants, model_set_height: float,
              set_height: float) -> np.ndarray:
    """
    Return ref (len(kept)) for xi = T (x[kept] - ref) (docs/CONTROL.md 1.2).

    Positions are deviations from the operating point, the height from the set height
    (so the e_z coordinate is the apex height error to first order), rates from rest.
    """
    x0 = lin.x0
    ref = x0.copy()
    for i in (dynamics.THETA_DOT, dynamics.YP_DOT, dynamics.Z_DOT):
        ref[i] = 0.0
    ref[dynamics.Z] = (set_height - model_set_height
                       - derived.tip_lever * (1.0 - math.cos(x0[dynamics.THETA])))
    return ref[INDEX[kind]]


def _combination(weights: np.ndarray, names: tuple[str, ...]) -> str:
    """Name the states that carry a mode vector (entries above 30 % of the largest)."""
    w = np.abs(weights)
    return ', '.join(n for n, v in zip(names, w) if v >= 0.3 * w.max())


def eigen_range(a: np.ndarray) -> tuple[float, float]:
    """Return the smallest nonzero and the largest eigenvalue magnitude of ``a``."""
    mags = np.abs(np.linalg.eigvals(a))
    nonzero = mags[mags > 0.0]
    return (float(nonzero.min()) if nonzero.size else 0.0), float(mags.max())


def lq_gain(a: np.ndarray, b: np.ndarray, q: np.ndarray, r: np.ndarray,
            names: tuple[str, ...], p0: np.ndarray | None = None, fast: bool = True
            ) -> tuple[np.ndarray | None, np.ndarray | None, list[str]]:
    """
    Solve the CARE P A + A'P - P B R^-1 B'P + Q = 0 (Eq. 27) and check the answer.

    Returns (K = R^-1 B'P, P, problems); K and P are None when ``problems`` is not empty.
    ``names`` label the states (for the messages).

    Fast path (``fast``): certified Newton-Kleinman (:func:`afm_ros.control.care.solve`),
    warm-started from ``p0`` (the previous redesign's P) when given. Its certificates
    (converged, residual, P > 0, closed loop stable) prove a stabilizing solution, hence
    stabilizability, so it returns at once without the PBH test: a mode that is nearly
    uncontrollable (margin below :data:`PBH_TOLERANCE`) yet certified stabilized is
    accepted with its LQ-optimal gain. Otherwise, and whenever the fast path fails, the
    checked path: problems found are modes with Re(lambda) >= 0 that B cannot reach (PBH
    test; then no stabilizing solution exists), a solver failure (scipy's
    ``solve_continuous_are``), a relative residual above :data:`RESIDUAL_TOLERANCE`, P not
    positive definite, an unstable closed loop A - B K.
    """
    if fast:
        solution = care.solve(a, b, q, r, p0, RESIDUAL_TOLERANCE)
        if solution.ok:
            return solution.k, solution.p, []
    problems = []
    n = a.shape[0]
    norm = max(float(np.linalg.norm(np.hstack([a, b]), 2)), 1.0)
    for lam in np.linalg.eigvals(a):
        if lam.real < -1e-9 * norm or lam.imag < 0:
            continue   # stable modes need no control; report a complex pair once
        left, sv, _ = np.linalg.svd(np.hstack([a - lam * np.eye(n), b]))
        if sv[-1] / norm < PBH_TOLERANCE:
            # The left singular vector w: w' x is a combination the input cannot move.
            problems.append(
                f'the mode at lambda = {lam.real:.3g}{lam.imag:+.3g}j (scaled) is not '
                f'stabilizable: the input cannot move its combination of '
                f'{_combination(left[:, -1], names)} (PBH margin {sv[-1] / norm:.1e} < '
                f'{PBH_TOLERANCE:.0e})')
    if problems:
        return None, None, problems
    try:
        p = scipy.linalg.solve_continuous_are(a, b, q, r)
    except (np.linalg.LinAlgError, ValueError) as exc:
        return None, None, [f'Riccati solver failed: {exc}']
    if not np.all(np.isfinite(p)):
        return None, None, ['Riccati solution is not finite']
    k = np.linalg.solve(r, b.T @ p)
    residual = p @ a + a.T @ p - p @ b @ k + q
    scale = max(float(np.linalg.norm(p @ a, 2)), float(np.linalg.norm(q, 2)), 1e-300)
    if np.linalg.norm(residual, 2) / scale > RESIDUAL_TOLERANCE:
        problems.append(f'Riccati residual {np.linalg.norm(residual, 2) / scale:.1e} '
                        f'(relative) exceeds {RESIDUAL_TOLERANCE:.0e}: ill-conditioned')
    p_sym = 0.5 * (p + p.T)
    if np.linalg.eigvalsh(p_sym).min() <= 0.0:
        problems.append('Riccati solution P is not positive definite')
    closed = np.linalg.eigvals(a - b @ k)
    if closed.real.max() >= 0.0:
        problems.append(f'closed loop A11 - A12 K is not stable (max Re lambda = '
                        f'{closed.real.max():.3g})')
    if problems:
        return None, None, problems
    return k, p_sym, []

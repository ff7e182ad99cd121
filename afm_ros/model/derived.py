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
Derived constants of the plant: computed here and only here, from :class:`PlantParams`.

References are to the paper's equations; "item n" to the numbered corrections in
docs/MODEL.md ("Deviations from the paper, and why"). A pure function of the parameters:
:class:`PlantParams` is imported for the annotations only, so that
:mod:`afm_ros.model.params` can import this module without an import cycle.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
import math
from typing import TYPE_CHECKING

from afm_ros.params import ParameterError

if TYPE_CHECKING:  # params imports this module (PlantParams.validate)
    from afm_ros.model.params import PlantParams

#: First-mode effective mass factor of a clamped-free beam (m_c = 0.2427 rho w t L).
EFFECTIVE_MASS_FACTOR = 0.2427


@dataclass(frozen=True)
class DerivedConstants:
    """Stiffnesses, masses, effective contact properties and the initial geometry (SI)."""

    k_z: float            #: vertical stiffness, Eq. 2 [N/m]
    k_theta: float        #: torsional stiffness, Eq. 1 [N m/rad]
    tip_lever: float      #: H' = H + t/2, Eq. 10 [m]
    m_c: float            #: cantilever effective mass [kg] (item 12)
    i_c: float            #: cantilever torsional inertia [kg m^2] (item 12)
    mass_z: float         #: m_t + m_c, vertical inertia [kg]
    inertia_theta: float  #: I_t + I_c about c [kg m^2]
    c_z: float            #: vertical viscous damping [N s/m]
    c_theta: float        #: torsional viscous damping [N m s/rad]
    m_p: float            #: particle mass rho_p (4/3) pi R_p^3 [kg]
    e_tp: float           #: effective modulus tip/particle, E* (item 8) [Pa]
    e_ps: float           #: effective modulus particle/substrate [Pa]
    w_tp: float           #: work of adhesion 2 sqrt(gamma_t gamma_p) [J/m^2]
    w_ps: float           #: work of adhesion particle/substrate [J/m^2]
    r_tp: float           #: effective radius R_t R_p/(R_t + R_p), Eq. 14 [m]
    r_ps: float           #: effective radius particle on a flat substrate = R_p [m]
    adhesion_ps: float    #: A_ps^adh, Eq. 17 [N]
    d_set: float          #: initial horizontal centre distance (item 3) [m]

    @property
    def lateral_apex_stiffness(self) -> float:
        """Lateral stiffness seen at the apex through torsion, k_theta / H'^2 [N/m]."""
        return self.k_theta / self.tip_lever ** 2


def effective_modulus(e1: float, nu1: float, e2: float, nu2: float,
                      form: str = 'standard') -> float:
    """Return E* = [(1 - nu1^2)/E1 + (1 - nu2^2)/E2]^-1 (item 8); ``paper``: (1 - nu)^2."""
    if form == 'paper':
        return 1.0 / ((1.0 - nu1) ** 2 / e1 + (1.0 - nu2) ** 2 / e2)
    return 1.0 / ((1.0 - nu1 ** 2) / e1 + (1.0 - nu2 ** 2) / e2)


def initial_distance(r_t: float, r_p: float, gap: float, set_height: float,
                     sink: float = 0.0) -> float:
    """
    Return D_set for a surface gap ``gap`` at apex height ``set_height`` (item 3).

    D_set = sqrt((R_t + R_p + h0)^2 - (h_set - R_p + sink)^2); ``sink`` is the particle's
    depth in the substrate when JKR depths are fed back (``options.jkr_feedback``).
    """
    arg = (r_t + r_p + gap) ** 2 - (set_height - r_p + sink) ** 2
    if arg <= 0.0:
        # The vertical centre offset alone exceeds R_t + R_p + h0: the tip passes over
        # the particle, it does not overlap it (h0 <= 0 is rejected by the schema).
        raise ParameterError(
            'plant.geometry: no horizontal distance gives the initial gap '
            f'{gap!r} m at set height {set_height!r} m (the apex centre is more than '
            'R_t + R_p + h0 above the particle centre)')
    return math.sqrt(arg)


def _initial_sink(p: PlantParams, d: DerivedConstants) -> float:
    """
    Particle/substrate JKR depth at rest with the gap h0 (used with ``jkr_feedback``).

    With feedback the particle centre sits delta_ps lower, so D_set must include it or the
    initial gap is not h0 (Table 1: 0.42 nm instead of 2 nm, and the particle snaps at
    t = 0). Fixed point of delta = JKR(A_adh - F(h0) n_z(delta)), as in dynamics._contact.
    """
    from afm_ros.model.contact import dmt_force, jkr_depth  # numba only when needed
    g, it = p.geometry, p.interaction
    dist = p.tip.radius + p.particle.radius + g.initial_gap
    force = dmt_force(g.initial_gap, it.hamaker_tp, d.r_tp, d.e_tp, it.interatomic_distance)
    sink = 0.0
    for _ in range(40):
        n_z = (p.particle.radius - sink - g.set_height) / dist
        sink = jkr_depth(d.adhesion_ps - force * n_z, d.r_ps, d.e_ps, d.w_ps)
    return sink


def derive(p: PlantParams) -> DerivedConstants:
    """Compute every derived constant; raise ParameterError for an impossible geometry."""
    cb = p.cantilever
    bending = cb.youngs_modulus * cb.width * cb.thickness ** 3
    k_z = bending / (4.0 * cb.length ** 3)
    k_theta = bending / (6.0 * cb.length * (1.0 + cb.poisson_ratio))
    beam_mass = cb.density * cb.width * cb.thickness * cb.length
    m_c = EFFECTIVE_MASS_FACTOR * beam_mass
    # Polar inertia of the beam section, reduced to its first torsion mode by 4/pi^2.
    i_c = 4.0 / math.pi ** 2 * beam_mass * (cb.width ** 2 + cb.thickness ** 2) / 12.0
    mass_z = cb.tip_mass + m_c
    inertia_theta = cb.tip_inertia + i_c
    tp, pp, sp = p.tip, p.particle, p.substrate
    form = p.options.modulus_form
    if p.geometry.set_height <= tp.radius:
        raise ParameterError(
            f'plant.geometry.set_height: {p.geometry.set_height!r} m puts the tip apex '
            f'(radius {tp.radius!r} m) into the substrate')
    inter = p.interaction
    d = DerivedConstants(
        k_z=k_z,
        k_theta=k_theta,
        tip_lever=cb.tip_height + cb.thickness / 2.0,
        m_c=m_c,
        i_c=i_c,
        mass_z=mass_z,
        inertia_theta=inertia_theta,
        c_z=2.0 * cb.damping_ratio_z * math.sqrt(k_z * mass_z),
        c_theta=2.0 * cb.damping_ratio_theta * math.sqrt(k_theta * inertia_theta),
        m_p=pp.density * 4.0 / 3.0 * math.pi * pp.radius ** 3,
        e_tp=effective_modulus(tp.youngs_modulus, tp.poisson_ratio,
                               pp.youngs_modulus, pp.poisson_ratio, form),
        e_ps=effective_modulus(pp.youngs_modulus, pp.poisson_ratio,
                               sp.youngs_modulus, sp.poisson_ratio, form),
        w_tp=2.0 * math.sqrt(tp.surface_energy * pp.surface_energy),
        w_ps=2.0 * math.sqrt(pp.surface_energy * sp.surface_energy),
        r_tp=tp.radius * pp.radius / (tp.radius + pp.radius),
        r_ps=pp.radius,
        adhesion_ps=(4.0 * math.pi * inter.liquid_surface_energy * pp.radius
                     + inter.hamaker_ps * pp.radius
                     / (6.0 * inter.interatomic_distance ** 2)),
        d_set=initial_distance(tp.radius, pp.radius, p.geometry.initial_gap,
                               p.geometry.set_height),
    )
    if p.options.jkr_feedback:
        d = dataclasses.replace(d, d_set=initial_distance(
            tp.radius, pp.radius, p.geometry.initial_gap, p.geometry.set_height,
            _initial_sink(p, d)))
    return d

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
Plant parameters: the paper's Table 1 plus the values it leaves out (docs/MODEL.md, item 12).

Values live in ``config/default.yaml`` (the shipped default is Table 1); this module is the
schema: names, SI units, constraints. Derived quantities are computed in
:mod:`afm_ros.model.derived` only; that module needs this one for type annotations only, so
the import goes one way (params -> derived), and :meth:`PlantParams.validate` can check
that the derived geometry exists.
"""
from __future__ import annotations

from dataclasses import dataclass

from afm_ros.model.derived import derive
from afm_ros.params import param, ParameterError


@dataclass(frozen=True, kw_only=True)
class CantileverParams:
    """Rectangular silicon microcantilever with a rigid tip (paper Sec. 2.1, Table 1)."""

    thickness: float = param('m', 'positive', 'beam thickness t')
    width: float = param('m', 'positive', 'beam width w')
    length: float = param('m', 'positive', 'beam length L')
    density: float = param('kg/m^3', 'positive', 'beam density rho')
    youngs_modulus: float = param('Pa', 'positive', 'beam Young modulus E')
    poisson_ratio: float = param('1', 'poisson', 'beam Poisson ratio nu')
    tip_height: float = param('m', 'positive', 'tip height H')
    tip_mass: float = param('kg', 'positive', 'tip effective mass m_t')
    tip_inertia: float = param('kg m^2', 'positive', 'tip moment of inertia about c, I_t')
    damping_ratio_z: float = param('1', 'nonnegative', 'vertical mode damping ratio')
    damping_ratio_theta: float = param('1', 'nonnegative', 'torsion mode damping ratio')


@dataclass(frozen=True, kw_only=True)
class BodyParams:
    """Elastic and surface properties of one body (tip apex, particle or substrate)."""

    youngs_modulus: float = param('Pa', 'positive', 'Young modulus')
    poisson_ratio: float = param('1', 'poisson', 'Poisson ratio')
    surface_energy: float = param('J/m^2', 'positive', 'surface energy gamma')


@dataclass(frozen=True, kw_only=True)
class TipParams(BodyParams):
    """Tip apex: a sphere of radius R_t."""

    radius: float = param('m', 'positive', 'tip apex radius R_t')


@dataclass(frozen=True, kw_only=True)
class ParticleParams(BodyParams):
    """Spherical nanoparticle of radius R_p."""

    radius: float = param('m', 'positive', 'particle radius R_p')
    density: float = param('kg/m^3', 'positive', 'particle density rho_p')


@dataclass(frozen=True, kw_only=True)
class InteractionParams:
    """Derjaguin/DMT interaction and adhesion (Eqs. 13, 17)."""

    interatomic_distance: float = param('m', 'positive', 'a0, DMT regularization')
    hamaker_tp: float = param('J', 'positive', 'Hamaker constant tip/particle')
    hamaker_ps: float = param('J', 'positive', 'Hamaker constant particle/substrate')
    liquid_surface_energy: float = param(
        'J/m^2', 'nonnegative', 'gamma_L of the capillary term (0: vacuum cell)')


@dataclass(frozen=True, kw_only=True)
class FrictionParams:
    """LuGre friction between particle and substrate (Eq. 19)."""

    static_force: float = param('N', 'positive', 'F_s')
    coulomb_force: float = param('N', 'positive', 'F_c')
    bristle_stiffness: float = param('N/m', 'positive', 'sigma_0')
    bristle_damping: float = param('N s/m', 'nonnegative', 'sigma_1')
    stribeck_velocity: float = param('m/s', 'positive', 'v_s')
    damping_velocity: float = param('m/s', 'positive', 'v_d')
    viscous_damping: float = param('N s/m', 'nonnegative', 'F_v')

    def validate(self, prefix: str) -> None:
        """Reject F_c > F_s: the Stribeck curve would rise with speed."""
        if self.coulomb_force > self.static_force:
            raise ParameterError(
                f'{prefix}.coulomb_force: must not exceed static_force '
                f'({self.coulomb_force!r} N > {self.static_force!r} N)')


@dataclass(frozen=True, kw_only=True)
class GeometryParams:
    """Set height and initial gap; D_set is derived from the gap (docs/MODEL.md, item 3)."""

    set_height: float = param('m', 'positive', 'h_set, apex centre height at rest')
    initial_gap: float = param('m', 'positive', 'h0, initial tip/particle surface gap')


@dataclass(frozen=True, kw_only=True)
class ModelOptions:
    """Named modelling choices; ``corrected`` values are the defaults (docs/MODEL.md)."""

    modulus_form: str = param('', 'any', 'standard: (1-nu^2); paper: (1-nu)^2 (item 8)',
                              choices=('standard', 'paper'))
    friction_sign: str = param('', 'any', 'lugre: F n_y - F_LuGre; paper: sign(v) F (item 6)',
                               choices=('lugre', 'paper'))
    contact_height: str = param('', 'any', 'actual apex height or paper setpoint (item 2)',
                                choices=('actual', 'setpoint'))
    jkr_feedback: bool = param('', 'any', 'feed JKR depths back into h (item 10, paper)')


@dataclass(frozen=True, kw_only=True)
class IntegratorParams:
    """Stiff integrator tolerances (Radau IIA, docs/MODEL.md)."""

    rtol: float = param('1', 'positive', 'relative tolerance')
    length_tolerance: float = param('m', 'positive', 'absolute tolerance on lengths')
    max_steps: int = param('1', 'positive', 'step limit within one control period')


@dataclass(frozen=True, kw_only=True)
class PlantParams:
    """Everything the plant model needs."""

    cantilever: CantileverParams
    tip: TipParams
    particle: ParticleParams
    substrate: BodyParams
    interaction: InteractionParams
    friction: FrictionParams
    geometry: GeometryParams
    options: ModelOptions
    integrator: IntegratorParams

    def validate(self, prefix: str) -> None:
        """Reject an impossible initial geometry at validation, not when the plant starts."""
        derive(self)

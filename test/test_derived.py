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
Derived constants of the shipped configuration against docs/MODEL.md (Parameters: table).

The reference values were computed independently (by hand from Table 1) and are typed in
here, not recomputed, so a changed formula, unit or default fails the test (rtol 1e-4,
5e-4 for the values the table gives to four digits only).
"""
import copy
import math

import pytest

from afm_ros.config import default_config_path, from_parameters, read_parameters_file
from afm_ros.model import contact, dynamics
from afm_ros.model.derived import derive
from afm_ros.model.plant import Plant

RTOL = 1e-4


def _plant_params(**options):
    raw = copy.deepcopy(read_parameters_file(default_config_path()))
    raw['plant']['options'].update(options)
    return from_parameters(raw).plant


@pytest.fixture(scope='module')
def params():
    return _plant_params()


@pytest.fixture(scope='module')
def derived(params):
    return derive(params)


@pytest.mark.parametrize('name, expected', [
    ('k_z', 0.17804),             # N/m, E w t^3 / (4 L^3)
    ('k_theta', 4.7314e-9),       # N m/rad, E w t^3 / (6 L (1 + nu))
    ('tip_lever', 12.5e-6),       # m, H' = H + t/2
    ('lateral_apex_stiffness', 30.281),  # N/m, k_theta / H'^2
    ('m_p', 3.1526e-17),          # kg
    ('e_tp', 4.4657e9),           # Pa, standard (1 - nu^2) form
    ('e_ps', 4.3462e9),
    ('w_tp', 2.8983),             # J/m^2, 2 sqrt(gamma_t gamma_p)
    ('w_ps', 0.97980),
    ('r_tp', 21.429e-9),          # m, R_t R_p / (R_t + R_p)
    ('adhesion_ps', 14.40e-9),    # N, H_ps R_p / (6 a0^2), gamma_L = 0
    ('d_set', 161.15e-9),         # m, for h0 = 2 nm (item 3)
])
def test_derived_constant_matches_model_notes(derived, name, expected):
    assert getattr(derived, name) == pytest.approx(expected, rel=RTOL)


def test_paper_modulus_form_gives_the_papers_values():
    d = derive(_plant_params(modulus_form='paper'))
    assert d.e_tp == pytest.approx(10.68e9, rel=5e-4)
    assert d.e_ps == pytest.approx(10.18e9, rel=5e-4)


def test_dmt_force_at_a0_from_both_sides_and_at_2nm(params, derived):
    it = params.interaction
    a0 = it.interatomic_distance

    def force(h):
        return contact.dmt_force(h, it.hamaker_tp, derived.r_tp, derived.e_tp, a0)

    assert force(a0) == pytest.approx(-8.5333e-9, rel=RTOL)
    assert force(a0 * (1.0 - 1e-9)) == pytest.approx(-8.5333e-9, rel=RTOL)
    assert force(a0 * (1.0 + 1e-9)) == pytest.approx(-8.5333e-9, rel=RTOL)
    assert force(2e-9) == pytest.approx(-3.0e-10, rel=RTOL)


def test_jkr_zero_load_depths_and_pull_off_forces(derived):
    assert contact.jkr_depth(0.0, derived.r_tp, derived.e_tp, derived.w_tp) == \
        pytest.approx(4.0578e-9, rel=RTOL)
    assert contact.jkr_depth(0.0, derived.r_ps, derived.e_ps, derived.w_ps) == \
        pytest.approx(3.8356e-9, rel=RTOL)
    assert contact.jkr_pull_off_force(derived.r_tp, derived.w_tp) == \
        pytest.approx(-292.67e-9, rel=RTOL)
    assert contact.jkr_pull_off_force(derived.r_ps, derived.w_ps) == \
        pytest.approx(-692.58e-9, rel=RTOL)


def test_mode_frequencies(derived):
    assert math.sqrt(derived.k_z / derived.mass_z) == pytest.approx(2.4117e4, rel=RTOL)
    assert math.sqrt(derived.k_theta / derived.inertia_theta) == \
        pytest.approx(1.0491e6, rel=RTOL)


def test_no_damping_by_default(derived):
    # The paper has no structural damping (item 12); the torsion mode rings.
    assert derived.c_z == 0.0 and derived.c_theta == 0.0


@pytest.mark.parametrize('jkr_feedback', [False, True])
def test_initial_state_has_the_configured_gap(params, jkr_feedback):
    # D_set is derived so that the dynamics' own contact geometry starts at h0: checked
    # through the plant's outputs, not the D_set formula. With JKR feedback the particle
    # sits lower by its substrate depth, which D_set must include.
    p = _plant_params(jkr_feedback=jkr_feedback)
    out = Plant(p).outputs()
    assert out[dynamics.O_H] == pytest.approx(p.geometry.initial_gap, rel=1e-9)
    assert out[dynamics.O_ZA] == pytest.approx(p.geometry.set_height, rel=1e-12)
    assert out[dynamics.O_YA] == 0.0

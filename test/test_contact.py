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
DMT interaction force (Eq. 13) and JKR contact (Eq. 18, corrected) against textbook forms.

References: van der Waals sphere-sphere attraction -H R / (6 h^2); Hertz repulsion
(4/3) E* sqrt(R) d^(3/2); JKR (Johnson, Kendall & Roberts 1971) in its load-radius form
F(a) = K a^3 / R - sqrt(6 pi w K a^3) and depth delta = a^2/R - sqrt(2 pi w a / E*)
(Johnson, Contact Mechanics, 1985), written here independently of the code's closed form.
"""
import math

import numpy as np
import pytest
from scipy.optimize import minimize_scalar

from afm_ros.model import contact

# Table 1 tip/particle values and their derived effective properties (docs/MODEL.md,
# Parameters).
HAMAKER = 33.6e-20       # J
RADIUS = 25e-9 * 150e-9 / 175e-9
MODULUS = 4.4657e9       # Pa, E*
WORK = 2.0 * math.sqrt(1.4 * 1.5)
A0 = 3.75e-10            # m
PAIRS = {  # name: (R~, E*, w) for tip/particle and particle/flat substrate
    'tp': (RADIUS, MODULUS, WORK),
    'ps': (150e-9, 4.3462e9, 2.0 * math.sqrt(1.5 * 0.16)),
}


def dmt(h):
    return contact.dmt_force(h, HAMAKER, RADIUS, MODULUS, A0)


def test_dmt_value_and_continuity_at_a0():
    plateau = -HAMAKER * RADIUS / (6.0 * A0 ** 2)
    assert dmt(A0) == pytest.approx(plateau, rel=1e-12)
    for eps in (1e-15, 1e-18):
        above, below = dmt(A0 + eps), dmt(A0 - eps)
        # Continuous: the jump shrinks with eps (the slope is finite above, and the Hertz
        # term vanishes like eps^1.5 below).
        assert abs(above - below) < 1e-3 * abs(plateau) * eps / 1e-15


@pytest.mark.parametrize('h', [0.4e-9, 0.5e-9, 1e-9, 2e-9, 5e-9, 20e-9])
def test_dmt_attractive_branch_is_van_der_waals(h):
    force = dmt(h)
    assert force < 0.0
    assert force == pytest.approx(-HAMAKER * RADIUS / (6.0 * h * h), rel=1e-12)


def test_dmt_attractive_branch_scales_as_inverse_square():
    hs = np.geomspace(0.5e-9, 50e-9, 9)
    slope = np.polyfit(np.log(hs), np.log([-dmt(h) for h in hs]), 1)[0]
    assert slope == pytest.approx(-2.0, abs=1e-9)


def test_dmt_repulsive_branch_is_hertz_on_the_a0_plateau():
    plateau = dmt(A0)
    depths = np.geomspace(1e-12, 2e-9, 12)  # indentation a0 - h
    hertz = np.array([dmt(A0 - d) - plateau for d in depths])
    expected = 4.0 / 3.0 * MODULUS * math.sqrt(RADIUS) * depths ** 1.5
    np.testing.assert_allclose(hertz, expected, rtol=1e-9)
    slope = np.polyfit(np.log(depths), np.log(hertz), 1)[0]
    assert slope == pytest.approx(1.5, abs=1e-9)


def test_dmt_force_turns_repulsive_where_hertz_cancels_the_attraction():
    # Zero force where (4/3) E* sqrt(R) d^1.5 = H R / (6 a0^2): below it the tip pushes.
    d0 = (HAMAKER * RADIUS / (6.0 * A0 ** 2)
          / (4.0 / 3.0 * MODULUS * math.sqrt(RADIUS))) ** (2.0 / 3.0)
    h0 = A0 - d0
    assert h0 == pytest.approx(-0.08265e-9, rel=1e-3)  # docs/MODEL.md quotes it
    assert abs(dmt(h0)) < 1e-9 * abs(dmt(A0))
    assert dmt(h0 - 1e-12) > 0.0 > dmt(h0 + 1e-12)
    # Monotonic: pressing further always pushes harder; the pull is strongest at a0.
    hs = np.linspace(-1e-9, 5e-9, 2001)
    below = [dmt(h) for h in hs[hs < A0]]
    assert np.all(np.diff(below) < 0.0)
    above = [dmt(h) for h in hs[hs >= A0]]
    assert np.all(np.diff(above) > 0.0)


def _jkr_load(a, radius, modulus, work):
    k = 4.0 / 3.0 * modulus
    return k * a ** 3 / radius - math.sqrt(6.0 * math.pi * work * k * a ** 3)


@pytest.mark.parametrize('pair', sorted(PAIRS))
def test_jkr_zero_load_radius_and_depth(pair):
    radius, modulus, work = PAIRS[pair]
    k = 4.0 / 3.0 * modulus
    a0 = (6.0 * math.pi * work * radius ** 2 / k) ** (1.0 / 3.0)
    assert contact.jkr_contact_radius(0.0, radius, modulus, work) == \
        pytest.approx(a0, rel=1e-12)
    assert contact.jkr_depth(0.0, radius, modulus, work) == \
        pytest.approx(a0 ** 2 / (3.0 * radius), rel=1e-10)


@pytest.mark.parametrize('pair', sorted(PAIRS))
@pytest.mark.parametrize('fraction', [-0.99, -0.5, 0.0, 0.3, 3.0, 100.0])
def test_jkr_radius_and_depth_satisfy_the_load_radius_relation(pair, fraction):
    radius, modulus, work = PAIRS[pair]
    load = fraction * 1.5 * math.pi * work * radius  # from near pull-off to large load
    a = contact.jkr_contact_radius(load, radius, modulus, work)
    assert _jkr_load(a, radius, modulus, work) == pytest.approx(load, abs=1e-9 * abs(
        1.5 * math.pi * work * radius))
    assert contact.jkr_depth(load, radius, modulus, work) == pytest.approx(
        a ** 2 / radius - math.sqrt(2.0 * math.pi * work * a / modulus), rel=1e-9)


@pytest.mark.parametrize('pair', sorted(PAIRS))
def test_jkr_pull_off_is_the_minimum_of_the_load_curve(pair):
    radius, modulus, work = PAIRS[pair]
    pull_off = contact.jkr_pull_off_force(radius, work)
    assert pull_off == pytest.approx(-1.5 * math.pi * work * radius, rel=1e-12)
    a_zero = contact.jkr_contact_radius(0.0, radius, modulus, work)
    best = minimize_scalar(lambda a: _jkr_load(a, radius, modulus, work),
                           bounds=(1e-3 * a_zero, a_zero), method='bounded',
                           options={'xatol': 1e-6 * a_zero})
    assert best.fun == pytest.approx(pull_off, rel=1e-8)
    # At the pull-off load the contact still exists, at the critical radius a_c.
    a_c = contact.jkr_contact_radius(pull_off, radius, modulus, work)
    assert a_c == pytest.approx(best.x, rel=1e-4)
    assert a_c == pytest.approx((1.5 * math.pi * work * radius ** 2
                                 / (4.0 / 3.0 * modulus)) ** (1.0 / 3.0), rel=1e-12)


@pytest.mark.parametrize('pair', sorted(PAIRS))
def test_jkr_below_pull_off_the_surfaces_separate(pair):
    radius, modulus, work = PAIRS[pair]
    pull_off = contact.jkr_pull_off_force(radius, work)
    for load in (1.0001 * pull_off, 2.0 * pull_off, -1.0):
        assert contact.jkr_contact_radius(load, radius, modulus, work) == 0.0
        assert contact.jkr_depth(load, radius, modulus, work) == 0.0


@pytest.mark.parametrize('pair', sorted(PAIRS))
def test_jkr_depth_increases_with_load_and_tends_to_hertz(pair):
    radius, modulus, work = PAIRS[pair]
    pull_off = contact.jkr_pull_off_force(radius, work)
    loads = np.concatenate([np.linspace(pull_off, 0.0, 50), np.geomspace(1e-12, 1e-3, 50)])
    depths = [contact.jkr_depth(f, radius, modulus, work) for f in loads]
    assert np.all(np.diff(depths) > 0.0)
    # Far above the adhesion scale 3 pi w R the adhesive terms fade: Hertz's
    # delta = (F / (K sqrt(R)))^(2/3).
    big = 1e4 * abs(pull_off)
    hertz = (big / (4.0 / 3.0 * modulus * math.sqrt(radius))) ** (2.0 / 3.0)
    assert contact.jkr_depth(big, radius, modulus, work) == pytest.approx(hertz, rel=0.02)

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
LuGre friction (Eq. 19) against its known limits, integrated with scipy, not the plant.

- Steady sliding at constant v: the bristle ODE integrated to steady state gives the
  Stribeck curve sign(v) [F_c + (F_s - F_c) exp(-(v/v_s)^2)] + F_v v.
- Friction opposes the motion, and a sliding particle left alone comes to rest.
- The Dahl limit (sigma_1 = 0, F_s = F_c, F_v = 0): F(x) = F_c (1 - exp(-sigma_0 x / F_c))
  for a displacement x from rest, whatever the velocity history (rate independence).
- The paper's literal sign(v) F (Eq. 15, item 6) propels a particle moving backwards.
"""
import copy
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from afm_ros.config import default_config_path, from_parameters, read_parameters_file
from afm_ros.model import dynamics, friction
from afm_ros.model.derived import derive

# Table 1 friction values.
F_S, F_C, SIGMA0, SIGMA1, V_S, V_D = 1e-9, 6e-10, 1e5, 1.5e-6, 1e-5, 0.1
F_V = 1e-6  # N s/m: not Table 1's 0, so that the viscous term is tested too
M_P = 3.1526e-17  # kg


def stribeck(v):
    return math.copysign(F_C + (F_S - F_C) * math.exp(-(v / V_S) ** 2), v) + F_V * v


def bristle(v, b):
    return friction.bristle_rate(v, b, SIGMA0, F_C, F_S, V_S)


def force(v, b):
    return friction.lugre_force(v, b, SIGMA0, SIGMA1, V_D, F_V, F_C, F_S, V_S)


@pytest.mark.parametrize('v', [1e-7, 3e-6, 1e-5, 2e-5, 5e-5, 1e-3, 2e-2])
@pytest.mark.parametrize('sign', [1.0, -1.0])
def test_steady_state_is_the_stribeck_curve(v, sign):
    v *= sign
    # The bristle relaxes over a sliding distance of g(v) <= F_s / sigma_0 = 1e-14 m.
    t_end = 60.0 * F_S / SIGMA0 / abs(v)
    sol = solve_ivp(lambda t, b: [bristle(v, b[0])], (0.0, t_end), [0.0], method='Radau',
                    rtol=1e-11, atol=1e-26)
    assert sol.success
    b_ss = sol.y[0, -1]
    assert force(v, b_ss) == pytest.approx(stribeck(v), rel=1e-7)
    assert friction.steady_state_friction(v, F_C, F_S, V_S, F_V) == \
        pytest.approx(stribeck(v), rel=1e-12)
    # Friction opposes the motion: the force on the particle, -F, points against v.
    assert force(v, b_ss) * v > 0.0


@pytest.mark.parametrize('v0', [2e-5, -2e-5, 1e-3, -1e-3])
def test_sliding_particle_left_alone_comes_to_rest(v0):
    # m_p v' = -F(v, b), b' = bristle rate; from steady sliding at v0.
    g0 = math.copysign(F_C + (F_S - F_C) * math.exp(-(v0 / V_S) ** 2), v0) / SIGMA0

    def rhs(t, s):
        y, v, b = s
        return [v, -force(v, b) / M_P, bristle(v, b)]

    assert -force(v0, g0) * v0 < 0.0  # decelerates from the start
    # The particle stops within m v0 / F_c (< 0.1 ns); the bristle mode it then rings on
    # (sqrt(sigma_0 / m_p) = 5.6e10 rad/s, damping ratio 0.42) decays within ~1 ns.
    sol = solve_ivp(rhs, (0.0, 3e-9), [0.0, v0, g0], method='Radau', rtol=1e-9,
                    atol=[1e-22, 1e-12, 1e-24])
    assert sol.success
    y, v, b = sol.y
    assert abs(v[-1]) < 1e-6 * abs(v0)
    # At rest no force remains: the bristle has relaxed. The particle slid at most the
    # Coulomb distance m v0^2 / (2 F_c), plus the elastic recoil of the bristle (<= g0).
    assert abs(b[-1]) < 1e-6 * abs(g0)
    assert abs(y[-1]) <= M_P * v0 ** 2 / (2.0 * F_C) + abs(g0)


def test_dahl_limit_is_rate_independent_exponential():
    # sigma_1 = 0, F_s = F_c, F_v = 0: dF/dx = sigma_0 (1 - F/F_c) for x increasing.
    def dahl_force(v, b):
        return friction.lugre_force(v, b, SIGMA0, 0.0, V_D, 0.0, F_C, F_C, V_S)

    def rhs(t, s):
        v = 2e-6 * (1.0 + 0.8 * math.sin(2.0 * math.pi * t / 1e-8))  # varying, > 0
        return [v, friction.bristle_rate(v, s[1], SIGMA0, F_C, F_C, V_S)]

    length = F_C / SIGMA0
    sol = solve_ivp(rhs, (0.0, 3e-8), [0.0, 0.0], method='Radau', rtol=1e-10,
                    atol=[1e-22, 1e-24], dense_output=True)
    assert sol.success
    t = np.linspace(0.0, 3e-8, 301)
    x, b = sol.sol(t)
    assert x[-1] > 5.0 * length  # far enough to see the saturation
    f = np.array([dahl_force(1.0, bi) for bi in b])
    np.testing.assert_allclose(f, F_C * (1.0 - np.exp(-x / length)), rtol=1e-6,
                               atol=1e-9 * F_C)


def _far_particle_packed(friction_sign):
    raw = copy.deepcopy(read_parameters_file(default_config_path()))
    raw['plant']['geometry']['initial_gap'] = 10e-6  # the tip exerts no force
    raw['plant']['options']['friction_sign'] = friction_sign
    p = from_parameters(raw).plant
    return dynamics.pack(p, derive(p))


@pytest.mark.parametrize('v', [3e-5, -3e-5])
def test_plant_friction_decelerates_and_the_papers_sign_does_not_for_v_below_zero(v):
    # In steady sliding the bristle sits at g(v) sign(v); the particle's acceleration is
    # -F_LuGre / m_p (docs/MODEL.md, item 6).
    x = np.zeros(dynamics.N_STATES)
    x[dynamics.YP_DOT] = v
    x[dynamics.BP] = math.copysign(F_C + (F_S - F_C) * math.exp(-(v / V_S) ** 2), v) / SIGMA0
    acc = dynamics.rhs(0.0, x, _far_particle_packed('lugre'), 0.0, 0.0, 0.0, 0.0)
    assert acc[dynamics.YP_DOT] * v < 0.0
    paper = dynamics.rhs(0.0, x, _far_particle_packed('paper'), 0.0, 0.0, 0.0, 0.0)
    if v > 0.0:
        assert paper[dynamics.YP_DOT] == pytest.approx(acc[dynamics.YP_DOT], rel=1e-12)
    else:
        # sign(v) F_LuGre with v < 0: the "friction" pushes the particle along.
        assert paper[dynamics.YP_DOT] * v > 0.0


def test_gauss_is_the_bits_of_exp_and_zero_where_exp_underflows():
    # friction.gauss skips exp where it rounds to 0.0: the same bits as math.exp(-r r) on
    # both sides of the threshold (r^2 = 746), at the underflow edge and far past it.
    rng = np.random.default_rng(3)
    edge = math.sqrt(friction.GAUSS_ZERO)
    rs = np.concatenate([rng.uniform(-40.0, 40.0, 20000), edge + rng.uniform(-0.1, 0.1, 2000),
                         [0.0, -0.0, edge, -edge, math.sqrt(745.13), 1e4, -1e8, math.inf]])
    for r in rs:
        assert friction.gauss(float(r)) == math.exp(-float(r) * float(r))
    assert math.isnan(friction.gauss(math.nan))

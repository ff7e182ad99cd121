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
Analytic Jacobian of the plant's right-hand side against finite differences of ``rhs``.

The reference is independent of :mod:`afm_ros.model.jacobian`: Richardson-extrapolated
differences of :func:`afm_ros.model.dynamics.rhs` itself, central (orders 2, 4, 6) or, next
to a kink, one-sided on the branch's side (orders 1-4), with a step per state chosen from
the scale on which rhs varies there (the distance to the DMT kink h = a0, the Stribeck
velocity, the distance to v = 0). Each entry must agree to RTOL relative, above a floor of
FLOOR times the row's largest contribution at the states' typical magnitudes
(``plant.STATE_SCALE``): an entry below it does not change the row at those magnitudes.

States: every regime of a default run (free flight, contact on both sides of the kink,
stick, slip, arrest; the stage moving, t != t0) and hand-made ones (v = +-0 exactly, large
theta and theta', each option).
"""
from fractions import Fraction
import math

from numba import njit
import numpy as np
import pytest

from afm_ros.config import load_config
from afm_ros.embedded import run_embedded
from afm_ros.model import dynamics as dy
from afm_ros.model import friction
from afm_ros.model.contact import dmt_force, dmt_force_dh
from afm_ros.model.jacobian import input_vector, jacobian, jacobian_fd, jacobian_into
from afm_ros.model.plant import Plant, STATE_SCALE

RTOL = 1e-7
FLOOR = 1e-10


def richardson(g, x0: float, step: float, side: int = 0, levels: int = 3):
    """Differentiate the vector function g at x0: central (side 0) or one-sided (side +-1)."""
    def diff(hh):
        if side == 0:
            xp, xm = x0 + hh, x0 - hh
            return (g(xp) - g(xm)) / (xp - xm)
        xp = x0 + side * hh
        return (g(xp) - g(x0)) / (xp - x0)
    order, gain = (2, 2) if side == 0 else (1, 1)
    table = [diff(step / 2 ** k) for k in range(levels + (side != 0))]
    while len(table) > 1:
        f = 2.0 ** order
        table = [(f * table[k + 1] - table[k]) / (f - 1.0) for k in range(len(table) - 1)]
        order += gain
    return table[0]


def reference(t, x, p, u, vel, yc0, t0):
    """Finite-difference d rhs / d x with per-state steps (see the module docstring)."""
    yc = yc0 + vel * (t - t0)
    h = dy.interaction(x, yc, p)[dy.O_H]
    a0 = p[dy.P_A0]
    # Length over which the force law changes (and the distance to its kink at a0).
    length = a0 - h if h < a0 else min(h - a0, h)
    geo = 1e-2 * length
    v = x[dy.YP_DOT]
    v_scale = min(p[dy.P_VS], p[dy.P_VD])
    steps = {dy.THETA: (geo / p[dy.P_HL], 0), dy.YP: (geo, 0), dy.Z: (geo, 0),
             # rhs is quadratic in theta' and affine in z' and b_p: any step is exact.
             dy.THETA_DOT: (10.0 + abs(x[dy.THETA_DOT]), 0), dy.Z_DOT: (1e-4, 0),
             dy.BP: (1e-14 + abs(x[dy.BP]), 0)}
    if abs(v) > v_scale:
        steps[dy.YP_DOT] = (1e-3 * v_scale, 0)
    else:
        # |v| has its kink at 0: stay on v's side (the sign bit for +-0).
        steps[dy.YP_DOT] = (1e-3 * v_scale, int(math.copysign(1.0, v)))
    jac = np.empty((dy.N_STATES, dy.N_STATES))
    for j, (step, side) in steps.items():
        def g(xj, j=j):
            xx = x.copy()
            xx[j] = xj
            return dy.rhs(t, xx, p, u, vel, yc0, t0)
        jac[:, j] = richardson(g, x[j], step, side)
    return jac


def assert_matches(jac, ref, label=''):
    contrib = np.abs(ref) * STATE_SCALE[None, :]
    floor = FLOOR * contrib.max(axis=1, keepdims=True) / STATE_SCALE[None, :]
    bad = np.abs(jac - ref) > RTOL * np.abs(ref) + floor
    assert not bad.any(), (
        f'{label}: entries {np.argwhere(bad).tolist()} differ:\n'
        f'analytic\n{jac[bad]}\nreference\n{ref[bad]}')


@pytest.fixture(scope='module')
def packed():
    return Plant(load_config().plant).packed


def default_run_states(packed):
    """(t, x, vel, yc0, t0, h) at every integrator step of the default run."""
    rec = run_embedded(load_config())
    rows = []
    for k, (ts, xs) in enumerate(zip(rec.substep_t, rec.substep_x)):
        t0, yc0, vel = rec.t[k], rec.stage_position[k], rec.stage_velocity[k]
        for t, x in zip(ts, xs):
            h = dy.interaction(x, yc0 + vel * (t - t0), packed)[dy.O_H]
            rows.append((t, x, vel, yc0, t0, h))
    return rows


@pytest.fixture(scope='module')
def run_states(packed):
    return default_run_states(packed)


def pick(rows, packed, regime):
    """Return the integrator state of the default run that best represents ``regime``."""
    a0, v_s = packed[dy.P_A0], packed[dy.P_VS]
    v = np.array([r[1][dy.YP_DOT] for r in rows])
    b = np.array([r[1][dy.BP] for r in rows])
    h = np.array([r[5] for r in rows])
    idx = np.arange(len(rows))
    if regime == 'free':
        i = int(np.argmax(h))
    elif regime == 'contact_deep':
        i = int(np.argmin(h))
    elif regime == 'contact_above_kink':  # in reach of the kink, on the vdW side
        ok = h > a0 * 1.02
        i = idx[ok][np.argmin(h[ok])]
    elif regime == 'contact_below_kink':
        ok = h < a0 * 0.98
        i = idx[ok][np.argmax(h[ok])]
    elif regime == 'stick':  # the bristle loaded, the particle at rest
        ok = (np.abs(v) < 1e-3 * v_s) & (h < a0)
        i = idx[ok][np.argmax(np.abs(b[ok]))]
    elif regime == 'slip':
        i = int(np.argmax(np.abs(v)))
    elif regime == 'arrest':  # in contact, |v| falling through the Stribeck range
        speed = np.abs(v)
        # Within the last 40 steps a fast slip (20 found 12 candidates in the default run,
        # and none once the integrator's step sequence changed: a picker, not a check).
        recent = np.array([speed[max(k - 40, 0):k + 1].max() for k in idx])
        ok = ((h < a0) & (speed < v_s) & (speed > 1e-2 * v_s) & (recent > 100.0 * v_s)
              & (np.roll(speed, 1) > speed) & (speed > np.roll(speed, -1)))
        ok[0] = ok[-1] = False
        i = idx[ok][0]
    t, x, vel, yc0, t0, hh = rows[i]
    assert t != t0 and vel != 0.0  # the stage moves within the period
    return t, x.copy(), vel, yc0, t0


REGIMES = ('free', 'contact_deep', 'contact_above_kink', 'contact_below_kink', 'stick',
           'slip', 'arrest')


@pytest.mark.parametrize('regime', REGIMES)
def test_matches_finite_differences_in_every_regime_of_a_run(run_states, packed, regime):
    t, x, vel, yc0, t0 = pick(run_states, packed, regime)
    u = 3e-9
    jac = jacobian(t, x, packed, u, vel, yc0, t0, STATE_SCALE)
    assert_matches(jac, reference(t, x, packed, u, vel, yc0, t0), regime)


def with_options(p, friction_sign=0.0, setpoint=0.0, jkr=0.0):
    q = p.copy()
    q[dy.P_FRICTION_SIGN], q[dy.P_SETPOINT_HEIGHT], q[dy.P_JKR_FEEDBACK] = \
        friction_sign, setpoint, jkr
    return q


def rotated(x, p, theta):
    """Turn x to torsion angle ``theta``, moving y_p and z so that d (and h) stay put."""
    hl, old = p[dy.P_HL], x[dy.THETA]
    out = x.copy()
    out[dy.THETA] = theta
    out[dy.YP] -= hl * (math.sin(theta) - math.sin(old))
    out[dy.Z] -= hl * (math.cos(old) - math.cos(theta))
    return out


def hand_made(rows, packed, name):
    """States the run does not visit: v = +-0, large theta and theta', stage reversed."""
    t, x, vel, yc0, t0 = pick(rows, packed, 'stick' if 'zero' in name else 'contact_deep')
    if name == 'v_plus_zero':
        x[dy.YP_DOT] = 0.0
    elif name == 'v_minus_zero':
        x[dy.YP_DOT] = -0.0
    elif name == 'contact_turned':  # theta 300x the run's, fast torsion, bristle loaded
        x = rotated(x, packed, 2e-3)
        x[dy.THETA_DOT], x[dy.Z_DOT], x[dy.BP] = 3e3, -0.02, 8e-15
    elif name == 'free_turned':  # far out of contact: the mass matrix and centripetal term
        x[dy.THETA], x[dy.THETA_DOT], x[dy.Z_DOT] = 0.3, -4e3, 0.05
    elif name == 'stage_reversed':
        vel, t = -2e-5, t0 + 7e-7
    return t, x, vel, yc0, t0


HAND_MADE = ('v_plus_zero', 'v_minus_zero', 'contact_turned', 'free_turned',
             'stage_reversed')


@pytest.mark.parametrize('name', HAND_MADE)
def test_matches_finite_differences_at_hand_made_states(run_states, packed, name):
    t, x, vel, yc0, t0 = hand_made(run_states, packed, name)
    jac = jacobian(t, x, packed, -2e-9, vel, yc0, t0, STATE_SCALE)
    ref = reference(t, x, packed, -2e-9, vel, yc0, t0)
    assert_matches(jac, ref, name)
    if name.endswith('turned'):  # the theta coupling is large enough to be checked here
        for i, j in ((dy.THETA_DOT, dy.THETA_DOT), (dy.Z_DOT, dy.THETA_DOT),
                     (dy.Z_DOT, dy.THETA)):
            assert jac[i, j] == pytest.approx(ref[i, j], rel=RTOL), (i, j)


@pytest.mark.parametrize('regime', ('free', 'contact_deep', 'contact_below_kink', 'stick',
                                    'slip', 'arrest'))
@pytest.mark.parametrize('option', ('friction_sign', 'setpoint'))
def test_matches_finite_differences_with_each_option(run_states, packed, regime, option):
    p = with_options(packed, **{option: 1.0})
    t, x, vel, yc0, t0 = pick(run_states, packed, regime)
    if regime == 'free' and option == 'setpoint':
        x = rotated(x, packed, 1e-4)  # theta must not reach the contact either
    jac = jacobian(t, x, p, 0.0, vel, yc0, t0, STATE_SCALE)
    assert_matches(jac, reference(t, x, p, 0.0, vel, yc0, t0), f'{regime}/{option}')
    if option == 'setpoint':  # the height does not enter the contact (item 2)
        assert jac[dy.YP_DOT, dy.Z] == 0.0
        assert jac[dy.Z_DOT, dy.Z] == pytest.approx(
            -packed[dy.P_KZ] * packed[dy.P_ITH]
            / (packed[dy.P_ITH] * packed[dy.P_MZ]
               - (0.5 * packed[dy.P_MT] * packed[dy.P_HL] * math.sin(x[dy.THETA])) ** 2),
            rel=1e-12)


def test_paper_friction_sign_at_rest_drops_the_friction_terms(run_states, packed):
    # rhs jumps at v = 0 with sign(v) F_LuGre (item 6); at v = 0 it takes sign(0) = 0, so
    # the friction contributes nothing there, and its derivative is taken as 0 too.
    t, x, vel, yc0, t0 = hand_made(run_states, packed, 'v_plus_zero')
    assert x[dy.BP] != 0.0
    plain = jacobian(t, x, packed, 0.0, vel, yc0, t0, STATE_SCALE)
    paper = jacobian(t, x, with_options(packed, friction_sign=1.0), 0.0, vel, yc0, t0,
                     STATE_SCALE)
    assert paper[dy.YP_DOT, dy.YP_DOT] == 0.0 and paper[dy.YP_DOT, dy.BP] == 0.0
    assert plain[dy.YP_DOT, dy.BP] != 0.0
    paper[dy.YP_DOT, [dy.YP_DOT, dy.BP]] = plain[dy.YP_DOT, [dy.YP_DOT, dy.BP]]
    np.testing.assert_array_equal(paper, plain)


def test_jkr_feedback_uses_the_finite_difference_jacobian(run_states, packed):
    p = with_options(packed, jkr=1.0)
    for regime in ('free', 'contact_deep', 'stick'):
        t, x, vel, yc0, t0 = pick(run_states, packed, regime)
        np.testing.assert_array_equal(
            jacobian(t, x, p, 0.0, vel, yc0, t0, STATE_SCALE),
            jacobian_fd(t, x, p, 0.0, vel, yc0, t0, STATE_SCALE))


@pytest.mark.parametrize('regime', ('free', 'contact_deep', 'slip'))
@pytest.mark.parametrize('theta', (0.0, 2e-3))
def test_input_vector_is_the_response_to_a_unit_force(run_states, packed, regime, theta):
    t, x, vel, yc0, t0 = pick(run_states, packed, regime)
    x = rotated(x, packed, theta)
    col = input_vector(x, packed)
    diff = (dy.rhs(t, x, packed, 1.0, vel, yc0, t0) - dy.rhs(t, x, packed, 0.0, vel, yc0, t0))
    np.testing.assert_allclose(col, diff, rtol=1e-9, atol=1e-9 * np.abs(diff).max())
    # Independently: the mass matrix [[I, m12], [m12, M]] solved exactly (in rationals: it
    # is ill-conditioned, cond ~ M / I ~ 1e11) for a unit base force.
    m12 = Fraction(0.5 * packed[dy.P_MT] * packed[dy.P_HL] * math.sin(theta))
    inertia, mass = Fraction(packed[dy.P_ITH]), Fraction(packed[dy.P_MZ])
    det = inertia * mass - m12 * m12
    acc = [float(-m12 / det), float(inertia / det)]
    np.testing.assert_allclose(col[[dy.THETA_DOT, dy.Z_DOT]], acc, rtol=1e-14, atol=0.0)
    assert not col[[dy.THETA, dy.YP, dy.Z, dy.YP_DOT, dy.BP]].any()


def test_dmt_slope_on_both_sides_and_at_the_kink(packed):
    args = packed[dy.P_HTP], packed[dy.P_RTP], packed[dy.P_ETP], packed[dy.P_A0]
    a0 = args[-1]
    for h in (-5e-10, -1e-10, 0.3 * a0, 0.99 * a0, 1.01 * a0, 2e-9, 2e-8):
        step = 1e-2 * abs(h - a0)
        ref = richardson(lambda hh: np.array([dmt_force(hh, *args)]), h, step)[0]
        assert dmt_force_dh(h, *args) == pytest.approx(ref, rel=1e-9), h
    # At a0 dmt_force is on its van der Waals branch: the slope is the right-hand one.
    right = richardson(lambda hh: np.array([dmt_force(hh, *args)]), a0, 1e-3 * a0, 1, 4)[0]
    assert dmt_force_dh(a0, *args) == pytest.approx(right, rel=1e-9)
    assert dmt_force_dh(np.nextafter(a0, 0.0), *args) < 1e-6 * right  # Hertz side: ~0


# Table 1 friction, with a viscous term so that F_v is tested too (as test_friction.py).
LUGRE = {'sigma0': 1e5, 'sigma1': 1.5e-6, 'v_d': 0.1, 'f_v': 1e-6, 'f_c': 6e-10, 'f_s': 1e-9,
         'v_s': 1e-5}


@pytest.mark.parametrize('v', (3e-3, 2e-5, -7e-6, 4e-8, 1e-13, 0.0, -0.0, -1e-13))
@pytest.mark.parametrize('b', (9e-15, -4e-15))
def test_lugre_and_bristle_partials_match_finite_differences(v, b):
    c = LUGRE
    args_rate = (c['sigma0'], c['f_c'], c['f_s'], c['v_s'])
    args_force = (c['sigma0'], c['sigma1'], c['v_d'], c['f_v'], c['f_c'], c['f_s'], c['v_s'])

    def both(vv, bb):
        return np.array([friction.bristle_rate(vv, bb, *args_rate),
                         friction.lugre_force(vv, bb, *args_force)])
    side = 0 if abs(v) > c['v_s'] else int(math.copysign(1.0, v))
    ref_v = richardson(lambda vv: both(vv, b), v, 1e-3 * c['v_s'], side, 4)
    ref_b = richardson(lambda bb: both(v, bb), b, 1e-14, 0)
    rate = friction.bristle_rate_partials(v, b, *args_rate)
    force = friction.lugre_partials(v, b, *args_force)
    assert force[2:] == rate
    np.testing.assert_allclose([rate[0], force[0]], ref_v, rtol=1e-7, atol=0.0)
    np.testing.assert_allclose([rate[1], force[1]], ref_b, rtol=1e-7, atol=1e-20)
    ref_s = richardson(lambda vv: np.array([friction.stribeck_force(vv, c['f_c'], c['f_s'],
                                                                    c['v_s'])]),
                       v, 1e-3 * c['v_s'])[0]
    assert friction.stribeck_force_dv(v, c['f_c'], c['f_s'], c['v_s']) == pytest.approx(
        ref_s, rel=1e-7, abs=1e-12 * c['f_s'] / c['v_s'])


@njit
def _from_compiled_code(t, x, p, vel, yc0, t0, scale, n):
    jac = np.empty((dy.N_STATES, dy.N_STATES))
    acc = np.zeros((dy.N_STATES, dy.N_STATES))
    for _ in range(n):
        jacobian_into(jac, t, x, p, 0.0, vel, yc0, t0, scale)
        acc += jac
    return acc / n, jacobian(t, x, p, 0.0, vel, yc0, t0, scale), input_vector(x, p)


def test_callable_from_compiled_code(run_states, packed):
    t, x, vel, yc0, t0 = pick(run_states, packed, 'stick')
    mean, jac, col = _from_compiled_code(t, x, packed, vel, yc0, t0, STATE_SCALE, 3)
    direct = jacobian(t, x, packed, 0.0, vel, yc0, t0, STATE_SCALE)
    np.testing.assert_array_equal(jac, direct)
    np.testing.assert_allclose(mean, direct, rtol=1e-15)
    np.testing.assert_array_equal(col, input_vector(x, packed))

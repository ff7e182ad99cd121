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
The discrete-time optimal SMC (afm_ros.control.discrete_smc) against its design.

- The ZOH Gamma equals scipy's zero-order-hold discretization (cont2discrete) and, for a
  scalar, the closed form (exp(a T) - 1) / a.
- At the design points of both regimes the sampled closed loop is stable: every
  eigenvalue inside the unit circle, with rho - M |h.B| / phi and 1 - L among them, the
  sliding poles exp(lambda T) of the continuous design to first order in T.
- A known constant disturbance force added to every command is estimated: d^ (with) -
  d^ (without) converges to h.B times that force.
- Model error: with the controller's H_tp off by +-20 % the DEFAULT controller (whatever
  ``controller.name`` of the shipped file says; discrete_smc since issue 13) keeps e RMS
  <= 2 pm on the default scenario (issue 13, item 6; the paper's continuous ``smc`` gives
  12.6 pm, so the check fails if the default goes back to it).
"""

import copy

import numpy as np
import pytest
import scipy.signal

from afm_ros.config import default_config_path, from_parameters, read_parameters_file
from afm_ros.control import linearize as lz
from afm_ros.control.discrete_smc import DiscreteSmcController, kept_zoh, zoh_gamma
from afm_ros.control.poles import main as poles_main
from afm_ros.control.poles import regime_poles
from afm_ros.embedded import run_embedded
from afm_ros.metrics import summary_metrics
from afm_ros.params import ParameterError

NAME = 'discrete_smc'


def config_with(gains=None, model=None):
    raw = copy.deepcopy(read_parameters_file(default_config_path()))
    raw['controller']['name'] = NAME
    raw['controller'][NAME].update(gains or {})
    if model:
        raw['controller']['model'] = model
    return from_parameters(raw)


def test_zoh_gamma_equals_scipy_zero_order_hold():
    rng = np.random.default_rng(3)
    # Entries spanning decades, as the kept model's do (rates ~1e6 times the positions).
    sigma = np.array([1e-10, 1e-10, 1e-4, 1e-3])
    a = rng.normal(size=(4, 4)) * 1e6 * sigma[:, None] / sigma[None, :]
    b = rng.normal(size=(4, 1)) * sigma[:, None]
    period = 1e-6
    gamma = zoh_gamma(a, sigma, period)
    _, bd, _, _, _ = scipy.signal.cont2discrete((a, b, np.eye(4), np.zeros((4, 1))),
                                                period, method='zoh')
    assert np.allclose((gamma @ b) / sigma[:, None], bd / sigma[:, None], rtol=1e-9,
                       atol=1e-12)
    scalar = zoh_gamma(np.array([[-3e5]]), np.ones(1), period)
    assert scalar[0, 0] == pytest.approx((np.exp(-3e5 * period) - 1) / -3e5, rel=1e-12)


def test_kept_zoh_is_the_zoh_of_the_kept_block_and_its_surface_row():
    rng = np.random.default_rng(5)
    sigma_all = np.array([1e-5, 1e-10, 1e-10, 1e1, 1e-4, 1e-14, 1e-3])
    a_full = rng.normal(size=(7, 7)) * 1e6 * sigma_all[:, None] / sigma_all[None, :]
    index = np.array([0, 2, 3, 6])
    g_kept = rng.normal(size=4) / sigma_all[index]
    gamma, h = kept_zoh(a_full, index, sigma_all[index], 1e-6, g_kept)
    assert np.array_equal(gamma, zoh_gamma(np.ascontiguousarray(a_full[np.ix_(index, index)]),
                                           sigma_all[index], 1e-6))
    np.testing.assert_allclose(h, g_kept @ gamma, rtol=1e-12,
                               atol=1e-15 * np.abs(g_kept @ gamma).max())


@pytest.fixture(scope='module')
def poles():
    return regime_poles(config_with(), {'approach': 10e-6, 'contact': 40e-6})


@pytest.mark.parametrize('regime', ['approach', 'contact'])
def test_sampled_closed_loop_is_stable_at_the_design_point(poles, regime):
    p = poles[regime]
    z = p['sampled']
    assert len(z) == 5 and np.all(np.abs(z) < 1.0)
    gains = config_with().controller.gains[NAME]
    # 1 - L (the estimate) is an eigenvalue; so is the s pole rho - M |h.B| / phi, which
    # lies in (-1, rho) for the shipped gains.
    assert np.min(np.abs(z - (1.0 - gains.estimator_gain))) < 1e-9
    s_pole = [v for v in z if abs(v.imag) < 1e-12 and -1.0 < v.real < gains.reaching_ratio
              and abs(v.real - (1.0 - gains.estimator_gain)) > 1e-9]
    assert len(s_pole) >= 1
    # The sliding poles are the continuous ones sampled, to first order in T (the
    # ZOH of a loop closed on s_k+1, not s_dot, moves them by O((lambda T)^2)).
    t = p['period']
    for lam in p['sliding']:
        assert np.min(np.abs(z - np.exp(lam * t))) < 0.05 * max(abs(lam * t), 1e-3)


def test_disturbance_estimate_converges_on_a_constant_disturbance():
    config = config_with()
    gains = config.controller.gains[NAME]
    model = config.controller.model(config.raw['plant'])
    period = config.scenario.control_period
    force = 2e-10   # N, added to every command by the plant side

    class Disturbed(DiscreteSmcController):
        def update(self, obs):
            u = super().update(obs) + self.offset
            self.seen.append((self.disturbance, float(self._h @ self._b_last)))
            return u

        def _compute(self, obs):
            _, b = lz.drift_and_input(self.packed, obs.state, obs.stage_position)
            self._b_last = b[lz.INDEX['reduced']]
            return super()._compute(obs)

    estimates = {}
    for offset in (0.0, force):
        ctrl = Disturbed(gains, model, period, config.controller.saturation)
        ctrl.offset, ctrl.seen = offset, []
        run_embedded(config, ctrl, n_ticks=18)     # approach only (contact at ~20 us)
        estimates[offset] = ctrl.seen
    # Ticks 11-17: the surface of the redesign at 10 us, the estimate settled (L = 0.7).
    for k in range(12, 18):
        d0, _ = estimates[0.0][k]
        d1, h_b = estimates[force][k]
        assert d1 - d0 == pytest.approx(h_b * force, rel=0.02), k
    first = estimates[force][1][0] - estimates[0.0][1][0]
    assert first == pytest.approx(gains.estimator_gain * estimates[force][1][1] * force,
                                  rel=0.05)


@pytest.mark.parametrize('factor', [0.8, 1.2])
def test_the_default_controller_keeps_the_height_error_small_under_a_hamaker_error(factor):
    # The shipped file as it is (no controller name set here): the default is under test.
    raw = copy.deepcopy(read_parameters_file(default_config_path()))
    nominal = raw['plant']['interaction']['hamaker_tp']
    raw['controller']['model'] = {'interaction': {'hamaker_tp': nominal * factor}}
    config = from_parameters(raw)
    rec = run_embedded(config)
    m = summary_metrics(rec, config)
    assert m['success'], config.controller.name
    # Measured (discrete_smc): 0.79 pm at 0.8, 0.98 pm at 1.2; smc: 11.8, 12.6 pm.
    assert m['height_error_rms'] <= 2e-12, (config.controller.name, m['height_error_rms'])


@pytest.mark.parametrize('key, value, message', [
    ('reaching_ratio', 1.5, 'controller.discrete_smc.reaching_ratio: must lie in'),
    ('estimator_gain', -0.1, 'controller.discrete_smc.estimator_gain: must lie in'),
    ('q1', [1.0, 1.0], "design 'reduced' needs 3"),
])
def test_bad_gains_are_rejected(key, value, message):
    with pytest.raises(ParameterError, match=message):
        config_with({key: value})


def test_poles_command_prints_both_regimes(capsys):
    assert poles_main([]) == 0
    out = capsys.readouterr().out
    assert 'approach (design at t = 10.0 us)' in out and 'contact (design at t = 40.0 us)' in out
    assert out.count('discrete SMC, sampled closed loop') == 2

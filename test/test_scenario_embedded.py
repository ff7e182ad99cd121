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
The default scenario in-process (``run_embedded``, PID height hold): the paper's story.

Measured on the integrator's sub-steps (``RunRecord.substep_t``/``substep_x``; slips last
nanoseconds, so per-tick samples would miss them):

1. Approach: the particle is at rest (displacements of femtometres: the LuGre bristle's
   elastic pre-sliding) while the van der Waals pull grows.
2. Snap-in: with Table 1 values the lateral pull F n_y reaches F_s at h of about 1.05 nm,
   well before the contact distance a0 (the pull at a0 is 8.5 nN, 8.5 F_s): the particle
   breaks away and snaps onto the tip. Predicted break-away separation
   h* = sqrt(H R~ n_y / (6 F_s)); docs/MODEL.md quantifies the event.
3. Pushing: stick-slip (many nanosecond slips of ~0.03 nm, the particle at rest in
   between) with a mean velocity equal to the stage velocity; the separation stays in
   the contact region h < a0 from the moment the snap has settled.
"""
import math

import numpy as np
import pytest

from afm_ros.config import load_config
from afm_ros.control.registry import create
from afm_ros.embedded import run_embedded
from afm_ros.model import dynamics
from afm_ros.model.derived import derive

V_STAGE = 5e-5


@pytest.fixture(scope='module')
def run():
    config = load_config()
    # The PID hold whatever controller the shipped file names (its gains are in it).
    pid = create(config.controller, config.raw['plant'], config.scenario.control_period,
                 name='pid')
    rec = run_embedded(config, controller=pid)
    packed = dynamics.pack(config.plant, derive(config.plant))
    t = np.concatenate(rec.substep_t)
    x = np.concatenate(rec.substep_x)
    # Stage position at each sub-step: tick start plus V (t - t_k) within the tick.
    ticks = np.concatenate([np.full(len(s), k) for k, s in enumerate(rec.substep_t)])
    yc = np.asarray(rec.stage_position)[ticks] + \
        np.asarray(rec.stage_velocity)[ticks] * (t - np.asarray(rec.t)[ticks])
    out = np.array([dynamics.interaction(xi, yi, packed) for xi, yi in zip(x, yc)])
    return config, rec, t, x, out


def test_scenario_is_the_default_one(run):
    config, rec, t, x, out = run
    sc = config.scenario
    assert sc.segment_names == ('approach', 'push')
    assert sc.control_period == 1e-6 and sc.n_ticks == 60
    assert np.all(np.asarray(rec.stage_velocity[:-1]) == V_STAGE)
    assert t[-1] == pytest.approx(60e-6, rel=1e-12)


def test_particle_is_at_rest_while_the_pull_is_below_static_friction(run):
    config, rec, t, x, out = run
    f_s = config.plant.friction.static_force
    pull = -out[:, dynamics.O_FY]
    below = pull < 0.98 * f_s
    first = np.argmax(~below)
    assert first > 0 and np.all(below[:first])
    # Whole approach segment before that: femtometres, i.e. the bristle's elastic
    # deflection F / sigma_0 (1e-14 m at F_s), no sliding.
    assert np.max(np.abs(x[:first, dynamics.YP])) < 5.0 * f_s / \
        config.plant.friction.bristle_stiffness
    assert t[first] > 19e-6  # the pull only reaches F_s at the end of the approach


def test_particle_snaps_onto_the_tip_when_the_pull_reaches_static_friction(run):
    config, rec, t, x, out = run
    p = config.plant
    f_s, a0 = p.friction.static_force, p.interaction.interatomic_distance
    slid = np.abs(x[:, dynamics.YP]) > 1e-12  # the first picometre of sliding
    k = np.argmax(slid)
    pull = -out[k, dynamics.O_FY]
    assert pull == pytest.approx(f_s, rel=0.02)  # break-away at the static force
    # Predicted break-away separation from the van der Waals law and n_y there.
    n_y = out[k, dynamics.O_FY] / out[k, dynamics.O_F]
    r_tp = p.tip.radius * p.particle.radius / (p.tip.radius + p.particle.radius)
    h_star = math.sqrt(p.interaction.hamaker_tp * r_tp * n_y / (6.0 * f_s))
    assert out[k, dynamics.O_H] == pytest.approx(h_star, rel=0.02)
    assert 1.0e-9 < h_star < 1.1e-9 and h_star > 2.5 * a0
    # The snap: towards the tip (-y), at up to ~0.5 m/s, closing the gap within 20 ns.
    contact = np.argmax(out[:, dynamics.O_H] < a0)
    assert 0.0 < t[contact] - t[k] < 20e-9
    window = (t > t[k]) & (t < t[k] + 100e-9)
    assert np.min(x[window, dynamics.YP_DOT]) < -0.1
    assert np.min(x[window, dynamics.YP]) < -1e-9


def test_separation_stays_in_the_contact_region_once_the_snap_has_settled(run):
    config, rec, t, x, out = run
    a0 = config.plant.interaction.interatomic_distance
    h = out[:, dynamics.O_H]
    contact = np.argmax(h < a0)
    # The impact rebounds once (the particle overshoots into the tip, then separates for
    # about a nanosecond by less than 0.1 nm); after that the tip never leaves contact.
    above = np.flatnonzero(h[contact:] >= a0) + contact
    assert len(above) == 0 or (t[above[-1]] - t[contact] < 20e-9
                               and np.max(h[above]) < a0 + 0.1e-9)
    settled = t > t[contact] + 50e-9
    assert np.all(h[settled] < a0)
    # And deep in it: repulsive the whole time, the tip keeps pushing.
    assert np.all(out[settled & (t > 21e-6), dynamics.O_F] > 0.0)


def test_pushing_is_stick_slip_at_the_stage_velocity(run):
    config, rec, t, x, out = run
    push = t >= 21e-6
    v = x[push, dynamics.YP_DOT]
    tp, yp = t[push], x[push, dynamics.YP]
    sliding = v > 10.0 * V_STAGE
    starts = np.flatnonzero(sliding[1:] & ~sliding[:-1])
    # ~30 slips per nm pushed, 39 us at 50 um/s: about 2 nm.
    assert len(starts) >= 30
    dt, dy = np.diff(tp), np.diff(yp)
    during = sliding[1:] | sliding[:-1]
    assert dt[during].sum() < 0.02 * dt.sum()  # slipping < 2 % of the time,
    assert dy[during].sum() > 0.9 * dy.sum()   # yet > 90 % of the distance
    # Mean velocity over 30 us of pushing, tick to tick (no sub-step cherry-picking).
    state = np.asarray(rec.state)
    mean_v = (state[60, dynamics.YP] - state[30, dynamics.YP]) / 30e-6
    assert mean_v == pytest.approx(V_STAGE, rel=0.05)
    # The same from a least-squares line through the staircase, 25-60 us.
    grid = np.linspace(25e-6, 60e-6, 3501)
    slope = np.polyfit(grid, np.interp(grid, t, x[:, dynamics.YP]), 1)[0]
    assert slope == pytest.approx(V_STAGE, rel=0.05)


def test_height_hold_keeps_the_apex_near_the_set_height(run):
    config, rec, t, x, out = run
    error = out[:, dynamics.O_ZA] - config.plant.geometry.set_height
    # Within 0.1 nm throughout, the contact transient included (PID, 1 us ZOH).
    assert np.max(np.abs(error)) < 0.1e-9

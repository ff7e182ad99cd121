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
Issue 11's acceptance runs: pushes far past the old integrator's ~0.71 ms limit complete.

Embedded runs (``run_embedded``, PID height hold, every integrator step kept):

- 20 us approach, then 1 ms at 50 um/s (about 1500 slips);
- 0.5 um/s (the paper's particle speed) for 5.5 ms, across the snap-in at about 2 ms.

In the pushing window (from the first slip that ends once the snap-in has settled to the
last slip), measured between slip ends so the window holds whole stick-slip cycles:

- the particle's mean velocity equals the stage's within 5 %;
- the slip density matches the stick-slip estimate of a spring-block: while the particle
  sticks the friction force rises to F_s; a slip lasts nanoseconds, far shorter than the
  torsion mode (6 us), so the tip stands still and only the contact spring unloads, by
  2 (F_s - F_c) (the slip overshoots F_c as far as it started above it). Slip length
  2 (F_s - F_c) / k_y with k_y = |dF/dh| n_y^2 the contact stiffness along the push (the
  DMT slope, Eq. 13, at the window's mean separation and direction; the rotation of n
  adds F / |d|, 0.004 N/m against k_y ~ 24 N/m). About 30 slips per nm at Table 1 values
  (docs/MODEL.md).
"""
import copy

import numpy as np
import pytest

from afm_ros.config import default_config_path, from_parameters, read_parameters_file
from afm_ros.embedded import run_embedded
from afm_ros.model import dynamics
from afm_ros.model.contact import dmt_force_dh
from afm_ros.model.derived import derive


def _run(durations, velocity):
    raw = copy.deepcopy(read_parameters_file(default_config_path()))
    raw['scenario']['segment_durations'] = list(durations)
    raw['scenario']['segment_velocities'] = [velocity] * len(durations)
    raw['workcell']['substeps'] = 'all'
    config = from_parameters(raw)
    pid = config.create_controller('pid')
    return config, run_embedded(config, controller=pid)


def _pushing_window(config, rec, velocity, settle):
    """Slip ends after the snap-in has settled; (t, y_p) at them and the outputs there."""
    t = np.concatenate([np.asarray(a) for a in rec.substep_t])
    x = np.concatenate([np.asarray(a) for a in rec.substep_x])
    assert np.all(np.diff(t) > 0.0)
    fast = x[:, dynamics.YP_DOT] > 100.0 * velocity
    starts = np.flatnonzero(fast[1:] & ~fast[:-1]) + 1
    ends = np.flatnonzero(~fast[1:] & fast[:-1]) + 1
    assert len(starts) > 0, 'no slip at all'
    ends = ends[t[ends] > t[starts[0]] + settle]
    tick_t = np.asarray(rec.t)
    inside = (tick_t > t[ends[0]]) & (tick_t < t[ends[-1]])
    return t[ends], x[ends, dynamics.YP], np.asarray(rec.outputs)[inside]


def _estimated_slips_per_metre(config, outputs):
    p = config.plant
    d = derive(p)
    it, fr = p.interaction, p.friction
    h = outputs[:, dynamics.O_H].mean()
    n_y = np.mean(outputs[:, dynamics.O_FY] / outputs[:, dynamics.O_F])
    assert h < it.interatomic_distance  # in contact: the Hertz branch of Eq. 13
    k_y = abs(dmt_force_dh(h, it.hamaker_tp, d.r_tp, d.e_tp, it.interatomic_distance)) \
        * n_y ** 2
    return k_y / (2.0 * (fr.static_force - fr.coulomb_force))


def _check_stick_slip(config, rec, velocity, settle, min_slips):
    t_end, y_end, outputs = _pushing_window(config, rec, velocity, settle)
    assert len(t_end) >= min_slips
    pushed = y_end[-1] - y_end[0]
    mean_velocity = pushed / (t_end[-1] - t_end[0])
    assert mean_velocity == pytest.approx(velocity, rel=0.05)
    density = (len(t_end) - 1) / pushed
    estimate = _estimated_slips_per_metre(config, outputs)
    assert 25e9 < estimate < 35e9  # ~30 per nm at Table 1 values
    assert density == pytest.approx(estimate, rel=0.1)
    return density


@pytest.mark.slow
def test_a_1_ms_push_at_50_um_s_completes_in_stick_slip_at_the_stage_velocity():
    velocity = 5e-5
    config, rec = _run([20e-6, 1000e-6], velocity)
    assert np.asarray(rec.t)[-1] == pytest.approx(1.02e-3, rel=1e-12)
    assert np.all(np.isfinite(np.asarray(rec.state)))
    # 1 ms at 50 um/s pushes ~50 nm: ~1500 slips.
    _check_stick_slip(config, rec, velocity, settle=10e-6, min_slips=1200)


@pytest.mark.slow
def test_the_paper_s_0p5_um_s_completes_across_the_snap_in():
    velocity = 5e-7
    config, rec = _run([1900e-6, 3600e-6], velocity)
    sep_min = np.asarray(rec.extremes)[:, 0]
    a0 = config.plant.interaction.interatomic_distance
    tick_t = np.asarray(rec.t)
    snap = tick_t[np.argmax(sep_min < a0)]
    assert 1.5e-3 < snap < 2.5e-3  # ~1 nm of approach at 0.5 um/s
    assert np.all(sep_min[tick_t[:-1] > snap + 1e-4] < a0)  # contact held after it
    # ~3.5 ms of pushing at 0.5 um/s: ~1.7 nm, ~50 slips.
    _check_stick_slip(config, rec, velocity, settle=200e-6, min_slips=40)

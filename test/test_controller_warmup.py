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

"""control.warmup: a throwaway controller runs the first tick; the one that runs is untouched."""
import numpy as np

from afm_ros.config import load_config
from afm_ros.control import warmup
from afm_ros.control.registry import available
from afm_ros.control.warmup import warm_up
from afm_ros.model.plant import Plant


class _Recording:
    """Records the observations it is given."""

    def __init__(self):
        self.seen = []

    def update(self, obs):
        self.seen.append(obs)
        return 0.0


def test_warm_up_runs_one_tick_of_a_throwaway_controller():
    config = load_config()
    made = []

    def make():
        made.append(_Recording())
        return made[-1]

    warm_up(make, config.plant, 7.5e-8)
    assert len(made) == 1 and len(made[0].seen) == 1
    obs = made[0].seen[0]
    plant = Plant(config.plant)
    assert obs.t == 0.0 and obs.set_height == 7.5e-8 and obs.stage_velocity == 0.0
    np.testing.assert_array_equal(obs.state, plant.state)
    assert obs.stage_position == plant.stage_position


def test_the_setup_step_warms_every_registered_controller(capsys, monkeypatch):
    warmed = []
    real = warmup.warm_up

    def spy(make, params, set_height):
        controller = make()
        warmed.append(controller.name)
        if controller.name == 'pid':
            raise RuntimeError('a plug-in that fails')
        real(make, params, set_height)
    monkeypatch.setattr(warmup, 'warm_up', spy)
    warmup.main()
    out = capsys.readouterr().out
    assert warmed == available()
    assert "warning: controller 'pid' failed its warm-up tick: a plug-in that fails" in out
    ready = out.splitlines()[-1]
    assert ready.startswith('warmup: compiled kernels of the plant and of ')
    assert ready.split(' and of ')[1].split(' ready in ')[0].split(', ') == [
        n for n in available() if n != 'pid']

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
Warm a controller's compiled kernels up before the first tick, as the plant does its own.

Some controllers call numba kernels (the successive linearization's Jacobian, the
redesign's solves) that compile, or load from the cache, at their first call. In a
workcell that first call is the answer to tick 0, which the plant waits for: measured with
``discrete_smc`` on the default configuration (2 cores), 28 s with an empty cache and 48 ms
with a filled one at load ~4, 19.7 s and 74 ms at load ~1.3, against 50-100 us for a later
tick.
"""
from __future__ import annotations

from typing import Callable

from afm_ros.control.base import Controller, observe
from afm_ros.model.params import PlantParams
from afm_ros.model.plant import Plant
from afm_ros.model.plant import warm_up as warm_up_plant


def warm_up(make: Callable[[], Controller], params: PlantParams, set_height: float) -> None:
    """
    Run a throwaway controller ``make()`` through one tick of the plant's initial state.

    The kernels are module-level dispatchers, so the controller that then runs is warm as
    well; it is never called here, so its state stays that of a new controller, whatever
    its ``reset()`` does. ``set_height`` [m]: the first tick's set height.
    """
    warm_up_plant(params)
    spare = make()
    plant = Plant(params)
    spare.update(observe(0.0, plant.state.copy(), plant.stage_position, 0.0, set_height))

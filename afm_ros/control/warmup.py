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
tick. Since its tick and redesign are kernels of their own, :func:`warm_up` (plant
included) took 62.9 s empty and 0.7 s filled, against 43.3 s and 0.55 s for the tree
before them (8c3c4b6) in the same minutes (:func:`main` in a fresh clone's setup: 46-72 s
over eight clones on two machines, the most under load):
:func:`main` (``scripts/setup.sh``) fills the cache before any node starts.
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


def main() -> None:
    """
    Compile (or load) the plant's kernels and every registered controller's, and say so.

    ``python -m afm_ros.control.warmup``: ``scripts/setup.sh`` runs it, so that the
    first workcell, whose plant and controller would otherwise compile the same kernels at
    once while the plant's startup timeout runs, starts from a filled cache.
    """
    import functools
    import time

    from afm_ros.config import load_config
    from afm_ros.control.registry import available

    begin = time.perf_counter()
    config = load_config()
    model = config.controller_model or config.plant
    ready = []
    for name in available():
        try:
            warm_up(functools.partial(config.create_controller, name), model,
                    config.scenario.segment_set_heights[0])
        except Exception as exc:   # a plug-in's own failure: its node will report it
            print(f'warmup: warning: controller {name!r} failed its warm-up tick: {exc}')
        else:
            ready.append(name)
    print(f'warmup: compiled kernels of the plant and of {", ".join(ready)} ready in '
          f'{time.perf_counter() - begin:.1f} s')


if __name__ == '__main__':
    main()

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
Embedded mode: the workcell's pure cores in one process, without DDS.

The same plant, trajectory and controller objects the nodes wrap, stepped in the same
lockstep order, so an embedded run is the reference the multi-process run must equal
(test/test_workcell.py). Also the engine of batch studies and the comparison command.
The history is a :class:`RunRecord` in flat memory (:mod:`afm_ros.runrecord`); with
``spool_dir`` its blocks go to disk as they fill, so a run of 1e6 periods keeps a few
blocks in memory.
"""
from __future__ import annotations

from pathlib import Path
import time

from afm_ros.config import WorkcellConfig
from afm_ros.control.base import Controller, Observation, observe
from afm_ros.model.plant import Plant
from afm_ros.runrecord import BLOCK, EXTREME_KEYS, RunRecord

__all__ = ['EXTREME_KEYS', 'observation', 'run_embedded', 'RunRecord']


def observation(t: float, plant: Plant, set_height: float, last_velocity: float
                ) -> Observation:
    """Return what the controller sees at t_k (the same fields the ROS messages carry)."""
    return observe(t, plant.state.copy(), plant.stage_position, last_velocity, set_height)


def run_embedded(config: WorkcellConfig, controller: Controller | None = None,
                 n_ticks: int | None = None, spool_dir: str | Path | None = None,
                 block: int = BLOCK) -> RunRecord:
    """
    Run the scenario of ``config`` in-process and return its history.

    Periods keep their integrator steps as ``config.workcell.keeps_substeps`` says (the
    plant node asks the same); ``spool_dir``: write the record's blocks (``block`` rows)
    there, so memory stays flat in run length. A ``controller`` passed in is reset first
    (``Controller.reset``), so a reused one runs as a new one would.
    """
    sc = config.scenario
    policy = config.workcell
    plant = Plant(config.plant)
    if controller is None:
        controller = config.create_controller()
    else:
        controller.reset()  # a run starts from the controller's initial state, as a node's
    n_ticks = sc.n_ticks if n_ticks is None else n_ticks
    rec = RunRecord(spool_dir, block)
    parts = getattr(controller, 'diagnostics_parts', None)
    period = sc.control_period
    start = time.perf_counter()
    last_velocity = 0.0
    # The tick's state and outputs: the last period's result (its state a copy the plant
    # does not hold, so the controller may keep it; its outputs computed once, there).
    state, outputs = plant.state.copy(), plant.outputs()
    for k in range(n_ticks + 1):
        t_k = sc.tick_time_ns(k) * 1e-9  # exactly what the nodes see in a stamp
        velocity, height, _ = sc.command(k)
        stage_position = plant.stage_position
        rec.add_tick(t_k, state, stage_position, outputs, height)
        if k == n_ticks:
            rec.end()
            break
        u = controller.update(observe(t_k, state, stage_position, last_velocity, height))
        keep = policy.keeps_substeps(k, sc)
        result = plant.advance(period, u, velocity, keep_log=keep)
        view = None if parts is None else parts()
        rec.add_period(u, velocity, controller.diagnostics() if view is None else view[0],
                       result.extremes, result.log_t[1:] if keep else None,
                       result.log_x[1:] if keep else None,
                       diagnostics_tail=None if view is None else view[1:])
        state, outputs = result.state, result.outputs
        last_velocity = velocity
    rec.wall_time = time.perf_counter() - start
    return rec

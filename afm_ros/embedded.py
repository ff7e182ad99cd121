"""
Embedded mode: the workcell's pure cores in one process, without DDS.

The same plant, trajectory and controller objects the nodes wrap, stepped in the same
lockstep order, so an embedded run is the reference the multi-process run must equal
(test/test_workcell.py). Also the engine of batch studies and the comparison command.
"""
from __future__ import annotations

from dataclasses import dataclass, field
import time

import numpy as np

from afm_ros.config import WorkcellConfig
from afm_ros.control.base import Controller, Observation
from afm_ros.control.registry import create
from afm_ros.model.plant import Plant


@dataclass
class RunRecord:
    """
    Per-tick history of a run (tick k at t_k = k T; arrays of length n_ticks + 1).

    ``force[k]`` and ``stage_velocity[k]`` are held over [t_k, t_k+1) (last entry: nan);
    ``outputs[k]`` are the interaction outputs at t_k; ``substeps`` the integrator's step
    times and states (sub-period detail).
    """

    t: list = field(default_factory=list)
    state: list = field(default_factory=list)
    stage_position: list = field(default_factory=list)
    outputs: list = field(default_factory=list)
    set_height: list = field(default_factory=list)
    force: list = field(default_factory=list)
    stage_velocity: list = field(default_factory=list)
    diagnostics: list = field(default_factory=list)
    substep_t: list = field(default_factory=list)
    substep_x: list = field(default_factory=list)
    wall_time: float = 0.0

    def arrays(self) -> dict[str, np.ndarray]:
        """Return the history as numpy arrays."""
        return {name: np.asarray(getattr(self, name)) for name in
                ('t', 'state', 'stage_position', 'outputs', 'set_height', 'force',
                 'stage_velocity')}


def observation(t: float, plant: Plant, set_height: float, last_velocity: float
                ) -> Observation:
    """Return what the controller sees at t_k (the same fields the ROS messages carry)."""
    return Observation(t=t, state=plant.state.copy(), stage_position=plant.stage_position,
                       stage_velocity=last_velocity, set_height=set_height)


def run_embedded(config: WorkcellConfig, controller: Controller | None = None,
                 n_ticks: int | None = None) -> RunRecord:
    """Run the scenario of ``config`` in-process and return its history."""
    sc = config.scenario
    plant = Plant(config.plant)
    if controller is None:
        controller = create(config.controller, config.raw['plant'], sc.control_period)
    n_ticks = sc.n_ticks if n_ticks is None else n_ticks
    rec = RunRecord()
    start = time.perf_counter()
    last_velocity = 0.0
    for k in range(n_ticks + 1):
        t_k = sc.tick_time_ns(k) * 1e-9  # exactly what the nodes see in a stamp
        velocity, height, _ = sc.command(k)
        rec.t.append(t_k)
        rec.state.append(plant.state.copy())
        rec.stage_position.append(plant.stage_position)
        rec.outputs.append(plant.outputs())
        rec.set_height.append(height)
        if k == n_ticks:
            rec.force.append(np.nan)
            rec.stage_velocity.append(np.nan)
            break
        u = controller.update(observation(t_k, plant, height, last_velocity))
        rec.force.append(u)
        rec.stage_velocity.append(velocity)
        rec.diagnostics.append(controller.diagnostics())
        result = plant.advance(sc.control_period, u, velocity)
        rec.substep_t.append(result.log_t[1:])
        rec.substep_x.append(result.log_x[1:])
        last_velocity = velocity
    rec.wall_time = time.perf_counter() - start
    return rec

"""
Summary metrics of a run: tracking, effort, chattering, manipulation outcome (pure).

:func:`summary_metrics` takes a :class:`afm_ros.embedded.RunRecord` (per-tick history plus
the integrator's sub-period steps) and the :class:`afm_ros.config.WorkcellConfig` it ran.
Contact and its loss are judged on every integrator step, not only at ticks: a slip lasts
nanoseconds, a control period a microsecond.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from afm_ros.model import dynamics
from afm_ros.model.derived import derive

#: The mean velocity ratio is measured from this long after first contact to the end [s]
#: (skips the snap-in transient).
VELOCITY_SETTLE = 5e-6

#: Keys of :func:`summary_metrics`, with units, in table order.
METRICS = (
    ('height_error_rms', 'm'), ('height_error_max', 'm'), ('height_undershoot_max', 'm'),
    ('force_peak', 'N'), ('force_rms', 'N'), ('chattering_per_ms', '1/ms'),
    ('particle_travel', 'm'), ('mean_velocity_ratio', '1'), ('contact_time', 's'),
    ('lost_contact', ''), ('jumped_over', ''), ('success', ''),
)


def chattering(force: np.ndarray, period: float) -> float:
    """Sign changes of du/dt per millisecond of the command sequence ``force``."""
    du = np.diff(np.asarray(force, dtype=float))
    signs = np.sign(du[du != 0.0])
    changes = int(np.count_nonzero(signs[1:] != signs[:-1]))
    duration = len(force) * period
    return changes / (duration * 1e3) if duration > 0 else 0.0


def _timeline(record: Any, packed: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Return (t, x, outputs) at every tick and every integrator step in between."""
    times, states, outs = [], [], []
    for k in range(len(record.t)):
        times.append(record.t[k])
        states.append(np.asarray(record.state[k]))
        outs.append(np.asarray(record.outputs[k]))
        if k >= len(record.substep_t):
            continue
        yc0, vel, t0 = record.stage_position[k], record.stage_velocity[k], record.t[k]
        # The last step of a period ends on the next tick, recorded there.
        for t, x in zip(record.substep_t[k][:-1], record.substep_x[k][:-1]):
            times.append(t)
            states.append(np.asarray(x))
            outs.append(dynamics.interaction(np.asarray(x), yc0 + vel * (t - t0), packed))
    return np.asarray(times), np.asarray(states), np.asarray(outs)


def _first_sustained(t: np.ndarray, flag: np.ndarray, duration: float) -> int | None:
    """Return the index where ``flag`` first holds for at least ``duration``, else None."""
    start = None
    for i, on in enumerate(flag):
        if not on:
            start = None
            continue
        if start is None:
            start = i
        if t[i] - t[start] >= duration:
            return start
    return None


def summary_metrics(record: Any, config: Any) -> dict[str, float | bool]:
    """
    Return the metrics of :data:`METRICS` for one run.

    Height error e = z_a - h_ref at the ticks; undershoot = max(-e, 0); force over the
    commands; particle travel y_p(end) - y_p(0); mean velocity ratio = mean particle
    velocity / mean stage velocity from :data:`VELOCITY_SETTLE` after first contact to
    the end (nan without contact). Contact: separation h < a0; first contact
    (``contact_time``) is the start of the first contact that lasts a control period (the
    particle bounces off the tip for a few ns at snap-in, for every controller: making
    contact, not losing it). ``lost_contact``: h >= a0 at some integrator step after
    that; ``jumped_over``: the apex centre passes the particle centre laterally;
    ``success``: contact made, never lost, no jump.
    """
    arr = record.arrays()
    if len(arr['t']) < 2:
        raise ValueError(f'the run has {len(arr["t"])} complete ticks (at least 2 needed): '
                         f'no period was recorded, nothing to summarize')
    a0 = config.plant.interaction.interatomic_distance
    derived = derive(config.plant)
    packed = dynamics.pack(config.plant, derived)
    out = arr['outputs']
    err = out[:, dynamics.O_ZA] - arr['set_height']
    force = arr['force'][:-1]
    t_all, x_all, out_all = _timeline(record, packed)
    in_contact = out_all[:, dynamics.O_H] < a0
    first = _first_sustained(t_all, in_contact, config.scenario.control_period)
    contact = first is not None
    contact_time = float(t_all[first]) if contact else math.nan
    lost = bool(contact and np.any(~in_contact[first:]))
    # Apex centre beyond the particle centre (y): the tip went over the particle.
    lateral_gap = derived.d_set + x_all[:, dynamics.YP] - out_all[:, dynamics.O_YA]
    jumped = bool(np.any(lateral_gap <= 0.0))
    t = arr['t']
    yp = arr['state'][:, dynamics.YP]
    ratio = math.nan
    if contact:
        start = int(np.searchsorted(t, contact_time + VELOCITY_SETTLE))
        if start < len(t) - 1:
            stage = arr['stage_position']
            travel_stage = stage[-1] - stage[start]
            if travel_stage != 0.0:
                ratio = float((yp[-1] - yp[start]) / travel_stage)
    return {
        'height_error_rms': float(np.sqrt(np.mean(err ** 2))),
        'height_error_max': float(np.max(np.abs(err))),
        'height_undershoot_max': float(max(0.0, -err.min())),
        'force_peak': float(np.max(np.abs(force))) if len(force) else 0.0,
        'force_rms': float(np.sqrt(np.mean(force ** 2))) if len(force) else 0.0,
        'chattering_per_ms': chattering(force, config.scenario.control_period),
        'particle_travel': float(yp[-1] - yp[0]),
        'mean_velocity_ratio': ratio,
        'contact_time': contact_time,
        'lost_contact': lost,
        'jumped_over': jumped,
        'success': bool(contact and not lost and not jumped),
    }

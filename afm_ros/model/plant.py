"""
The plant: owns the state and advances it one control period at a time (pure Python).

:class:`Plant` is what the plant node wraps and what embedded runs and tests drive.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from afm_ros.model import dynamics, radau
from afm_ros.model.derived import derive, DerivedConstants
from afm_ros.model.params import PlantParams

#: Typical magnitudes of the states (Jacobian steps; absolute tolerances scale with them).
STATE_SCALE = np.array([1e-5, 1e-9, 1e-9, 10.0, 1e-4, 1e-14, 1e-4])


class IntegrationError(RuntimeError):
    """The integrator could not advance; the message names the time and the state."""


@dataclass(frozen=True)
class PeriodResult:
    """
    What one control period produced.

    ``state`` is x at the period's end (order of :data:`dynamics.STATE_NAMES`);
    ``outputs`` the interaction outputs there (:data:`dynamics.OUTPUT_NAMES`);
    ``log_t``/``log_x`` every accepted integrator step of the period (sub-period detail:
    slips last nanoseconds); ``extremes`` min/max of separation, max particle speed and
    max normal force over those steps.
    """

    t: float
    state: np.ndarray
    stage_position: float
    outputs: np.ndarray
    log_t: np.ndarray
    log_x: np.ndarray
    n_steps: int
    n_rejected: int
    n_rhs: int
    extremes: dict


class Plant:
    """
    Stiff integration of the corrected paper model under zero-order-hold inputs.

    Parameters
    ----------
    params : the validated plant parameters (:class:`PlantParams`).
    t0 : start time [s]. The initial state is the rest state x = 0 with the stage at 0:
        the apex at (0, h_set), the particle at rest at distance D_set (item 3).

    """

    def __init__(self, params: PlantParams, t0: float = 0.0) -> None:
        self.params = params
        self.derived: DerivedConstants = derive(params)
        self.packed = dynamics.pack(params, self.derived)
        it = params.integrator
        self.rtol = it.rtol
        # Absolute tolerances: lengths get the configured tolerance; the other states the
        # same fraction of their typical magnitude.
        self.atol = STATE_SCALE * (it.length_tolerance / STATE_SCALE[dynamics.YP])
        self.max_steps = it.max_steps
        self._log = np.empty((self.max_steps + 1, radau.LOG_COLUMNS))
        self.t = t0
        self.state = np.zeros(dynamics.N_STATES)
        self.stage_position = 0.0
        #: Stage velocity of the last period; None until the first: the stage is taken to
        #: be moving at the first commanded velocity already (a steady approach).
        self.stage_velocity: float | None = None
        self._h = 1e-9

    def outputs(self) -> np.ndarray:
        """Interaction outputs at the current state (:data:`dynamics.OUTPUT_NAMES`)."""
        return dynamics.interaction(self.state, self.stage_position, self.packed)

    def advance(self, duration: float, force: float, stage_velocity: float) -> PeriodResult:
        """
        Integrate over [t, t + duration] with ``force`` [N] and ``stage_velocity`` [m/s].

        Raises
        ------
        IntegrationError
            If a step fails; the message gives the time and state reached.
        ValueError
            For a non-finite input or a non-positive duration.

        """
        for name, value in (('force', force), ('stage_velocity', stage_velocity),
                            ('duration', duration)):
            if not np.isfinite(value):
                raise ValueError(f'plant input {name} is not finite: {value!r}')
        if duration <= 0.0:
            raise ValueError(f'duration must be > 0, got {duration!r} s')
        t1 = self.t + duration
        if self.stage_velocity is not None and stage_velocity != self.stage_velocity:
            self.state = dynamics.stage_velocity_step(
                self.state, self.packed, stage_velocity - self.stage_velocity)
        status, t, x, h, n_acc, n_rej, n_rhs = radau.integrate_period(
            self.t, t1, self.state, self._h, self.packed, float(force),
            float(stage_velocity), self.stage_position, self.rtol, self.atol, STATE_SCALE,
            self.max_steps, self._log)
        if status != radau.OK:
            reason = {radau.TOO_MANY_STEPS: f'more than {self.max_steps} steps',
                      radau.STEP_TOO_SMALL: f'step size collapsed to {h:.3e} s',
                      radau.NOT_FINITE: 'non-finite state'}[status]
            state = ', '.join(f'{n}={v:.6e}' for n, v in zip(dynamics.STATE_NAMES, x))
            raise IntegrationError(
                f'integration failed at t={t:.9e} s in [{self.t:.9e}, {t1:.9e}] s '
                f'({reason}); state: {state}')
        log = self._log[:n_acc + 1]
        yc0 = self.stage_position
        self.t = t1
        self.state = x
        self.stage_position = yc0 + stage_velocity * duration
        self.stage_velocity = float(stage_velocity)
        self._h = h
        log_t = log[:, 0].copy()
        log_x = log[:, 1:].copy()
        return PeriodResult(
            t=t1, state=x.copy(), stage_position=self.stage_position,
            outputs=self.outputs(), log_t=log_t, log_x=log_x, n_steps=n_acc,
            n_rejected=n_rej, n_rhs=n_rhs,
            extremes=self._extremes(log, yc0, stage_velocity))

    def _extremes(self, log: np.ndarray, yc0: float, vel: float) -> dict:
        # Compiled: this runs over every integrator step of every period (a hot path).
        hf = dynamics.separation_and_force(log, yc0, vel, self.packed)
        return {'separation_min': float(hf[:, 0].min()),
                'separation_max': float(hf[:, 0].max()),
                'particle_velocity_max': float(np.abs(log[:, 1 + dynamics.YP_DOT]).max()),
                'normal_force_max': float(hf[:, 1].max())}


def warm_up(params: PlantParams) -> None:
    """
    Load (or compile) every numba kernel once, so the first control period is not slow.

    Nodes call this before they report ready: the lockstep run then measures physics, not
    loading the compiled cache.
    """
    plant = Plant(params)
    plant.advance(1e-9, 0.0, 0.0)
    # The kernels controllers call from Python have dispatchers of their own.
    x, p = plant.state, plant.packed
    dynamics.rhs(0.0, x, p, 0.0, 0.0, 0.0, 0.0)
    dynamics.jacobian(0.0, x, p, 0.0, 0.0, 0.0, 0.0, STATE_SCALE)
    dynamics.interaction(x, 0.0, p)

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
The plant: owns the state and advances it one control period at a time (pure Python).

:class:`Plant` is what the plant node wraps and what embedded runs and tests drive.
"""
from __future__ import annotations

from dataclasses import dataclass
import math

import numpy as np

from afm_ros.model import dynamics, radau
from afm_ros.model.derived import derive, DerivedConstants
from afm_ros.model.jacobian import jacobian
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
    slips last nanoseconds; 0 rows when ``advance(keep_log=False)``); ``extremes``
    min/max of separation, max particle speed and max normal force over those steps
    (always every step); ``n_rhs`` the integrator's right-hand sides (Newton and error
    estimate; Jacobians are counted in :attr:`Plant.n_jacobians`).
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
    extremes: dict[str, float]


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
        #: The integrator's state from one period to the next (J, LU factors, last step,
        #: controller memory, collocation values): a new period is not a cold start.
        self._work = radau.new_workspace(1e-9)
        self._t = float(t0)
        self._state = np.zeros(dynamics.N_STATES)
        self._stage_position = 0.0
        #: Stage velocity of the last period; None until the first: the stage is taken to
        #: be moving at the first commanded velocity already (a steady approach).
        self.stage_velocity: float | None = None
        #: Totals since construction: Jacobians and pairs of LU factorizations.
        self.n_jacobians = 0
        self.n_factorizations = 0

    # Setting t, the state or the stage position from outside (a replay, a test) is a
    # jump the carried Jacobian and Newton start know nothing of: cold start.
    @property
    def t(self) -> float:
        """Return the current time [s]."""
        return self._t

    @t.setter
    def t(self, value: float) -> None:
        if value != self._t:
            radau.invalidate(self._work)
        self._t = float(value)

    @property
    def state(self) -> np.ndarray:
        """Return the current state, shape (7,) (order of :data:`dynamics.STATE_NAMES`)."""
        return self._state

    @state.setter
    def state(self, value: np.ndarray) -> None:
        value = np.asarray(value, dtype=float)
        if not np.array_equal(value, self._state):
            radau.invalidate(self._work)
        self._state = value

    @property
    def stage_position(self) -> float:
        """Stage position y_c [m]."""
        return self._stage_position

    @stage_position.setter
    def stage_position(self, value: float) -> None:
        if value != self._stage_position:
            radau.invalidate(self._work)
        self._stage_position = float(value)

    def restart(self, t: float, state: np.ndarray, stage_position: float) -> None:
        """
        Put the plant at time ``t`` [s], ``state`` (7,) and stage position [m] in one jump.

        What setting the three properties does (a cold start of the integrator if any of
        them changes), for a replay that restarts every period from recorded ticks.
        """
        self.t = t
        self.state = state
        self.stage_position = stage_position

    def outputs(self) -> np.ndarray:
        """Interaction outputs at the current state (:data:`dynamics.OUTPUT_NAMES`)."""
        return dynamics.interaction(self._state, self._stage_position, self.packed)

    def advance(self, duration: float, force: float, stage_velocity: float,
                keep_log: bool = True) -> PeriodResult:
        """
        Integrate over [t, t + duration] with ``force`` [N] and ``stage_velocity`` [m/s].

        With ``keep_log`` False, ``log_t``/``log_x`` are empty (0 rows) and the step log is
        not copied; the extremes still cover every step.

        Raises
        ------
        IntegrationError
            If a step fails; the message gives the time and state reached.
        ValueError
            For a non-finite input or a non-positive duration.

        """
        force, stage_velocity, duration = float(force), float(stage_velocity), \
            float(duration)
        isfinite = math.isfinite
        if not (isfinite(force) and isfinite(stage_velocity) and isfinite(duration)):
            raise ValueError(f'plant input is not finite: force={force!r}, '
                             f'stage_velocity={stage_velocity!r}, duration={duration!r}')
        if duration <= 0.0:
            raise ValueError(f'duration must be > 0, got {duration!r} s')
        t0, yc0 = self._t, self._stage_position
        t1 = t0 + duration
        x0 = self._state
        if self.stage_velocity is not None and stage_velocity != self.stage_velocity:
            x0 = dynamics.stage_velocity_step(x0, self.packed,
                                              stage_velocity - self.stage_velocity)
            radau.invalidate(self._work)  # a state jump
        log = self._log
        status, t, x, n_acc, n_rej, n_rhs, n_jac, n_lu = radau.integrate_period(
            t0, duration, x0, self.packed, force, stage_velocity, yc0, self.rtol, self.atol,
            STATE_SCALE, self.max_steps, log, *self._work)
        self.n_jacobians += n_jac
        self.n_factorizations += n_lu
        if status != radau.OK:
            self._fail(status, t, x, t0, t1)
        # x is the kernel's own new array: the plant keeps it, the result gets a copy.
        self._t = t1
        self._state = x
        yc1 = self._stage_position = yc0 + stage_velocity * duration
        self.stage_velocity = stage_velocity
        if keep_log:
            log_t = log[:n_acc + 1, 0].copy()
            log_x = log[:n_acc + 1, 1:].copy()
        else:
            log_t, log_x = _EMPTY_T, _EMPTY_X
        s_min, s_max, v_max, f_max = radau.log_extremes(log, n_acc + 1, yc0, stage_velocity,
                                                        self.packed).tolist()
        # The frozen dataclass's __init__ sets each field through object.__setattr__
        # (~1.2 us for these ten); filling the instance's __dict__ makes the same object
        # in ~0.2 us (PeriodResult has no __post_init__ and no slots: checked below).
        result = _new(PeriodResult)
        result.__dict__.update(
            t=t1, state=x.copy(), stage_position=yc1,
            outputs=dynamics.interaction(x, yc1, self.packed), log_t=log_t, log_x=log_x,
            n_steps=n_acc, n_rejected=n_rej, n_rhs=n_rhs,
            extremes={'separation_min': s_min, 'separation_max': s_max,
                      'particle_velocity_max': v_max, 'normal_force_max': f_max})
        return result

    def _fail(self, status: int, t: float, x: np.ndarray, t0: float, t1: float) -> None:
        """Raise the :class:`IntegrationError` of a failed period (cold start next)."""
        radau.invalidate(self._work)
        reason = {radau.TOO_MANY_STEPS: f'more than {self.max_steps} steps',
                  radau.STEP_TOO_SMALL: f'step size collapsed to '
                                        f'{self._work[0][radau.W_H]:.3e} s',
                  radau.NOT_FINITE: 'non-finite state'}[status]
        state = ', '.join(f'{n}={v:.6e}' for n, v in zip(dynamics.STATE_NAMES, x))
        raise IntegrationError(
            f'integration failed at t={t:.9e} s in [{t0:.9e}, {t1:.9e}] s '
            f'({reason}); state: {state}')


_new = object.__new__
if hasattr(PeriodResult, '__post_init__') or hasattr(PeriodResult, '__slots__'):
    raise TypeError('Plant.advance fills PeriodResult.__dict__: it must have no '
                    '__post_init__ and no slots')


# Read-only: one pair shared by every period run without a log.
_EMPTY_T = np.empty(0)
_EMPTY_X = np.empty((0, dynamics.N_STATES))
_EMPTY_T.flags.writeable = False
_EMPTY_X.flags.writeable = False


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
    jacobian(0.0, x, p, 0.0, 0.0, 0.0, 0.0, STATE_SCALE)
    dynamics.interaction(x, 0.0, p)

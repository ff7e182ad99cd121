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
The controller plug-in interface (pure Python, no ROS).

A controller maps an :class:`Observation` at tick t_k to the vertical control force u_k
[N], held over [t_k, t_k+1) by the plant. Subclasses implement :meth:`Controller._compute`;
the public :meth:`Controller.update` owns what every controller needs: a finite input,
monotonic ticks, a finite output, saturation at ``saturation`` [N], timing and counters.
:meth:`Controller.reset` starts a new run: a reset controller equals a new one (the nodes
call it when a run starts; ``test/test_controller_lifecycle.py`` checks every registered
controller, bit for bit).
"""
from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass
import math
import time
from typing import ClassVar, TYPE_CHECKING

import numpy as np

from afm_ros.control.common import saturate
from afm_ros.model import dynamics
from afm_ros.model.derived import derive, DerivedConstants
from afm_ros.model.params import PlantParams

if TYPE_CHECKING:   # typeshed's protocol of a dataclass instance (no run-time module)
    from _typeshed import DataclassInstance

_STATE_SHAPE = (dynamics.N_STATES,)


class ControllerError(RuntimeError):
    """A controller received a bad observation or produced a non-finite command."""


@dataclass(frozen=True)
class Observation:
    """
    What a controller knows at tick t_k (everything stamped t_k on the contract).

    ``state`` is the plant state x (7,) in the order of
    :data:`afm_ros.model.dynamics.STATE_NAMES` (from /tip_state and /particle_state);
    ``stage_position`` [m] and ``stage_velocity`` [m/s] from /tip_state's ``stage``
    joint; ``set_height`` [m] from /height_setpoint.
    """

    t: float
    state: np.ndarray
    stage_position: float
    stage_velocity: float
    set_height: float


def observe(t: float, state: np.ndarray, stage_position: float, stage_velocity: float,
            set_height: float) -> Observation:
    """
    Return ``Observation(t, state, stage_position, stage_velocity, set_height)``, faster.

    The frozen dataclass's ``__init__`` sets each field through ``object.__setattr__``
    (~0.9 us for five); an embedded run builds one per tick, so this fills the instance's
    ``__dict__`` (~0.2 us, the same object: Observation has no ``__post_init__``).
    """
    obs = _new(Observation)
    obs.__dict__.update(t=t, state=state, stage_position=stage_position,
                        stage_velocity=stage_velocity, set_height=set_height)
    return obs


_new = object.__new__
if hasattr(Observation, '__post_init__') or hasattr(Observation, '__slots__'):
    raise TypeError('observe() fills Observation.__dict__: it must have no __post_init__ '
                    'and no slots')


class Controller(ABC):
    """
    Base class of every controller; see the module docstring for the contract.

    Parameters
    ----------
    gains : the controller's own validated parameter group, an instance of its ``Params``
        (a frozen dataclass); a subclass declares ``gains: ItsParams`` in its body, which
        is the type its methods see.
    model : the plant parameters the controller believes (may differ from the plant's).
    period : control period [s].
    saturation : |u| limit [N].

    """

    #: Registry name; set by subclasses.
    name: ClassVar[str] = ''
    #: The frozen dataclass of the controller's parameters (``controller.<name>.*``).
    Params: ClassVar[type[DataclassInstance]]
    #: An instance of ``Params``; narrowed to it by each subclass (``gains: PidParams``).
    gains: DataclassInstance

    def __init__(self, gains: DataclassInstance, model: PlantParams, period: float,
                 saturation: float) -> None:
        self.gains = gains
        self.model = model
        self.derived: DerivedConstants = derive(model)
        self.packed = dynamics.pack(model, self.derived)
        self.period = period
        self.saturation = saturation
        self.reset()

    def reset(self) -> None:
        """
        Forget every earlier update: the next one starts a new run, as on a new controller.

        Clears the tick bookkeeping (last tick, counters, compute time, diagnostics). A
        subclass that keeps state across updates (an integral, an observer, a surface and
        its redesign time, a previous command, a warm start) overrides this, calls
        ``super().reset()`` first and sets that state to what a new controller holds.
        ``__init__`` calls it, so a new controller is a reset one by construction; it may
        use only what the base ``__init__`` set (``gains``, ``model``, ``derived``,
        ``packed``, ``period``, ``saturation``).
        """
        self.last_t: float | None = None
        self.n_updates = 0
        self.n_saturated = 0
        self.compute_time = 0.0
        self._diagnostics: dict[str, float] = {}

    def apex_height(self, obs: Observation) -> float:
        """Apex centre height z_a [m] of the observed state, by the controller's model."""
        return float(dynamics.interaction(obs.state, obs.stage_position,
                                          self.packed)[dynamics.O_ZA])

    def apex_rate(self, obs: Observation) -> float:
        """
        Apex height rate dz_a/dt [m/s] = z_dot + H' sin(theta) theta_dot.

        The actual apex height, not the set value (docs/MODEL.md, Deviations item 2).

        The time derivative of :meth:`apex_height` along the observed rates (H' the tip
        lever of the controller's model).
        """
        x = obs.state
        return x[dynamics.Z_DOT] + self.derived.tip_lever * math.sin(
            x[dynamics.THETA]) * x[dynamics.THETA_DOT]

    def update(self, obs: Observation) -> float:
        """Return the saturated command for tick ``obs.t``; check input and output."""
        finite = math.isfinite
        state = obs.state
        # math.isfinite over Python floats: a tenth of the cost of np.isfinite on a new array.
        if getattr(state, 'shape', None) != _STATE_SHAPE or not (
                finite(obs.t) and finite(obs.stage_position) and finite(obs.stage_velocity)
                and finite(obs.set_height) and all(map(finite, state.tolist()))):
            raise ControllerError(f'{self.name}: non-finite or malformed observation at '
                                  f't={obs.t!r}: state={obs.state!r}')
        if self.last_t is not None and obs.t <= self.last_t:
            raise ControllerError(f'{self.name}: tick t={obs.t!r} s does not advance past '
                                  f'{self.last_t!r} s')
        start = time.perf_counter()
        u = float(self._compute(obs))
        self.compute_time += time.perf_counter() - start
        if not math.isfinite(u):
            raise ControllerError(f'{self.name}: non-finite command {u!r} at t={obs.t!r} s')
        if abs(u) > self.saturation:
            self.n_saturated += 1
            u = saturate(u, self.saturation)
        self.last_t = obs.t
        self.n_updates += 1
        self._diagnostics['u'] = u
        return u

    def diagnostics(self) -> dict[str, float]:
        """Named internal values of the last update (published on /controller/diagnostics)."""
        return dict(self._diagnostics, saturated_count=float(self.n_saturated))

    def diagnostics_parts(self) -> tuple[dict[str, float], str, float] | None:
        """
        Return :meth:`diagnostics` in parts, without building it: (live, key, value).

        ``diagnostics() == dict(live, **{key: value})``; ``live`` is the controller's own
        dict of the last update: read it before the next one, never modify it (a record
        appends its values per tick: :meth:`afm_ros.columns.Diagnostics.append_with`).
        None when a subclass overrides :meth:`diagnostics` (then call that).
        """
        if type(self).diagnostics is not Controller.diagnostics:
            return None
        return self._diagnostics, 'saturated_count', float(self.n_saturated)

    @abstractmethod
    def _compute(self, obs: Observation) -> float:
        """Return the unsaturated command u_k [N] for observation ``obs``."""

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
The workcell configuration: one YAML file (a ROS 2 parameters file), validated whole.

The shipped ``config/default.yaml`` is a ROS parameters file whose ``/**`` section holds
the groups ``plant``, ``scenario``, ``controller`` and ``workcell``; every node is started
with ``--params-file`` on it and validates the whole set with :func:`from_parameters`, so
an unknown or misspelled key fails every node and the launcher before anything runs
(rclpy would silently ignore it). Pure Python.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass
import functools
import math
import os
from pathlib import Path
from typing import Any, Callable, Mapping

from afm_ros.control.base import Controller
from afm_ros.control.registry import controller_config, ControllerConfig, create
from afm_ros.model.params import PlantParams
from afm_ros.paramfile import (  # noqa: F401 - re-exported, see below
    deep_update,
    parameters_document,
    read_parameters_file,
)
from afm_ros.params import flatten, from_mapping, param, ParameterError
from afm_ros.scenario import Scenario

# Parameters files are read and written in afm_ros.paramfile; read_parameters_file and
# parameters_document are re-exported here, where most callers read the configuration.
__all__ = ['available_scenarios', 'default_config_path', 'from_parameters', 'load_config',
           'merge_scenario', 'parameters_document', 'read_parameters_file',
           'scenario_path', 'shipped_config_dirs', 'WorkcellConfig', 'WorkcellParams']

GROUPS = ('plant', 'scenario', 'controller', 'workcell')
#: Values of ``workcell.substeps``.
SUBSTEP_POLICIES = ('all', 'windows', 'none', 'auto')
#: Longest wall-clock timeout [s]: waits overflow from about 9.2e9 s (2**63 ns).
MAX_TIMEOUT = 1.0e9
#: Largest ``workcell.record_lead`` [messages]: below the writers' KEEP_LAST depth (1000,
#: ``topics.QOS``), so every sample the recorder has not reported is still in the history
#: reliability repairs it from. (A late repair reaches the bag up to the lead after its
#: neighbours on other topics; the bag reader assembles by stamp and allows
#: ``afm_ros.bag.record.MAX_PENDING`` ticks of that.)
MAX_RECORD_LEAD = 999


@dataclass(frozen=True, kw_only=True)
class WorkcellParams:
    """Lockstep and publishing settings shared by the nodes."""

    watchdog_timeout: float = param('s', 'positive', 'wall-clock wait for an expected message')
    startup_timeout: float = param('s', 'positive', 'wall-clock wait for peers to connect')
    record: bool = param('', 'any', 'wait for a recorder on every topic before the first '
                         'message (the launcher sets it when it records)')
    record_lead: int = param('messages', 'nonnegative', 'with record: before each tick the plant '
                             'waits while it published this many messages more on a topic '
                             'than the recorder reports recorded (recorder/progress); below '
                             'the history the writers keep (afm_ros.topics.QOS depth), so a '
                             'lagging recorder never loses a sample; 0: no wait', default=200)
    substep_stride: int = param('1', 'positive', 'publish every n-th integrator step on '
                                '/plant/substeps (sub-period detail); 1: every step')
    stream_stride: int = param('1', 'positive', 'publish /particle_pose and /interaction at '
                               'every n-th tick (k % n == 0) and the last; the extremes on '
                               '/interaction then cover every period since the previous one; '
                               '1: every tick', default=1)
    substeps: str = param('', 'any', 'which periods keep every integrator step: all, windows '
                          '(substep_windows), none, or auto (all up to substep_auto_ticks '
                          'periods, else windows); every period keeps its extremes',
                          choices=SUBSTEP_POLICIES, default='auto')
    substep_auto_ticks: int = param('1', 'positive', 'auto keeps every step of scenarios of at '
                                    'most this many periods', default=20000)
    substep_windows: tuple[float, ...] = param(
        's', 'any', 'kept windows, flat [start0, end0, start1, end1, ...]; a negative start or '
        'an end <= 0 counts from the scenario end ([-1.0e-4, 0.0]: the last 100 us)',
        default=(0.0, 1.0e-4))

    def validate(self, prefix: str) -> None:
        """Check the timeouts and that the windows come in ordered (start, end) pairs."""
        dotted = f'{prefix}.' if prefix else ''
        for name in ('watchdog_timeout', 'startup_timeout'):
            # Waits take the timeout as 64-bit nanoseconds or a C time_t deadline.
            if getattr(self, name) > MAX_TIMEOUT:
                raise ParameterError(f'{dotted}{name}: must be <= {MAX_TIMEOUT:g} s, got '
                                     f'{getattr(self, name)!r} s')
        if self.record_lead > MAX_RECORD_LEAD:
            raise ParameterError(f'{dotted}record_lead: must be <= {MAX_RECORD_LEAD} messages '
                                 f"(below the writers' history of 1000), got "
                                 f'{self.record_lead!r}')
        key = f'{dotted}substep_windows'
        w = self.substep_windows
        if len(w) % 2:
            raise ParameterError(f'{key}: needs an even number of entries (start, end pairs), '
                                 f'got {len(w)}')
        for i in range(0, len(w), 2):
            start, end = w[i], w[i + 1]
            if (start < 0.0) == (end <= 0.0) and not start < end:
                raise ParameterError(f'{key}[{i}:{i + 2}]: start {start!r} s must be before '
                                     f'end {end!r} s')

    def windows(self, scenario: Scenario) -> list[tuple[float, float]]:
        """
        Return the kept windows [start, end] [s] resolved on ``scenario`` and clipped to it.

        Raises
        ------
        ParameterError
            If a window is empty once resolved (the message names the key).

        """
        duration = scenario.duration
        out = []
        w = self.substep_windows
        for i in range(0, len(w), 2):
            start = w[i] + duration if w[i] < 0.0 else w[i]
            end = w[i + 1] + duration if w[i + 1] <= 0.0 else w[i + 1]
            start, end = max(0.0, start), min(duration, end)
            if not start < end:
                raise ParameterError(
                    f'workcell.substep_windows[{i}:{i + 2}]: [{w[i]!r}, {w[i + 1]!r}] s is '
                    f'empty on a {duration:.6g} s scenario (resolved [{start:.6g}, '
                    f'{end:.6g}] s)')
            out.append((start, end))
        return out

    @functools.lru_cache(maxsize=8)
    def _kept_periods(self, scenario: Scenario) -> tuple[str, tuple[tuple[int, int], ...]]:
        # The policy resolved once per scenario: (mode, sorted [k0, k1) period ranges).
        mode = self.substeps
        if mode == 'auto':
            mode = 'all' if scenario.n_ticks <= self.substep_auto_ticks else 'windows'
        if mode != 'windows':
            return mode, ()
        period = scenario.control_period
        ranges = []
        for start, end in self.windows(scenario):
            # Period k = [k T, (k + 1) T] overlaps [start, end] (tolerant of rounding).
            k0 = max(0, int(math.floor(start / period + 1e-9)))
            k1 = int(math.ceil(end / period - 1e-9))
            ranges.append((k0, max(k1, k0 + 1)))
        return mode, tuple(sorted(ranges))

    def keeps_substeps(self, k: int, scenario: Scenario) -> bool:
        """Whether period k ([t_k, t_k+1]) of ``scenario`` keeps its integrator steps."""
        # Asked every period: the resolved policy is kept on the instance for the last
        # scenario (an lru_cache lookup hashes both dataclasses, ~1 us a call).
        cached = self.__dict__.get('_kept_cache')
        if cached is None or cached[0] is not scenario:
            cached = (scenario, self._kept_periods(scenario))
            object.__setattr__(self, '_kept_cache', cached)
        mode, ranges = cached[1]
        if mode != 'windows':
            return mode == 'all'
        return any(k0 <= k < k1 for k0, k1 in ranges)


@dataclass(frozen=True)
class WorkcellConfig:
    """The whole validated configuration, and the raw mapping it came from."""

    plant: PlantParams
    scenario: Scenario
    controller: ControllerConfig
    workcell: WorkcellParams
    raw: Mapping[str, Any]
    #: The controller's internal model: ``plant`` with ``controller.model`` merged,
    #: validated once by :func:`from_parameters` (None: resolved on use).
    controller_model: PlantParams | None = None
    #: Called with the controller's name by :meth:`create_controller` (a node declares
    #: that controller's gains as its parameters then: nodes/parameters.py).
    on_controller: Callable[[str], None] | None = dataclasses.field(
        default=None, compare=False, repr=False)

    def create_controller(self, name: str | None = None) -> Controller:
        """Return controller ``name`` (default: ``controller.name``) of this configuration."""
        if self.on_controller is not None:
            self.on_controller(name or self.controller.name)
        model = self.controller_model if self.controller_model is not None else self.raw['plant']
        return create(self.controller, model, self.scenario.control_period, name)


def shipped_config_dirs(sub: str = '') -> list[Path]:
    """
    Return the folders that may hold the shipped ``config/SUB`` files, source tree first.

    The source tree's ``config/`` comes first, then ``share/afm_ros/config`` under every
    ``AMENT_PREFIX_PATH`` entry (the installed package).
    """
    dirs = [Path(__file__).resolve().parent.parent / 'config' / sub]
    for prefix in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep):
        if prefix:
            dirs.append(Path(prefix) / 'share' / 'afm_ros' / 'config' / sub)
    return dirs


def default_config_path() -> Path:
    """Return the shipped default parameters file (source tree or installed share/)."""
    for folder in shipped_config_dirs():
        if (folder / 'default.yaml').exists():
            return folder / 'default.yaml'
    raise FileNotFoundError('config/default.yaml not found in the source tree or in '
                            'share/afm_ros/config of AMENT_PREFIX_PATH')


def from_parameters(raw: Mapping[str, Any]) -> WorkcellConfig:
    """Validate the nested parameter mapping; ParameterError names the first bad key."""
    unknown = sorted(set(raw) - set(GROUPS))
    if unknown:
        raise ParameterError(f'unknown parameter group {unknown[0]!r} (known: '
                             f'{", ".join(GROUPS)})')
    for group in GROUPS:
        if group not in raw:
            raise ParameterError(f'missing parameter group {group!r}')
    plant = from_mapping(PlantParams, raw['plant'], 'plant')
    controller = controller_config(raw['controller'])
    # The controller's model (the plant values with controller.model merged), resolved and
    # validated once here: the controllers get it as it is.
    controller_model = controller.model(raw['plant'])
    scenario = from_mapping(Scenario, raw['scenario'], 'scenario')
    workcell = from_mapping(WorkcellParams, raw['workcell'], 'workcell')
    workcell.windows(scenario)  # the windows must be non-empty on this scenario
    return WorkcellConfig(plant=plant, scenario=scenario, controller=controller,
                          workcell=workcell, raw=raw, controller_model=controller_model)


def available_scenarios() -> list[str]:
    """Return the names of the shipped scenario overlays (``config/scenarios/NAME.yaml``)."""
    for folder in shipped_config_dirs('scenarios'):
        names = sorted(p.stem for p in folder.glob('*.yaml'))
        if names:
            return names
    return []


def scenario_path(name: str) -> Path:
    """
    Return the overlay file of shipped scenario ``name``.

    Raises
    ------
    ParameterError
        For an unknown name; the message lists the available ones.

    """
    for folder in shipped_config_dirs('scenarios'):
        candidate = folder / f'{name}.yaml'
        if candidate.is_file():
            return candidate
    raise ParameterError(f'unknown scenario {name!r} (available: '
                         f'{", ".join(available_scenarios()) or "none installed"})')


def load_config(path: str | os.PathLike[str] | None = None,
                scenario: str | None = None) -> WorkcellConfig:
    """
    Read and validate a parameters file (default: the shipped one).

    ``scenario``: the name of a shipped overlay (:func:`available_scenarios`), merged over
    the file key by key as a second ``--params-file`` would be.
    """
    raw = read_parameters_file(path or default_config_path())
    if scenario is None:
        return from_parameters(raw)
    overlay_path = scenario_path(scenario)
    overlay = read_parameters_file(overlay_path)
    deep_update(raw, overlay)
    try:
        return from_parameters(raw)
    except ParameterError as exc:
        # A key the overlay sets (or misspells) is the overlay's to fix: name the file.
        if any(key in str(exc) for key in flatten(overlay)):
            raise ParameterError(f'{exc} (set in {overlay_path})') from None
        raise


def merge_scenario(raw: dict[str, Any], scenario: str) -> None:
    """Merge the shipped overlay ``scenario`` over ``raw`` in place, key by key."""
    deep_update(raw, read_parameters_file(scenario_path(scenario)))

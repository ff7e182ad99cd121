"""
The workcell configuration: one YAML file (a ROS 2 parameters file), validated whole.

The shipped ``config/default.yaml`` is a ROS parameters file whose ``/**`` section holds
the groups ``plant``, ``scenario``, ``controller`` and ``workcell``; every node is started
with ``--params-file`` on it and validates the whole set with :func:`from_parameters`, so
an unknown or misspelled key fails every node and the launcher before anything runs
(rclpy would silently ignore it). Pure Python.
"""
from __future__ import annotations

from dataclasses import dataclass
import os
from pathlib import Path
from typing import Any, Mapping

import yaml

from afm_ros.control.registry import controller_config, ControllerConfig
from afm_ros.model.params import PlantParams
from afm_ros.params import from_mapping, param, ParameterError
from afm_ros.scenario import Scenario

#: Sections of a parameters file that afm_ros reads (merged in this order).
SECTIONS = ('/**', 'plant_node', 'trajectory_node', 'controller_node', 'recorder_node')
GROUPS = ('plant', 'scenario', 'controller', 'workcell')


@dataclass(frozen=True, kw_only=True)
class WorkcellParams:
    """Lockstep and publishing settings shared by the nodes."""

    watchdog_timeout: float = param('s', 'positive', 'wall-clock wait for an expected message')
    startup_timeout: float = param('s', 'positive', 'wall-clock wait for peers to connect')
    record: bool = param('', 'any', 'wait for a recorder on every topic before the first '
                         'message (the launcher sets it when it records)')
    substep_stride: int = param('1', 'positive', 'publish every n-th integrator step on '
                                '/particle_pose (sub-period detail); 1: every step')


@dataclass(frozen=True)
class WorkcellConfig:
    """The whole validated configuration, and the raw mapping it came from."""

    plant: PlantParams
    scenario: Scenario
    controller: ControllerConfig
    workcell: WorkcellParams
    raw: Mapping[str, Any]


def default_config_path() -> Path:
    """Return the shipped default parameters file (source tree or installed share/)."""
    here = Path(__file__).resolve().parent.parent / 'config' / 'default.yaml'
    if here.exists():
        return here
    for prefix in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep):
        candidate = Path(prefix) / 'share' / 'afm_ros' / 'config' / 'default.yaml'
        if prefix and candidate.exists():
            return candidate
    raise FileNotFoundError('config/default.yaml not found in the source tree or in '
                            'share/afm_ros/config of AMENT_PREFIX_PATH')


def read_parameters_file(path: str | os.PathLike) -> dict[str, Any]:
    """Read a ROS parameters file and return the merged ``ros__parameters`` mapping."""
    path = Path(path)
    if not path.is_file():
        raise ParameterError(f'parameters file not found: {path}')
    try:
        doc = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise ParameterError(f'{path}: not valid YAML: {exc}') from None
    if not isinstance(doc, Mapping):
        raise ParameterError(f'{path}: expected a ROS parameters file (a mapping of node '
                             f'names to ros__parameters)')
    merged: dict[str, Any] = {}
    for section, body in doc.items():
        if section not in SECTIONS:
            raise ParameterError(f'{path}: unknown section {section!r} (known: '
                                 f'{", ".join(SECTIONS)})')
        if not isinstance(body, Mapping) or set(body) != {'ros__parameters'}:
            raise ParameterError(f'{path}: section {section!r} must hold exactly '
                                 f'"ros__parameters"')
        _deep_update(merged, body['ros__parameters'] or {})
    return merged


def _deep_update(base: dict, new: Mapping[str, Any]) -> None:
    for key, value in new.items():
        if isinstance(value, Mapping) and isinstance(base.get(key), dict):
            _deep_update(base[key], value)
        else:
            base[key] = value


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
    controller.model(raw['plant'])  # validate the mismatched model now, not at run time
    return WorkcellConfig(
        plant=plant,
        scenario=from_mapping(Scenario, raw['scenario'], 'scenario'),
        controller=controller,
        workcell=from_mapping(WorkcellParams, raw['workcell'], 'workcell'),
        raw=raw,
    )


def load_config(path: str | os.PathLike | None = None) -> WorkcellConfig:
    """Read and validate a parameters file (default: the shipped one)."""
    return from_parameters(read_parameters_file(path or default_config_path()))

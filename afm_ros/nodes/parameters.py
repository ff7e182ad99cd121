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
The parameter bridge: a node's ROS parameters validated as one workcell configuration.

Every node validates the whole parameters file (so a typo anywhere stops every node and
the launcher alike), then declares only the parameters it uses (:data:`ROLE_KEYS`), each
with a descriptor: the schema's description and SI unit, its range, and ``read_only``:
the nodes build their plant, scenario and controller once at start-up, so no change could
take effect while they run. ``ros2 param set`` is therefore refused with the reason:
rclpy's read-only refusal for a declared parameter, and for any other name a message
from :func:`refusal` (a key of another node, or the schema's own error for a misspelling).
"""
from __future__ import annotations

import dataclasses
from typing import Any, Iterable

from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    SetParametersResult,
)
from rclpy.node import Node
from rclpy.parameter import Parameter, parameter_value_to_python

from afm_ros.config import (
    default_config_path,
    from_parameters,
    read_parameters_file,
    WorkcellConfig,
    WorkcellParams,
)
from afm_ros.control.registry import available
from afm_ros.model.params import PlantParams
from afm_ros.nodes.runtime import EXIT_CONFIG, NodeExit
from afm_ros.params import (
    check_text,
    flatten,
    FLOAT_BOUNDS,
    INT_BOUNDS,
    ParameterError,
    schema_fields,
    to_mapping,
    unflatten,
)
from afm_ros.scenario import Scenario

#: Parameters rclpy declares on every node; not part of the afm_ros schema.
RCLPY_BUILTIN_PARAMETERS = frozenset({'use_sim_time', 'start_type_description_service'})

#: The parameters each node uses: dotted keys, or prefixes ending in '.' for a whole group.
#: The controller node also declares ``controller.NAME.*`` of the controller it creates.
ROLE_KEYS = {
    'plant_node': ('plant.', 'scenario.', 'workcell.'),
    'trajectory_node': ('scenario.', 'workcell.startup_timeout', 'workcell.record'),
    'controller_node': ('plant.', 'scenario.control_period', 'controller.name',
                        'controller.saturation', 'controller.model.',
                        'workcell.startup_timeout', 'workcell.record'),
    # The views read the plant's geometry, the scenario's ticks, the saturation and the
    # watchdog timeout they report against.
    'viz_node': ('plant.', 'scenario.', 'controller.saturation', 'workcell.watchdog_timeout'),
    'live_node': ('plant.', 'scenario.', 'controller.saturation',
                  'workcell.watchdog_timeout'),
}

#: Constraints the groups' ``validate`` methods check beyond each value's own range.
_CROSS_CHECKS = {
    'scenario.control_period': 'a whole number of nanoseconds',
    'scenario.segment_durations': 'whole control periods; one entry per segment; '
                                  'at most 2**53 ns in all',
    'scenario.segment_names': 'one entry per segment',
    'scenario.segment_velocities': 'one entry per segment',
    'scenario.segment_set_heights': 'one entry per segment',
    'workcell.watchdog_timeout': '<= 1e9 s',
    'workcell.startup_timeout': '<= 1e9 s',
    'workcell.substep_windows': '(start, end) pairs',
}


def schema(config: WorkcellConfig) -> dict[str, tuple[Any, dict[str, Any]]]:
    """
    Return ``{dotted key: (type, metadata)}`` of the configuration schema.

    The controllers' gains are those of the groups ``config`` holds (their validated
    dataclasses carry the schema).
    """
    out: dict[str, tuple[Any, dict[str, Any]]] = {}
    out.update(schema_fields(PlantParams, 'plant'))
    out.update(schema_fields(Scenario, 'scenario'))
    out.update(schema_fields(WorkcellParams, 'workcell'))
    out['controller.name'] = (str, {'unit': '', 'check': 'any', 'doc': 'controller to run',
                                    'choices': tuple(available())})
    out['controller.saturation'] = (float, {'unit': 'N', 'check': 'positive',
                                            'doc': 'limit of the command |u|'})
    for name, gains in config.controller.gains.items():
        out.update(schema_fields(type(gains), f'controller.{name}'))
    for key, spec in schema_fields(PlantParams, 'plant').items():
        model_key = 'controller.model.' + key[len('plant.'):]
        out[model_key] = (spec[0], {**spec[1], 'doc': f'controller model: {spec[1]["doc"]}'})
    return out


def effective_values(config: WorkcellConfig) -> dict[str, Any]:
    """Return every dotted parameter of ``config`` with its validated value (defaults too)."""
    values = flatten({'plant': to_mapping(config.plant), 'scenario': to_mapping(config.scenario),
                      'workcell': to_mapping(config.workcell)})
    values['controller.name'] = config.controller.name
    values['controller.saturation'] = float(config.controller.saturation)
    for name, gains in config.controller.gains.items():
        values.update(flatten(to_mapping(gains), f'controller.{name}'))
    values.update(flatten(config.controller.model_overrides, 'controller.model'))
    return values


def descriptor(key: str, tp: Any, meta: dict[str, Any]) -> ParameterDescriptor:
    """Return the read-only ROS descriptor of schema parameter ``key``."""
    unit = f' [{meta["unit"]}]' if meta.get('unit') else ''
    constraints = []
    if meta.get('choices'):
        constraints.append(f'one of: {", ".join(meta["choices"])}')
    words = check_text(meta.get('check', 'any'))
    is_list = getattr(tp, '__origin__', None) is tuple
    if words:
        constraints.append(f'each entry {words}' if is_list else words)
    if key in _CROSS_CHECKS:
        constraints.append(_CROSS_CHECKS[key])
    desc = ParameterDescriptor(
        name=key, read_only=True, additional_constraints='; '.join(constraints),
        description=f'{meta.get("doc", "")}{unit}; read at start-up (read-only: restart '
        f'the node with a new parameters file to change it)')
    bounds_f = FLOAT_BOUNDS.get(meta.get('check', 'any'))
    bounds_i = INT_BOUNDS.get(meta.get('check', 'any'))
    if tp is float and bounds_f is not None:
        desc.floating_point_range = [FloatingPointRange(
            from_value=bounds_f[0], to_value=bounds_f[1], step=0.0)]
    elif tp is int and bounds_i is not None:
        desc.integer_range = [IntegerRange(from_value=bounds_i[0], to_value=bounds_i[1],
                                           step=0)]
    return desc


def _selected(key: str, prefixes: Iterable[str]) -> bool:
    return any(key.startswith(p) if p.endswith('.') else key == p for p in prefixes)


def _given_parameters(node: Node) -> dict[str, Any]:
    """Return the afm_ros parameters given to ``node``: declared ones and overrides."""
    params = dict(getattr(node, '_parameter_overrides', {}))  # the files and -p, as rcl read
    params.update(node.get_parameters_by_prefix(''))
    flat = {}
    for name, p in params.items():
        if name in RCLPY_BUILTIN_PARAMETERS or name.startswith('qos_overrides.'):
            continue
        value = p.value if isinstance(p, Parameter) else parameter_value_to_python(p)
        # rclpy gives array parameters as array.array; the schema takes lists.
        flat[name] = list(value) if isinstance(value, (list, tuple)) or \
            type(value).__name__ == 'array' else value
    return flat


class NodeParameters:
    """The parameters one node declares, and the refusal of every change to them."""

    def __init__(self, node: Node, config: WorkcellConfig, role: str | None) -> None:
        self.node = node
        self.role = role if role in ROLE_KEYS else None
        self.values = effective_values(config)
        self.specs = schema(config)
        self.prefixes = ROLE_KEYS[self.role] if self.role else ('plant.', 'scenario.',
                                                                'workcell.', 'controller.')
        self._declaring = False

    def declare(self, keys: Iterable[str]) -> None:
        """Declare ``keys`` (not yet declared) read-only with their validated values."""
        todo = [k for k in keys if not self.node.has_parameter(k)]
        self._declaring = True
        try:
            self.node.declare_parameters('', [
                (k, self.values[k], descriptor(k, *self.specs[k])) for k in todo],
                ignore_override=True)  # the validated (typed) value, not rcl's raw one
        finally:
            self._declaring = False

    def declare_controller(self, name: str) -> None:
        """Declare the gains of controller ``name`` (the controller node creates it)."""
        self.prefixes = tuple(self.prefixes) + (f'controller.{name}.',)
        self.declare(k for k in self.values if k.startswith(f'controller.{name}.'))

    def refusal(self, name: str) -> str:
        """Return why ``name``, not declared on this node, cannot be set."""
        node = self.node.get_name()
        if name in self.specs and _selected(name, self.prefixes):
            return (f'{name} was not given when {node} started; its parameters are read '
                    f'at start-up only (restart it with a new parameters file)')
        if name in self.specs:
            own = ', '.join(p + '*' if p.endswith('.') else p for p in self.prefixes)
            return (f'{name} is not a parameter of {node}: it does not use it (its '
                    f'parameters: {own}); set it in the parameters file of the node that '
                    f'does')
        try:
            # The schema's own message: an unknown key with the known ones of its group.
            from_parameters(unflatten({**self.values, name: None}))
        except ParameterError as exc:
            return str(exc) if name in str(exc) else f'{name}: {exc}'
        return f'{name} is not a parameter of {node}'

    def on_set(self, parameters: list[Parameter]) -> SetParametersResult:
        """Refuse any change (declared parameters are refused by rclpy as read-only)."""
        if self._declaring:
            return SetParametersResult(successful=True)
        for p in parameters:
            if p.name == 'use_sim_time':
                # rclpy's own, and it would switch the node clock: nothing here reads it.
                return SetParametersResult(successful=False, reason=(
                    f'use_sim_time: {self.node.get_name()} stamps every message by its tick '
                    f'(t_k = k T) and never reads its clock; a change would have no effect'))
            if p.name in RCLPY_BUILTIN_PARAMETERS:
                continue
            return SetParametersResult(successful=False, reason=self.refusal(p.name))
        return SetParametersResult(successful=True)


def node_config(node: Node, role: str | None = None) -> WorkcellConfig:
    """
    Validate the node's parameters as one workcell configuration; declare the node's own.

    rclpy would silently ignore a misspelled key; here every key must belong to the
    schema (afm_ros.config), so a typo stops the node with a message naming it. Then only
    the parameters node ``role`` uses (:data:`ROLE_KEYS`; default: the node's name, and
    an unknown name declares the whole schema) stay declared, read-only, with
    descriptors; every ``ros2 param set`` is refused with its reason.
    """
    flat = _given_parameters(node)
    if not flat:
        # `ros2 run afm_ros plant_node` with no parameters file: the shipped default,
        # declared so that `ros2 param list/get` show what the node runs with.
        try:
            path = default_config_path()
            flat = flatten(read_parameters_file(path))
        except (FileNotFoundError, ParameterError) as exc:
            raise NodeExit(EXIT_CONFIG, f'no parameters given and no default: {exc}') from None
        node.get_logger().info(f'no parameters given: using the shipped {path}')
    try:
        config = from_parameters(unflatten(flat))
    except ParameterError as exc:
        raise NodeExit(EXIT_CONFIG, f'invalid parameters: {exc}') from None
    for name in list(node.get_parameters_by_prefix('')):
        if name not in RCLPY_BUILTIN_PARAMETERS and not name.startswith('qos_overrides.'):
            node.undeclare_parameter(name)
    params = NodeParameters(node, config, role or node.get_name())
    params.declare(k for k in params.values if _selected(k, params.prefixes))
    node.add_on_set_parameters_callback(params.on_set)
    if params.role == 'controller_node':
        # The gains are declared for the controller the node creates (controller.name or
        # its --controller choice), when it creates it.
        config = dataclasses.replace(config, on_controller=params.declare_controller)
    return config

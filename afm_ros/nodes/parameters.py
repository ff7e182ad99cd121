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

"""The parameter bridge: a node's ROS parameters validated as one workcell configuration."""
from __future__ import annotations

from rclpy.node import Node

from afm_ros.config import (
    default_config_path,
    from_parameters,
    read_parameters_file,
    WorkcellConfig,
)
from afm_ros.nodes.runtime import EXIT_CONFIG, NodeExit
from afm_ros.params import flatten, ParameterError, unflatten

#: Parameters rclpy declares on every node; not part of the afm_ros schema.
RCLPY_BUILTIN_PARAMETERS = frozenset({'use_sim_time', 'start_type_description_service'})


def node_config(node: Node) -> WorkcellConfig:
    """
    Validate the node's parameters as one workcell configuration.

    rclpy would silently ignore a misspelled key; here every key must belong to the
    schema (afm_ros.config), so a typo stops the node with a message naming it.
    """
    flat = {name: p.value for name, p in node.get_parameters_by_prefix('').items()
            if name not in RCLPY_BUILTIN_PARAMETERS and not name.startswith('qos_overrides.')}
    if not flat:
        # `ros2 run afm_ros plant_node` with no parameters file: the shipped default,
        # declared so that `ros2 param list/get` show what the node runs with.
        try:
            path = default_config_path()
            flat = flatten(read_parameters_file(path))
        except (FileNotFoundError, ParameterError) as exc:
            raise NodeExit(EXIT_CONFIG, f'no parameters given and no default: {exc}') from None
        node.declare_parameters('', list(flat.items()))
        node.get_logger().info(f'no parameters given: using the shipped {path}')
    # rclpy gives array parameters as array.array; the schema takes lists.
    nested = unflatten({k: list(v) if isinstance(v, (list, tuple)) or
                        type(v).__name__ == 'array' else v for k, v in flat.items()})
    try:
        return from_parameters(nested)
    except ParameterError as exc:
        raise NodeExit(EXIT_CONFIG, f'invalid parameters: {exc}') from None

"""
Transition names for callers outside the nodes (test_node_cleanup.py, transport_floor.py).

The nodes use :mod:`afm_ros.nodes.runtime`, :mod:`~afm_ros.nodes.convert` and
:mod:`~afm_ros.nodes.parameters`; remove this module once those two callers import them.
"""
from __future__ import annotations

from typing import Callable

from rclpy.node import Node

from afm_ros.nodes import runtime
from afm_ros.nodes.runtime import EXIT_OK, EXIT_WATCHDOG, NodeExit, spin_once

__all__ = ['EXIT_OK', 'EXIT_WATCHDOG', 'NodeExit', 'run_node', 'spin_once']


class _Body:
    def __init__(self, body: Callable[[Node], int], node: Node) -> None:
        self.body, self.node = body, node

    def run(self) -> int:
        return self.body(self.node)


def run_node(name: str, body: Callable[[Node], int], args: list[str] | None = None) -> int:
    """Return :func:`afm_ros.nodes.runtime.run_node` of a ``body(node) -> code``."""
    return runtime.run_node(name, lambda node: _Body(body, node), args)

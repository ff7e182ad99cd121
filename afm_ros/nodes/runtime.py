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
How every workcell node runs: rclpy set-up, executor, signals, stop, exit codes.

:func:`run_node` builds a node's application from a factory and maps how it ends to an
exit code; :func:`spin_once` is the only place a node waits for callbacks and notices a
stop request.
"""
from __future__ import annotations

import signal
import sys
import time
from typing import Any, Callable, Protocol

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from afm_ros.config import WorkcellParams

#: Exit codes of the nodes (the launcher names them in its summary).
EXIT_OK, EXIT_CONFIG, EXIT_WATCHDOG, EXIT_BAD_INPUT, EXIT_FAILURE = 0, 2, 3, 4, 5

#: Seconds, in all, a stopping node waits for its readers to acknowledge what it published
#: (:func:`flush_publishers`): a recorder whose side of discovery completed late still
#: gets every message; a reader that died costs this wait once.
STOP_FLUSH_TIMEOUT = 3.0


class StopRequested(Exception):
    """Raised by :func:`spin_once` once SIGINT or SIGTERM arrived (a clean stop)."""


class NodeExit(Exception):
    """Raised inside a node to stop with an exit code and a message."""

    def __init__(self, code: int, message: str) -> None:
        super().__init__(message)
        self.code = code


class App(Protocol):
    """What a node factory builds: the node's behaviour, run once."""

    def run(self) -> int:
        """Run until done or stopped; return the exit code."""


#: Signals received since :func:`run_node` installed its handlers (empty: keep running).
_STOP: list[int] = []
#: The executor of each node :func:`run_node` built, by node.
_EXECUTORS: dict[Node, EventsExecutor] = {}


def stop_on_signals(stop: list[int] | None = None) -> list[int]:
    """
    Install SIGINT and SIGTERM handlers that only record the signal; return their list.

    For nodes that must finish what they are doing (a chunk being written, a message
    being played, a control period) and stop at a point of their choosing: loop
    ``while not stop``. The handlers append to ``stop`` when given (else a new list).
    """
    stop = [] if stop is None else stop

    def request_stop(signum: int, _frame: Any) -> None:
        stop.append(signum)

    signal.signal(signal.SIGINT, request_stop)
    signal.signal(signal.SIGTERM, request_stop)
    return stop


def spin_once(node: Node, timeout_sec: float) -> None:
    """
    Handle ready callbacks of ``node`` (or wait up to ``timeout_sec``).

    One executor per node, kept: ``rclpy.spin_once`` adds and removes the node on every
    call, which rebuilds the wait set and costs milliseconds per lockstep tick. The
    EventsExecutor halves the round trip again (measured here: waiting 0.84 -> 0.55 s and
    publishing 0.63 -> 0.37 s over 440 ticks, benchmarks/README.md); in this rclpy it
    hangs when spun without a timeout, so every call passes one.

    This is also where a node notices SIGINT/SIGTERM (:func:`run_node`'s handlers only
    record it): :class:`StopRequested` is raised here, between callbacks, never inside a
    compiled kernel or a half-built message.
    """
    executor = _EXECUTORS.get(node)
    if executor is None:
        executor = _EXECUTORS[node] = EventsExecutor()
        executor.add_node(node)
    if not _STOP:
        executor.spin_once(timeout_sec=timeout_sec)
    if _STOP:
        raise StopRequested(f'stopped by signal {_STOP[0]}')


def wait_for_subscribers(node: Node, pubs: dict[str, Any], peers: dict[str, int],
                         workcell: WorkcellParams) -> None:
    """
    Block until each publisher has its peers (+1 recorder when recording).

    DDS delivers reliably only to matched readers: publishing before discovery completes
    would lose messages for a recorder. ``peers`` gives the non-recorder subscribers
    expected per topic; with ``workcell.record`` every topic also needs the recorder.
    """
    extra = 1 if workcell.record else 0
    need = {name: peers.get(name, 0) + extra for name in pubs}
    deadline = time.monotonic() + workcell.startup_timeout
    while True:
        short = {n: (pubs[n].get_subscription_count(), c) for n, c in need.items()
                 if pubs[n].get_subscription_count() < c}
        if not short:
            return
        if time.monotonic() > deadline:
            detail = ', '.join(f'{n} has {have} of {want}' for n, (have, want) in
                               short.items())
            raise NodeExit(EXIT_WATCHDOG, f'startup: subscribers missing after '
                           f'{workcell.startup_timeout} s: {detail}')
        spin_once(node, timeout_sec=0.02)


def flush_publishers(node: Node, timeout: float) -> list[str]:
    """
    Wait until every reader acknowledged every publisher's samples, ``timeout`` in all.

    Return the topics not acknowledged in time. DDS discovery is two-sided: a publisher
    can count a reader as matched (so the plant starts) before that reader knows the
    publisher, and a sample sent then reaches it only from the publisher's history, which
    is gone once the process exits.
    """
    deadline = time.monotonic() + timeout
    late = []
    for pub in node.publishers:
        left = rclpy.duration.Duration(seconds=max(0.0, deadline - time.monotonic()))
        if not pub.wait_for_all_acked(left):
            late.append(pub.topic_name)
    return late


def make_node(name: str) -> Node:
    """Create a node that receives every parameter of the parameters file."""
    return Node(name, allow_undeclared_parameters=True,
                automatically_declare_parameters_from_overrides=True)


def run_node(name: str, factory: Callable[[Node], App], args: list[str] | None = None) -> int:
    """
    Init rclpy, build node ``name`` and its app (``factory``), run it; return the exit code.

    SIGINT and SIGTERM only record a stop request (rclpy's own handlers would raise
    KeyboardInterrupt wherever the main thread is, e.g. inside a numba kernel, which then
    fails with a SystemError); :func:`spin_once` raises :class:`StopRequested` at its next
    call, and the node stops cleanly (exit 0). A :class:`NodeExit` (from the factory or
    the run) gives its code and is logged. However it stops, the node first waits up to
    :data:`STOP_FLUSH_TIMEOUT` for its readers (:func:`flush_publishers`), so that a stop
    loses nothing it published.
    """
    _STOP.clear()
    stop_on_signals(_STOP)
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    node = None
    code = EXIT_OK
    try:
        node = make_node(name)
        code = factory(node).run()
    except NodeExit as exc:
        code = exc.code
        if node is not None:
            node.get_logger().error(str(exc))
        else:
            print(f'error: {exc}', file=sys.stderr)
    except (StopRequested, KeyboardInterrupt, ExternalShutdownException):
        code = EXIT_OK  # SIGINT from the launcher or Ctrl-C: a clean stop
    finally:
        if node is not None and rclpy.ok():
            late = flush_publishers(node, STOP_FLUSH_TIMEOUT)
            if late:
                node.get_logger().warning(f'stopping before every reader acknowledged '
                                          f'(waited {STOP_FLUSH_TIMEOUT:g} s): '
                                          f'{", ".join(late)}')
        # Executor, node, then the context: a participant left to the interpreter's exit
        # was not destroyed in the nodes that load numba, and its Fast DDS segment stayed
        # in /dev/shm (0.5 MB per node and run; test_node_cleanup.py).
        if node is not None:
            executor = _EXECUTORS.pop(node, None)
            if executor is not None:
                executor.shutdown()
            node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
        rclpy.get_default_context().destroy()
    return code

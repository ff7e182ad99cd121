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
How every workcell node runs: arguments, rclpy set-up, executor, signals, stop, exit codes.

:func:`run_node` checks a node's command line (``--help``, unknown arguments, the
parameters files) before rclpy starts, builds the node's application from a factory and
maps how it ends to an exit code; :func:`spin_once` is the only place a node waits for
callbacks and notices a stop request. A watcher thread (:class:`_StopWatcher`) sees a
signal the moment it arrives, wakes the executor, stops the node when its parent (the
launcher) dies (``PR_SET_PDEATHSIG``), and ends a node that does not stop in time.
"""
from __future__ import annotations

import argparse
import faulthandler
import os
import signal
import sys
import threading
import time
from typing import Any, Callable, Protocol

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from rclpy.utilities import remove_ros_args
import yaml

from afm_ros.config import WorkcellParams
from afm_ros.nodes import local_delivery

# The exit codes are defined with the launcher's process handling (pure), and are the
# nodes' API here.
from afm_ros.processes import (
    describe_exit,
    EXIT_BAD_INPUT,
    EXIT_CONFIG,
    EXIT_FAILURE,
    EXIT_MEANINGS,
    EXIT_OK,
    EXIT_SIGNAL,
    EXIT_WATCHDOG,
    set_parent_death_signal,
    signal_exit_code,
    signal_name,
)
from afm_ros.statuslines import TEARDOWN

__all__ = ['describe_exit', 'EXIT_BAD_INPUT', 'EXIT_CONFIG', 'EXIT_FAILURE', 'EXIT_MEANINGS',
           'EXIT_OK', 'EXIT_SIGNAL', 'EXIT_WATCHDOG', 'flush_publishers', 'make_node',
           'compose_node', 'NodeExit', 'run_node', 'signal_exit_code', 'signal_name',
           'spin_once', 'stop_on_signals', 'StopRequested', 'wait_for_subscribers']

#: Seconds from a stop signal to the end of the process: a node that has not stopped by
#: then (its main thread blocked where it cannot notice the request, or a teardown that
#: hangs) is ended by its watcher (exit EXIT_SIGNAL + N) with every thread's stack in its
#: log, before the launcher's SIGKILL (launcher.STOP_TIMEOUT, 10 s) would leave an empty
#: log and no reason. More than the stop's own bounded waits (STOP_FLUSH_TIMEOUT).
STOP_DEADLINE = 8.0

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
#: The executor of each node :func:`run_node` built, by node (composed nodes share one).
_EXECUTORS: dict[Node, Any] = {}  # an EventsExecutor (pybind11) or an Executor
#: Nodes built beside :func:`run_node`'s own in the same process (composed mode,
#: :func:`compose_node`): flushed, and destroyed with it.
_COMPOSED: list[Node] = []
#: What each spin of the executor runs after the callbacks, in order: the bodies of the
#: composed nodes' own loops (one executor, one thread, so one loop drives them all).
_AFTER_SPIN: list[Callable[[], None]] = []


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


class _StopWatcher:
    """
    A thread that sees SIGINT/SIGTERM at once and ends a node that does not stop in time.

    Python runs a signal handler only when the main thread is between two bytecodes: a
    main thread blocked in C never notices the stop, and the launcher's SIGKILL then left
    an empty log. The C-level handler also writes the signal number to a wakeup fd
    (``signal.set_wakeup_fd``); this thread, blocked in ``os.read`` on it (in C, without
    the GIL: it costs the node nothing until a signal arrives), records the stop, and if
    the process has not stopped within :data:`STOP_DEADLINE`, dumps every thread's stack to
    stderr and exits with :func:`signal_exit_code`. (A main thread blocked in C *holding*
    the GIL stops every Python thread, this one too: the launcher's SIGUSR1 then dumps the
    stacks from C, see :func:`run_node`.)
    """

    def __init__(self, stop: list[int]) -> None:
        self._stop = stop
        self._read, write = os.pipe()
        os.set_blocking(write, False)
        self._write = write
        self._previous = signal.set_wakeup_fd(write, warn_on_full_buffer=False)
        self._done = threading.Event()
        self.noticed = threading.Event()
        self._thread = threading.Thread(target=self._watch, name='stop_watcher', daemon=True)
        self._thread.start()

    def _watch(self) -> None:
        while not self._stop:
            data = os.read(self._read, 64)  # blocks in C until a signal or close()
            if self._done.is_set():
                return
            for signum in data:
                if signum in (signal.SIGINT, signal.SIGTERM) and signum not in self._stop:
                    self._stop.append(signum)
        if self._done.wait(STOP_DEADLINE):
            return
        code = signal_exit_code(self._stop[0])
        where = 'stopping' if self.noticed.is_set() else 'noticing the request'
        print(f'error: {signal_name(self._stop[0])} {STOP_DEADLINE:g} s ago and the node '
              f'is still {where}; exiting with {code}. Stacks:', file=sys.stderr, flush=True)
        faulthandler.dump_traceback(file=sys.stderr, all_threads=True)
        os._exit(code)

    def close(self) -> None:
        self._done.set()
        try:
            os.write(self._write, b'\0')  # wakes the blocked read
        except OSError:
            pass
        self._thread.join(timeout=1.0)
        signal.set_wakeup_fd(self._previous)
        os.close(self._read)
        os.close(self._write)


#: The watcher of the node :func:`run_node` runs (None outside it).
_WATCHER: list[_StopWatcher] = []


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

    In composed mode (:func:`compose_node`) every node of the process shares one
    executor: spinning any of them runs the callbacks of all, then each :data:`_AFTER_SPIN`
    body (a composed node's loop step), whichever node's loop is waiting.
    """
    executor = _EXECUTORS.get(node)
    if executor is None:
        executor = _EXECUTORS[node] = EventsExecutor()
        executor.add_node(node)
    if not _STOP:
        # Composed mode: the messages the process's nodes sent one another first
        # (afm_ros.nodes.local_delivery); DDS when none was waiting.
        if not local_delivery.drain():
            executor.spin_once(timeout_sec=timeout_sec)
        for step in _AFTER_SPIN:
            step()
    _check_stop()


def use_executor(node: Node, executor: Any) -> None:
    """
    Make :func:`spin_once` spin ``node`` with ``executor`` (added to it here).

    For a node whose reading pattern the default :class:`EventsExecutor` does not suit: a
    view that sleeps between reads wants a level-triggered wait-set executor
    (:class:`~rclpy.executors.SingleThreadedExecutor`). Call it before the first spin.
    """
    if node in _EXECUTORS:
        raise RuntimeError(f'{node.get_name()} already spins with an executor')
    executor.add_node(node)
    _EXECUTORS[node] = executor


def compose_node(main: Node, name: str, after_spin: Callable[[], None] | None = None) -> Node:
    """
    Build node ``name`` beside ``main`` on ``main``'s executor; return it (composed mode).

    The ROS 2 composition idea in one Python process: the node keeps its own name, topics,
    QoS and parameters (:func:`make_node`), and outside tools see it as they would in a
    process of its own; what it publishes reaches the other nodes of the process without a
    socket wake-up of another process. ``after_spin`` runs after every spin of the shared
    executor (:func:`spin_once`): the body of the loop the node would run on its own, which
    must not spin itself. :func:`run_node` flushes and destroys the node with ``main``.
    """
    executor = _EXECUTORS.get(main)
    if executor is None:
        executor = _EXECUTORS[main] = EventsExecutor()
        executor.add_node(main)
    node = make_node(name)
    executor.add_node(node)
    _EXECUTORS[node] = executor
    _COMPOSED.append(node)
    if after_spin is not None:
        _AFTER_SPIN.append(after_spin)
    return node


def _check_stop() -> None:
    """Raise :class:`StopRequested` if a stop signal arrived."""
    if _STOP:
        for watcher in _WATCHER:
            watcher.noticed.set()
        raise StopRequested(f'stopped by {signal_name(_STOP[0])}')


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


def usage_parser(name: str, factory: Callable[[Node], App]) -> argparse.ArgumentParser:
    """
    Return the command-line parser of node ``name``: ``--help`` only, the rest ROS's.

    The description is the first paragraph of the factory's module docstring (what the
    node does); the epilog says how to give parameters and what the exit codes mean.
    """
    module = sys.modules.get(getattr(factory, '__module__', '') or '')
    doc = (getattr(module, '__doc__', None) or '').strip().split('\n\n')[0]
    codes = ', '.join(f'{code} {text}' for code, text in EXIT_MEANINGS.items())
    return argparse.ArgumentParser(
        prog=name, description=' '.join(doc.split()) or None,
        usage=f'{name} [-h] [--ros-args [--params-file FILE ...] [-p NAME:=VALUE ...] ...]',
        epilog=f'Parameters: the afm_ros parameters file (config/default.yaml of the '
        f'package), given as --ros-args --params-file FILE. Exit codes: {codes}, '
        f'{EXIT_SIGNAL}+N stopped by signal N (130 SIGINT, 143 SIGTERM).')


def params_files(argv: list[str]) -> list[str]:
    """Return the files ``argv`` passes with ``--params-file`` inside ``--ros-args``."""
    files, inside = [], False
    for i, arg in enumerate(argv):
        if arg == '--ros-args':
            inside = True
        elif arg == '--':
            inside = False
        elif inside and arg == '--params-file' and i + 1 < len(argv):
            files.append(argv[i + 1])
    return files


def check_params_file(path: str) -> None:
    """Raise :class:`NodeExit` (``EXIT_CONFIG``) naming ``path`` if rcl could not load it."""
    try:
        text = open(path, 'rb').read().decode('utf-8')
    except FileNotFoundError:
        raise NodeExit(EXIT_CONFIG, f'parameters file not found: {path}') from None
    except IsADirectoryError:
        raise NodeExit(EXIT_CONFIG, f'parameters file {path} is a directory') from None
    except OSError as exc:
        raise NodeExit(EXIT_CONFIG, f'parameters file {path}: {exc.strerror}') from None
    except UnicodeDecodeError as exc:
        raise NodeExit(EXIT_CONFIG, f'parameters file {path} is not UTF-8 text '
                       f'(byte {exc.start})') from None
    try:
        document = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        where = getattr(exc, 'problem_mark', None)
        line = f' at line {where.line + 1}' if where is not None else ''
        raise NodeExit(EXIT_CONFIG, f'parameters file {path} is not valid YAML{line}: '
                       f'{getattr(exc, "problem", None) or exc}') from None
    if not isinstance(document, dict):
        raise NodeExit(EXIT_CONFIG, f'parameters file {path} holds no mapping of node '
                       f'names to ros__parameters')


def check_arguments(name: str, factory: Callable[[Node], App], argv: list[str],
                    own_options: bool) -> None:
    """
    Check a node's command line before rclpy starts; exit 0 after ``--help``.

    Without ``own_options`` (the node has no options of its own) anything outside
    ``--ros-args`` other than ``--help`` is an error naming it (argparse's, exit 2); with
    them, the caller parsed its options already. Every ``--params-file`` must be readable
    UTF-8 YAML (:func:`check_params_file`): rcl would raise an ``RCLError`` traceback.
    """
    for path in params_files(argv):
        check_params_file(path)
    try:
        rest = remove_ros_args(argv)
    except RuntimeError as exc:  # rclpy's RCLInvalidROSArgsError: e.g. -p without :=
        raise NodeExit(EXIT_CONFIG, f'ROS arguments rejected: {_rcl_reason(exc)}') from None
    if not own_options:
        usage_parser(name, factory).parse_args(rest[1:])


def _rcl_reason(exc: Exception) -> str:
    """Return an rcl error message without its source-file trail."""
    return ' '.join(str(exc).split(', at /')[0].split())


def run_node(name: str, factory: Callable[[Node], App], args: list[str] | None = None,
             before_init: Callable[[], None] | None = None) -> int:
    """
    Check the arguments, init rclpy, build node ``name`` and its app, run it; return the code.

    ``args`` is the full command line (``sys.argv`` when None). When None the node has no
    options of its own: ``--help`` prints its usage and exits 0, any other argument outside
    ``--ros-args`` is an error (exit 2); a caller that passes ``args`` parsed its own
    options. A parameters file that is missing, not UTF-8 or not YAML, or ROS arguments
    rcl rejects, give one ``error:`` line and exit 2 (:data:`EXIT_CONFIG`).

    SIGINT and SIGTERM only record a stop request (rclpy's own handlers would raise
    KeyboardInterrupt wherever the main thread is, e.g. inside a numba kernel, which then
    fails with a SystemError); :func:`spin_once` raises :class:`StopRequested` at its next
    call, and the node stops cleanly, with exit code :func:`signal_exit_code` (130 for
    SIGINT, 143 for SIGTERM) unless its run had already returned. A :class:`NodeExit`
    (from the factory or the run) gives its code and is logged. However it stops, the node
    first waits up to :data:`STOP_FLUSH_TIMEOUT` for its readers (:func:`flush_publishers`),
    so that a stop loses nothing it published.

    ``before_init`` runs once the arguments passed, before rclpy starts (``--help`` never
    reaches it): e.g. to set the process's Fast DDS profile.
    """
    argv = list(sys.argv if args is None else args)
    try:
        check_arguments(name, factory, argv, own_options=args is not None)
    except NodeExit as exc:
        print(f'error: {name}: {exc}', file=sys.stderr)
        return exc.code
    if before_init is not None:
        before_init()
    _STOP.clear()
    stop_on_signals(_STOP)
    # SIGUSR1 dumps every thread's Python stack to stderr from C, without the GIL: what a
    # process hung in C code (the GIL held, so no Python thread runs) was doing. The
    # launcher sends it before its SIGKILL (processes.Process.stop).
    faulthandler.register(signal.SIGUSR1, all_threads=True)
    # SIGTERM when the parent (the launcher, ``ros2 run``) dies: the node stops its run.
    set_parent_death_signal(signal.SIGTERM)
    try:
        rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    except RuntimeError as exc:  # rclpy.RCLError, e.g. a malformed -p NAME:=VALUE
        print(f'error: {name}: ROS arguments rejected: {_rcl_reason(exc)}', file=sys.stderr)
        return EXIT_CONFIG
    _WATCHER.append(_StopWatcher(_STOP))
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
        # Stopped by a signal (exit 128 + N): the normal end of the nodes that serve until
        # stopped (controller, trajectory, views), an early end of the plant's run; the
        # launcher's run ending says which (processes.run_ending).
        code = signal_exit_code(_STOP[0] if _STOP else signal.SIGINT)
        if node is not None:
            node.get_logger().info(f'stopped by {signal_name(code - EXIT_SIGNAL)} '
                                   f'(exit {code})')
    finally:
        for watcher in _WATCHER:
            watcher.noticed.set()  # stopping now: no more wake-ups
        _AFTER_SPIN.clear()  # the composed loops end with the run
        nodes = ([node] if node is not None else []) + _COMPOSED
        _COMPOSED.clear()
        if rclpy.ok():
            # One deadline for all: a stop of a composed process waits no longer.
            deadline = time.monotonic() + STOP_FLUSH_TIMEOUT
            acknowledged = True
            for each in nodes:
                late = flush_publishers(each, max(0.0, deadline - time.monotonic()))
                if late:
                    acknowledged = False
                    each.get_logger().warning(f'stopping before every reader acknowledged '
                                              f'(waited {STOP_FLUSH_TIMEOUT:g} s): '
                                              f'{", ".join(late)}')
            if acknowledged and nodes:
                # Nothing is lost from here on. Destroying a DDS writer can hang in this
                # Fast DDS (seen once: two workcells stopping together in one domain; the
                # stop watcher had not ended it when the launcher killed it): the launcher
                # then counts this code, with a warning (processes.Process.stop).
                nodes[0].get_logger().info(f'{TEARDOWN}{code}')
        # Executor, nodes, then the context: a participant left to the interpreter's exit
        # was not destroyed in the nodes that load numba, and its Fast DDS segment stayed
        # in /dev/shm (0.5 MB per node and run; test_node_cleanup.py).
        executors = {id(e): e for e in (_EXECUTORS.pop(n, None) for n in nodes) if e}
        for executor in executors.values():
            executor.shutdown()
        for each in nodes:
            each.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
        rclpy.get_default_context().destroy()
        while _WATCHER:
            _WATCHER.pop().close()
    return code

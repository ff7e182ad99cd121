"""
What every workcell node shares: config from ROS parameters, stamps, message conversion.

The only place where plant/controller values meet message fields (the edge). Channel
names and orders come from :mod:`afm_ros.topics`.
"""
from __future__ import annotations

import math
import sys
import time
from typing import Callable, Sequence

from builtin_interfaces.msg import Time
import numpy as np
import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import JointState, PointCloud2, PointField

from afm_ros.config import (
    default_config_path,
    from_parameters,
    read_parameters_file,
    WorkcellConfig,
    WorkcellParams,
)
from afm_ros.model import dynamics
from afm_ros.model.friction import bristle_rate
from afm_ros.nodes.signals import stop_on_signals
from afm_ros.params import flatten, ParameterError, unflatten
from afm_ros.topics import CHANNELS, FRAME_ID, SUBSTEP_COLUMNS

#: Exit codes of the nodes (the launcher names them in its summary).
EXIT_OK, EXIT_CONFIG, EXIT_WATCHDOG, EXIT_BAD_INPUT, EXIT_FAILURE = 0, 2, 3, 4, 5


#: Seconds, in all, a stopping node waits for its readers to acknowledge what it published
#: (:func:`flush_publishers`): a recorder whose side of discovery completed late still
#: gets every message; a reader that died costs this wait once.
STOP_FLUSH_TIMEOUT = 3.0

#: Parameters rclpy declares on every node; not part of the afm_ros schema.
RCLPY_BUILTIN_PARAMETERS = frozenset({'use_sim_time', 'start_type_description_service'})


class StopRequested(Exception):
    """Raised by :func:`spin_once` once SIGINT or SIGTERM arrived (a clean stop)."""


#: Signals received since :func:`run_node` installed its handlers (empty: keep running).
_STOP: list[int] = []


class NodeExit(Exception):
    """Raised inside a node to stop with an exit code and a message."""

    def __init__(self, code: int, message: str) -> None:
        super().__init__(message)
        self.code = code


_EXECUTORS: dict[int, EventsExecutor] = {}


def spin_once(node: Node, timeout_sec: float) -> None:
    """
    Handle ready callbacks of ``node`` (or wait up to ``timeout_sec``).

    One executor per node, kept: ``rclpy.spin_once`` adds and removes the node on every
    call, which rebuilds the wait set and costs milliseconds per lockstep tick. The
    EventsExecutor halves the round trip again (ROS_NOTES; measured here: waiting 0.84 ->
    0.55 s and publishing 0.63 -> 0.37 s over 440 ticks); in this rclpy it hangs when spun
    without a timeout, so every call passes one.

    This is also where a node notices SIGINT/SIGTERM (:func:`run_node`'s handlers only
    record it): :class:`StopRequested` is raised here, between callbacks, never inside a
    compiled kernel or a half-built message.
    """
    executor = _EXECUTORS.get(id(node))
    if executor is None:
        executor = _EXECUTORS[id(node)] = EventsExecutor()
        executor.add_node(node)
    if not _STOP:
        executor.spin_once(timeout_sec=timeout_sec)
    if _STOP:
        raise StopRequested(f'stopped by signal {_STOP[0]}')


def make_node(name: str) -> Node:
    """Create a node that receives every parameter of the parameters file."""
    return Node(name, allow_undeclared_parameters=True,
                automatically_declare_parameters_from_overrides=True)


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
    nested = unflatten({k: list(v) if isinstance(v, (list, tuple)) or
                        type(v).__name__ == 'array' else v for k, v in flat.items()})
    try:
        return from_parameters(nested)
    except ParameterError as exc:
        raise NodeExit(EXIT_CONFIG, f'invalid parameters: {exc}') from None


def stamp(t_ns: int) -> Time:
    """builtin_interfaces/Time from integer nanoseconds."""
    return Time(sec=int(t_ns // 1_000_000_000), nanosec=int(t_ns % 1_000_000_000))


def stamp_ns(msg_stamp: Time) -> int:
    """Integer nanoseconds of a builtin_interfaces/Time."""
    return int(msg_stamp.sec) * 1_000_000_000 + int(msg_stamp.nanosec)


def seconds_to_ns(t: float) -> int:
    """Round simulation seconds to integer nanoseconds (the ROS/bag edge)."""
    return int(round(t * 1e9))


def joint_state(topic: str, t_ns: int, position: Sequence[float],
                velocity: Sequence[float] = ()) -> JointState:
    """Return a JointState carrying the channels of ``topic`` (names from the contract)."""
    msg = JointState()
    msg.header.stamp = stamp(t_ns)
    msg.header.frame_id = FRAME_ID
    msg.name = [name for name, _ in CHANNELS[topic]]
    msg.position = [float(v) for v in position]
    msg.velocity = [float(v) for v in velocity]
    return msg


def tip_state_msg(t_ns: int, x: np.ndarray, stage_position: float,
                  stage_velocity: float) -> JointState:
    """/tip_state: torsion, deflection, stage; positions and velocities."""
    return joint_state('/tip_state', t_ns,
                       (x[dynamics.THETA], x[dynamics.Z], stage_position),
                       (x[dynamics.THETA_DOT], x[dynamics.Z_DOT], stage_velocity))


def particle_state_msg(t_ns: int, x: np.ndarray, packed: np.ndarray) -> JointState:
    """/particle_state: particle displacement and bristle deflection, and rates."""
    rate = bristle_rate(x[dynamics.YP_DOT], x[dynamics.BP], packed[dynamics.P_S0],
                        packed[dynamics.P_FC], packed[dynamics.P_FS], packed[dynamics.P_VS])
    return joint_state('/particle_state', t_ns, (x[dynamics.YP], x[dynamics.BP]),
                       (x[dynamics.YP_DOT], rate))


def substeps_msg(t_ns: int, rows: np.ndarray) -> PointCloud2:
    """
    /plant/substeps: one row per integrator step, float64 columns (t, then the state).

    ``sensor_msgs/PointCloud2`` is ROS's stamped table of typed, named columns; the bytes
    come straight from numpy, so a period of a thousand steps costs microseconds, where a
    message object per step costs ~70 us each (measured).
    """
    msg = PointCloud2()
    msg.header.stamp = stamp(t_ns)
    msg.header.frame_id = FRAME_ID
    msg.height = 1
    msg.width = int(rows.shape[0])
    msg.fields = [PointField(name=name, offset=8 * i, datatype=PointField.FLOAT64, count=1)
                  for i, (name, _) in enumerate(SUBSTEP_COLUMNS)]
    msg.is_bigendian = False
    msg.point_step = 8 * len(SUBSTEP_COLUMNS)
    msg.row_step = msg.point_step * msg.width
    msg.is_dense = True
    msg.data = np.ascontiguousarray(rows, dtype='<f8').tobytes()
    return msg


def substeps_rows(msg: PointCloud2) -> np.ndarray:
    """Inverse of :func:`substeps_msg`: the (n, 8) float64 table."""
    names = [f.name for f in msg.fields]
    expected = [name for name, _ in SUBSTEP_COLUMNS]
    if names != expected or msg.point_step != 8 * len(expected):
        raise ValueError(f'/plant/substeps: expected float64 columns {expected}, got {names}')
    return np.frombuffer(bytes(msg.data), dtype='<f8').reshape(-1, len(expected))


def check_joint_state(topic: str, msg: JointState) -> None:
    """Raise NodeExit naming the topic when a JointState is malformed or not finite."""
    names = [name for name, _ in CHANNELS[topic]]
    if list(msg.name) != names or len(msg.position) != len(names) or \
            len(msg.velocity) != len(names):
        raise NodeExit(EXIT_BAD_INPUT, f'{topic}: expected joints {names} with position '
                       f'and velocity, got names={list(msg.name)}')
    values = list(msg.position) + list(msg.velocity)
    if not all(math.isfinite(v) for v in values):
        raise NodeExit(EXIT_BAD_INPUT, f'{topic} at t={stamp_ns(msg.header.stamp)} ns '
                       f'carries a non-finite value: {values}')


def state_from_msgs(tip: JointState, particle: JointState) -> tuple[np.ndarray, float, float]:
    """(x, stage position, stage velocity) from /tip_state and /particle_state."""
    check_joint_state('/tip_state', tip)
    check_joint_state('/particle_state', particle)
    x = np.empty(dynamics.N_STATES)
    x[dynamics.THETA], x[dynamics.Z] = tip.position[0], tip.position[1]
    x[dynamics.THETA_DOT], x[dynamics.Z_DOT] = tip.velocity[0], tip.velocity[1]
    x[dynamics.YP], x[dynamics.BP] = particle.position[0], particle.position[1]
    x[dynamics.YP_DOT] = particle.velocity[0]
    return x, float(tip.position[2]), float(tip.velocity[2])


def wait_for_subscribers(node: Node, pubs: dict, peers: dict[str, int],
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


def run_node(name: str, body: Callable[[Node], int], args: list[str] | None = None) -> int:
    """
    Init rclpy, build the node, run ``body``; map NodeExit and a stop to exit codes.

    SIGINT and SIGTERM only record a stop request (rclpy's own handlers would raise
    KeyboardInterrupt wherever the main thread is, e.g. inside a numba kernel, which then
    fails with a SystemError); :func:`spin_once` raises :class:`StopRequested` at its next
    call, and the node stops cleanly (exit 0). However it stops, the node first waits up
    to :data:`STOP_FLUSH_TIMEOUT` for its readers (:func:`flush_publishers`), so that a
    stop loses nothing it published.
    """
    _STOP.clear()
    stop_on_signals(_STOP)
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    node = None
    code = EXIT_OK
    try:
        node = make_node(name)
        code = body(node)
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
            executor = _EXECUTORS.pop(id(node), None)
            if executor is not None:
                executor.shutdown()
            node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
        rclpy.get_default_context().destroy()
    return code

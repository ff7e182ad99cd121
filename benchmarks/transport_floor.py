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
The lockstep's transport alone: what one tick's round trip costs on this machine.

Two processes and nothing else: ``plant`` publishes a /particle_state and a /tip_state
(sensor_msgs/JointState, the contract's QoS), ``controller`` answers with a /piezo_force
(geometry_msgs/WrenchStamped) once it has both; between ticks ``plant`` computes for
``--gap`` seconds (busy, like an integration). It prints one line::

    round trip: median 750 us, mean 820 us, p90 950 us over 300 ticks (7 over 5 ms)

This is the floor under the workcell's waiting and publishing: the same messages, sent and
read as the workcell's nodes do (CDR bytes packed by :mod:`afm_ros.nodes.wire`, raw
subscriptions read by :func:`afm_ros.nodes.convert.codec`), and the same executor, without
physics, controller arithmetic, recorder, trajectory node or stream topics. ``--typed``
sends rclpy message objects through typed subscriptions instead (how the workcell sent them
before the wire layouts; ~40-60 us more per message). With ``--one-process`` the two are
nodes of one process on one executor (``afm_ros.nodes.runtime.compose_node``): the floor
under ``workcell --compose``.
``workcell_speed.py`` runs both in every round. Run on its own::

    source scripts/env.sh && python benchmarks/transport_floor.py [--ticks 300] \
        [--gap 0.0035] [--one-process]
"""
import argparse
import os
from pathlib import Path
import signal
import subprocess
import sys
import time

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

#: Seconds either side waits for its peer before it gives up.
LIFETIME = 60.0
#: Ticks run first and not counted (they include the answer direction's discovery).
WARM = 10


def _tick(topic: str, k: int, typed: bool):
    """Tick ``k``'s message on ``topic`` (stamped k ns), as bytes or a message object."""
    import numpy as np

    from afm_ros.model import dynamics
    from afm_ros.nodes import convert
    x = np.arange(dynamics.N_STATES, dtype=float)
    if topic == '/tip_state':
        build = convert.tip_state_msg if typed else convert.tip_state_cdr
        return build(k, x, 1.0, 2.0)
    build = convert.particle_state_msg if typed else convert.particle_state_cdr
    return build(k, x, np.ones(dynamics.N_PARAMS))


def _subscribe(node, msg_type, topic: str, callback, typed: bool) -> None:
    """Subscribe as the workcell's nodes do (raw bytes read by the codec), or typed."""
    from afm_ros.nodes.convert import codec
    from afm_ros.nodes.peers import subscribe_with_info
    from afm_ros.nodes.qos import profile_for_topic
    subscribe_with_info(node, msg_type, topic, lambda msg, info: callback(msg),
                        profile_for_topic(topic), None if typed else codec(topic))


def _busy(seconds: float) -> None:
    end = time.perf_counter() + seconds
    while time.perf_counter() < end:
        pass


def answerer(node, typed: bool = False) -> None:
    """Make ``node`` answer each tick once both of its JointStates are in (callbacks)."""
    from geometry_msgs.msg import WrenchStamped
    from sensor_msgs.msg import JointState

    from afm_ros.nodes import convert
    from afm_ros.nodes.qos import profile_for_topic
    pub = node.create_publisher(WrenchStamped, '/piezo_force', profile_for_topic('/piezo_force'))
    seen: dict[int, int] = {}

    def on_state(msg) -> None:
        k = convert.stamp_ns(msg.header.stamp)
        n = seen.pop(k, 0) + 1
        if n == 2:
            pub.publish(convert.wrench_msg(k, 0.0) if typed else convert.wrench_cdr(k, 0.0))
        else:
            seen[k] = n

    for topic in ('/particle_state', '/tip_state'):
        _subscribe(node, JointState, topic, on_state, typed)


def controller(node, typed: bool = False) -> int:
    """Answer each tick once both of its JointStates are in (until stopped)."""
    from afm_ros.nodes.runtime import spin_once
    answerer(node, typed)
    deadline = time.monotonic() + LIFETIME
    while time.monotonic() < deadline:  # measure() stops it (SIGINT) once the plant is done
        spin_once(node, timeout_sec=0.1)
    return 0


def plant(node, ticks: int, gap: float, times: list[float], typed: bool = False) -> int:
    """Run ``ticks`` round trips; append each one's wall seconds to ``times``."""
    from geometry_msgs.msg import WrenchStamped
    from sensor_msgs.msg import JointState

    from afm_ros.nodes.convert import stamp_ns
    from afm_ros.nodes.qos import profile_for_topic
    from afm_ros.nodes.runtime import EXIT_WATCHDOG, NodeExit, spin_once
    topics = ('/particle_state', '/tip_state')
    pubs = [node.create_publisher(JointState, topic, profile_for_topic(topic))
            for topic in topics]
    answered: set[int] = set()
    _subscribe(node, WrenchStamped, '/piezo_force',
               lambda msg: answered.add(stamp_ns(msg.header.stamp)), typed)
    deadline = time.monotonic() + LIFETIME
    while (pubs[1].get_subscription_count() < 1 or
           node.count_publishers('/piezo_force') < 1):
        if time.monotonic() > deadline:
            raise NodeExit(EXIT_WATCHDOG, 'the controller process did not appear')
        spin_once(node, timeout_sec=0.02)
    for k in range(ticks):
        _busy(gap)
        start = time.perf_counter()
        for topic, pub in zip(topics, pubs):
            pub.publish(_tick(topic, k, typed))
        while k not in answered:
            if time.monotonic() > deadline:
                raise NodeExit(EXIT_WATCHDOG, f'tick {k} not answered')
            spin_once(node, timeout_sec=0.05)
        times.append(time.perf_counter() - start)
    return 0


def composed(node, ticks: int, gap: float, times: list[float], typed: bool = False) -> int:
    """Run :func:`plant` with the answering node beside it on the same executor."""
    from afm_ros.nodes.runtime import compose_node
    answerer(compose_node(node, 'transport_floor_controller'), typed)
    return plant(node, ticks, gap, times, typed)


def stop_peers(peers: list[subprocess.Popen]) -> None:
    """Interrupt (SIGINT) every peer process, then wait for each; kill one after 10 s."""
    for peer in peers:
        peer.send_signal(signal.SIGINT)
    for peer in peers:
        try:
            peer.wait(timeout=10)
        except subprocess.TimeoutExpired:
            peer.kill()
            peer.wait()


def measure(ticks: int, gap: float, env: dict[str, str] | None = None,
            one_process: bool = False, typed: bool = False) -> dict[str, float]:
    """
    Run both sides; return median, mean and p90 [s] and the long ones.

    Two processes, or with ``one_process`` two nodes in one process on one executor (the
    floor of ``workcell --compose``: afm_ros.nodes.runtime.compose_node). ``typed``: message
    objects instead of the workcell's CDR bytes.
    """
    cmd = [sys.executable, __file__, '--ticks', str(ticks + WARM), '--gap', str(gap)]
    cmd += ['--typed'] if typed else []
    peer = None if one_process else subprocess.Popen(
        cmd + ['--role', 'controller'], env=env, stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL)
    try:
        out = subprocess.run(cmd + ['--role', 'composed' if one_process else 'plant'],
                             env=env, capture_output=True, text=True, timeout=LIFETIME + 30)
    finally:
        stop_peers([] if peer is None else [peer])
    if out.returncode != 0:
        sys.exit(f'transport_floor failed:\n{out.stdout}\n{out.stderr}')
    times = sorted(float(v) for v in out.stdout.split())
    return {'median': times[len(times) // 2], 'mean': sum(times) / len(times),
            'p90': times[9 * len(times) // 10], 'long': sum(t > 0.005 for t in times),
            'ticks': len(times)}


def describe(r: dict[str, float]) -> str:
    """One line for a :func:`measure` result."""
    return (f'round trip: median {r["median"] * 1e6:.0f} us, mean {r["mean"] * 1e6:.0f} us, '
            f'p90 {r["p90"] * 1e6:.0f} us over {r["ticks"]} ticks ({r["long"]} over 5 ms)')


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--ticks', type=int, default=300)
    parser.add_argument('--gap', type=float, default=0.0035,
                        help='busy seconds between ticks (default 0.0035, about one period '
                        "of the benchmark scenario's physics)")
    parser.add_argument('--one-process', action='store_true',
                        help='both nodes in one process on one executor (composed mode)')
    parser.add_argument('--typed', action='store_true',
                        help='rclpy message objects and typed subscriptions, not the '
                        "workcell's CDR bytes and raw subscriptions")
    parser.add_argument('--role', choices=('plant', 'controller', 'composed'))
    opts = parser.parse_args()
    if opts.role is not None:
        # The nodes' own init, executor and clean stop (afm_ros.nodes.runtime.run_node).
        from types import SimpleNamespace

        from afm_ros.nodes.runtime import run_node
        times: list[float] = []
        role = plant if opts.role == 'plant' else composed
        body = (lambda node: controller(node, opts.typed)) if opts.role == 'controller' \
            else (lambda node: role(node, opts.ticks, opts.gap, times, opts.typed))
        name = 'plant' if opts.role == 'composed' else opts.role
        code = run_node(f'transport_floor_{name}',
                        lambda node: SimpleNamespace(run=lambda: body(node)), [sys.argv[0]])
        print('\n'.join(f'{t:.7f}' for t in times[WARM:]))
        sys.exit(code)
    else:
        env = dict(os.environ)
        env.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
        print(describe(measure(opts.ticks, opts.gap, env, opts.one_process, opts.typed)))


if __name__ == '__main__':
    main()

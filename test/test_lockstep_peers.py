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
The lockstep accepts only its own peers (issue 16 items 6, 7; issue 15 item 1).

Real nodes in real processes, with strangers on the same domain: plain rclpy processes
that publish on the lockstep topics. The plant takes answers only from the controller and
the trajectory node it matched at start-up and only for the tick it waits for; the
controller ignores inputs that are not for a tick still to come; the plant waits for its
peers by role (``ros2 topic echo /tip_state`` is none) and says what is missing.
"""
from pathlib import Path
import subprocess
import sys
import time

import numpy as np
import pytest
from rosutil import (
    executable,
    REPO_ROOT,
    ros_test_env,
    run_domain,
    run_plant_against,
    running,
    wait_until,
)

from afm_ros.bag.record import record_from_bag
from afm_ros.config import load_config
from afm_ros.embedded import run_embedded
from afm_ros.nodes.peers import (
    AnswerBox,
    CONTROLLER_PEERS,
    IDENTIFY_TIMEOUT,
    InputPeers,
    RateLimitedLog,
    UNKNOWN_NODE,
)

pytestmark = [pytest.mark.ros, pytest.mark.timeout(400)]
DEFAULT = REPO_ROOT / 'config' / 'default.yaml'
PARAMS = ['--ros-args', '--params-file', str(DEFAULT)]

#: Strangers for the tests, one process (plain rclpy, default QoS unless said):
#: ``forces``: node force_stranger publishes /piezo_force stamped for ticks 1 to 5 with a
#: wrong value, every 20 ms until the run is 20 ticks in (its /particle_state);
#: transient-local with the history of them all, so that a plant got them even from
#: before it subscribed; and with rclpy's default QoS. (A few ticks only: the recorder
#: records them too, and the bag reader assembles ticks within REORDER_WINDOW stamps.)
#: ``states``: node state_stranger watches the controller's answers and, once tick 5 is
#: answered, publishes /tip_state for tick 3 (a past tick) and at 5.5 us (no tick's
#: stamp), each also with /particle_state.
#: ``echo``: a /tip_state subscriber (as ros2 topic echo) and a best-effort /piezo_force
#: publisher (incompatible with the plant's reliable reader).
#: ``twice``: a controller that answers every /tip_state twice, the second time with a
#: different force.
#: ``inputs``: node input_stranger publishes the controller's inputs (/tip_state,
#: /particle_state, /height_setpoint, one writer each) with other values than the plant's
#: and the trajectory node's: on every 100th tick of the plant's /particle_state, for the
#: tick 150 ahead (far enough ahead that the recorder logs the plant's message after it:
#: the bag reader keeps the last one of a stamp). It reads /particle_state only: it has no
#: peer's role (the plant subscribes /piezo_force, the trajectory node /tip_state).
STRANGER = """
import sys, time
import rclpy
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from geometry_msgs.msg import PointStamped, WrenchStamped
from sensor_msgs.msg import JointState

mode, n_ticks = sys.argv[1], int(sys.argv[2])
rclpy.init()
nodes = []

def stamped(cls, t_ns):
    msg = cls()
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(t_ns, 1_000_000_000)
    return msg

tl = QoSProfile(depth=1000, durability=DurabilityPolicy.TRANSIENT_LOCAL)
if mode == 'forces':
    a = Node('force_stranger')
    nodes.append(a)
    forces = [a.create_publisher(WrenchStamped, '/piezo_force', qos) for qos in (tl, 10)]
    started = []

    def on_state(msg):
        if msg.header.stamp.nanosec >= 20000:
            started.append(msg)
    a.create_subscription(JointState, '/particle_state', on_state, 10)

    floods = []

    def flood():
        if started:
            if floods[-1:] != ['stopped']:
                floods.append('stopped')
                print(f'stranger flooded {len(floods) - 1} times', flush=True)
            return
        floods.append(1)
        for k in range(1, 6):
            msg = stamped(WrenchStamped, k * 1000)
            msg.wrench.force.z = 1.0e-7
            for force in forces:
                force.publish(msg)
    a.create_timer(0.02, flood)
elif mode == 'states':
    b = Node('state_stranger')
    nodes.append(b)
    tip = b.create_publisher(JointState, '/tip_state', tl)
    particle = b.create_publisher(JointState, '/particle_state', tl)
    sent = []

    def on_answer(msg):
        t = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        if t >= 5000 and not sent:
            sent.append(t)
            for t_ns in (3000, 5500):
                state = stamped(JointState, t_ns)
                state.name = ['torsion', 'deflection', 'stage']
                state.position = [0.0, 0.0, 0.0]
                state.velocity = [0.0, 0.0, 0.0]
                tip.publish(state)
                bead = stamped(JointState, t_ns)
                bead.name = ['particle', 'bristle']
                bead.position = [0.0, 0.0]
                bead.velocity = [0.0, 0.0]
                particle.publish(bead)
            print('stranger sent states', flush=True)
    b.create_subscription(WrenchStamped, '/piezo_force', on_answer, 10)
elif mode == 'echo':
    a = Node('echo')
    b = Node('best_effort_stranger')
    nodes += [a, b]
    got = []
    a.create_subscription(JointState, '/tip_state', got.append, 10)
    best = QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT)
    b.create_publisher(WrenchStamped, '/piezo_force', best)
    a.create_timer(0.5, lambda: print(f'echo got {len(got)}', flush=True))
elif mode == 'twice':
    a = Node('twice_controller')
    nodes.append(a)
    pub = a.create_publisher(WrenchStamped, '/piezo_force', 10)

    def answer(tip):
        for value in (1.0e-9, 2.0e-9):
            msg = WrenchStamped()
            msg.header = tip.header
            msg.wrench.force.z = value
            pub.publish(msg)
    a.create_subscription(JointState, '/tip_state', answer, 10)

elif mode == 'inputs':
    c = Node('input_stranger')
    nodes.append(c)
    pubs = {topic: c.create_publisher(tp, topic, tl) for topic, tp in (
        ('/tip_state', JointState), ('/particle_state', JointState),
        ('/height_setpoint', PointStamped))}
    sent = set()

    def send(k):
        sent.add(k)
        t_ns = k * 1000
        tip = stamped(JointState, t_ns)
        tip.name = ['torsion', 'deflection', 'stage']
        tip.position = [1.0e-3, 1.0e-8, 0.0]
        tip.velocity = [0.0, 0.0, 0.0]
        bead = stamped(JointState, t_ns)
        bead.name = ['particle', 'bristle']
        bead.position = [0.0, 0.0]
        bead.velocity = [0.0, 0.0]
        height = stamped(PointStamped, t_ns)
        height.point.z = 1.0e-7
        for topic, msg in (('/height_setpoint', height), ('/particle_state', bead),
                           ('/tip_state', tip)):
            pubs[topic].publish(msg)
        print(f'stranger sent tick {k}', flush=True)

    def on_particle(msg):
        k = (msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec) // 1000
        # Its own messages are for ticks 50 past a hundred: they start nothing.
        if k % 100 == 0 and k + 150 not in sent and k + 150 <= n_ticks:
            send(k + 150)
    c.create_subscription(JointState, '/particle_state', on_particle, 10)

from rclpy.executors import SingleThreadedExecutor
executor = SingleThreadedExecutor()
for node in nodes:
    executor.add_node(node)
print('stranger ready', flush=True)
try:
    executor.spin()
except BaseException:  # stopped by the test (SIGINT)
    pass
"""


def _stranger(tmp_path: Path, mode: str, n_ticks: int) -> list[str]:
    script = tmp_path / 'stranger.py'
    script.write_text(STRANGER)
    return [sys.executable, str(script), mode, str(n_ticks)]


def _long_params(tmp_path: Path, push_us: int) -> Path:
    """Return the shipped parameters with a push of ``push_us`` periods (a longer run)."""
    text = DEFAULT.read_text()
    assert 'segment_durations: [20.0e-6, 40.0e-6]' in text
    path = tmp_path / 'long.yaml'
    path.write_text(text.replace('segment_durations: [20.0e-6, 40.0e-6]',
                                 f'segment_durations: [20.0e-6, {push_us}.0e-6]'))
    return path


@pytest.mark.slow
def test_stranger_answers_beforehand_change_nothing(tmp_path):
    """
    16.7: a stranger's /piezo_force stamped for the run's ticks is dropped and logged.

    Before: the plant's transient-local reader took the stranger's answers (published
    before the run) for ticks not yet reached, instead of the controller's.
    """
    params = _long_params(tmp_path, 280)
    config = load_config(params)
    n = config.scenario.n_ticks
    env = ros_test_env(93)
    out = open(tmp_path / 'stranger.log', 'w+')
    # The launcher's Fast DDS profile (announcements every 0.5 s, not 3 s): else the
    # stranger may discover the nodes only after the short run.
    profile = {'FASTDDS_DEFAULT_PROFILES_FILE': str(REPO_ROOT / 'config' / 'fastdds.xml')}
    with running(_stranger(tmp_path, 'forces', n), env | profile, stdout=out,
                 stderr=subprocess.STDOUT):
        time.sleep(1.0)  # its forces are out before the workcell starts
        run = subprocess.run([str(executable('workcell')), '--params', str(params),
                              '--bag-dir', str(tmp_path), '--name', 'run', '--quiet',
                              '--domain-id', str(run_domain(93))], env=env, cwd=REPO_ROOT,
                             capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stdout + run.stderr
    plant = (tmp_path / 'run.logs' / 'plant_node.log').read_text()
    out.seek(0)
    assert '/piezo_force: dropped a message stamped t=' in plant, out.read()
    record, _ = record_from_bag(tmp_path / 'run')
    states = np.asarray(record.state)
    embedded = np.asarray(run_embedded(config).state)
    assert states.shape == embedded.shape == (n + 1, embedded.shape[1])
    assert np.array_equal(states, embedded), np.abs(states - embedded).max(axis=0)


@pytest.mark.slow
def test_controller_ignores_past_and_off_grid_states_and_keeps_answering(tmp_path):
    """
    16.6: a stranger's /tip_state for a past tick or at no tick's stamp is logged, ignored.

    Before: either held back every later tick in the controller's inbox; it stopped
    answering without a word until the plant's watchdog ended the run (exit 3).
    """
    params = _long_params(tmp_path, 1980)  # seconds long: the stranger acts mid-run
    n = load_config(params).scenario.n_ticks
    args = ['--ros-args', '--params-file', str(params)]
    env = ros_test_env(96)
    logs = {name: open(tmp_path / f'{name}.log', 'w+') for name in ('plant', 'ctrl', 'st')}

    def read(name: str) -> str:
        logs[name].seek(0)
        return logs[name].read()
    with running(_stranger(tmp_path, 'states', n), env, stdout=logs['st'],
                 stderr=subprocess.STDOUT):
        # Its reader of the answers exists before the run starts (the run takes a second).
        wait_until(lambda: 'stranger ready' in read('st'), 60, what='the stranger')
        with running([str(executable('trajectory_node'))] + args, env,
                     stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL), \
                running([str(executable('lqr_controller'))] + args, env,
                        stdout=logs['ctrl'], stderr=subprocess.STDOUT), \
                running([str(executable('plant_node'))] + args, env, stdout=logs['plant'],
                        stderr=subprocess.STDOUT) as plant:
            rc = plant.wait(timeout=200)
    text = {name: read(name) for name in logs}
    assert rc == 0, text['plant']
    assert f'completed {n} of {n} periods' in text['plant']
    assert 'stranger sent states' in text['st']
    ctrl = text['ctrl']
    assert ('/tip_state: ignored a message stamped t=3000 ns: it is for a tick already '
            'answered') in ctrl, ctrl
    assert '/tip_state: ignored a message stamped t=5500 ns: it is on no tick' in ctrl
    assert '/particle_state: ignored a message stamped t=3000 ns' in ctrl


@pytest.mark.slow
def test_stranger_inputs_for_future_ticks_change_nothing(tmp_path):
    """
    A stranger's /tip_state, /particle_state and /height_setpoint are dropped and named.

    Sent mid-run for future ticks, with other values. Before: the controller kept any
    input for the next 1000 ticks whoever sent it and answered the stranger's tick 1250
    as soon as its inputs were there, ahead of the plant, which dropped that answer and
    got none for its own tick 1250 (watchdog, exit 3, after 1250 of 2000 periods).
    """
    params = _long_params(tmp_path, 1980)  # seconds long: the stranger acts mid-run
    config = load_config(params)
    n = config.scenario.n_ticks
    env = ros_test_env(92)
    out = open(tmp_path / 'stranger.log', 'w+')

    def stranger() -> str:
        out.seek(0)
        return out.read()
    # The launcher's Fast DDS profile (announcements every 0.5 s): the stranger must
    # discover the nodes while the run lasts.
    profile = {'FASTDDS_DEFAULT_PROFILES_FILE': str(REPO_ROOT / 'config' / 'fastdds.xml')}
    with running(_stranger(tmp_path, 'inputs', n), env | profile, stdout=out,
                 stderr=subprocess.STDOUT):
        wait_until(lambda: 'stranger ready' in stranger(), 60, what='the stranger')
        run = subprocess.run([str(executable('workcell')), '--params', str(params),
                              '--bag-dir', str(tmp_path), '--name', 'run', '--quiet',
                              '--domain-id', str(run_domain(92))], env=env, cwd=REPO_ROOT,
                             capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stdout + run.stderr
    sent = [int(line.split()[-1]) for line in stranger().splitlines()
            if line.startswith('stranger sent tick ')]
    assert len(sent) >= 5, stranger()  # it sent while the run went on
    ctrl = (tmp_path / 'run.logs' / 'controller_node.log').read_text()
    for topic in ('/tip_state', '/particle_state', '/height_setpoint'):
        line = f'{topic}: ignoring the messages of /input_stranger (publisher '
        assert ctrl.count(line) == 1, ctrl  # once, naming its node and topic
    assert 'it is not the plant (a node that publishes /tip_state and subscribes ' \
        '/piezo_force)' in ctrl
    record, _ = record_from_bag(tmp_path / 'run')
    embedded = run_embedded(config)
    for name in ('state', 'force', 'set_height'):
        got, want = np.asarray(getattr(record, name)), np.asarray(getattr(embedded, name))
        assert got.shape == want.shape and got.shape[0] in (n, n + 1), (name, got.shape)
        assert np.array_equal(got, want, equal_nan=True), (name, np.abs(got - want).max())


def test_plant_waits_for_its_peers_by_role_and_says_what_is_missing(tmp_path):
    """
    15.1 and 15.2: an echo of /tip_state is no controller; the wait names what starts one.

    Before: the plant counted subscribers of /tip_state, so the echo and the trajectory
    node made two and the run started without a controller, silently.
    """
    env = ros_test_env(94)
    plant_log = open(tmp_path / 'plant.log', 'w+')
    echo_log = open(tmp_path / 'echo.log', 'w+')
    with running([str(executable('trajectory_node'))] + PARAMS, env,
                 stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL), \
            running(_stranger(tmp_path, 'echo', 60), env, stdout=echo_log,
                    stderr=subprocess.STDOUT), \
            running([str(executable('plant_node'))] + PARAMS, env, stdout=plant_log,
                    stderr=subprocess.STDOUT) as plant:

        def text() -> str:
            plant_log.seek(0)
            return plant_log.read()
        wait_until(lambda: 'waiting (' in text(), 60, what='a waiting line')
        time.sleep(1.0)
        assert plant.poll() is None, text()
        assert 'plant ready' not in text()
        assert ('a controller (a node that publishes /piezo_force and subscribes '
                '/tip_state): start a controller, e.g. ros2 run afm_ros smc_controller'
                in text())
        assert ('/piezo_force: a publisher with incompatible QoS (RELIABILITY) will not be '
                'connected') in text()
        with running([str(executable('lqr_controller'))] + PARAMS, env,
                     stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL):
            rc = plant.wait(timeout=200)
    assert rc == 0, text()
    assert 'peers matched: controller /controller_node, trajectory node /trajectory_node' \
        in text()
    assert 'completed 60 of 60 periods' in text()


def test_two_different_answers_for_one_tick_stop_the_run(tmp_path):
    rc, text = run_plant_against(_stranger(tmp_path, 'twice', 60), ros_test_env(95), PARAMS,
                                 tmp_path / 'plant.log')
    assert rc == 4, text
    assert ('/piezo_force: two different answers for t=0 ns from the controller '
            '/twice_controller (1e-09, then 2e-09); stopping the run') in text
    assert 'Traceback' not in text


def test_controller_answers_a_new_run_after_the_last_tick_as_a_new_controller(
        tmp_path, monkeypatch):
    """
    16.6: tick 0 again mid-run is ignored; after the last tick it starts a new run.

    The new run's first command equals the first run's (the controller was reset: a pid
    with its integral carried over would answer otherwise). Before: a repeated stamp was
    never answered again.
    """
    from geometry_msgs.msg import PointStamped, WrenchStamped
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node
    from sensor_msgs.msg import JointState

    from afm_ros.model.plant import Plant
    from afm_ros.nodes import convert
    from afm_ros.nodes.qos import profile_for_topic

    params = tmp_path / 'short.yaml'
    params.write_text(DEFAULT.read_text().replace(
        'segment_durations: [20.0e-6, 40.0e-6]', 'segment_durations: [2.0e-6, 3.0e-6]'))
    config = load_config(params)
    n = config.scenario.n_ticks
    assert n == 5
    plant = Plant(config.plant)
    monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=run_domain(98))
    node = Node('plant_probe', context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    answers: list[tuple[int, float]] = []
    node.create_subscription(WrenchStamped, '/piezo_force', lambda m: answers.append(
        (convert.stamp_ns(m.header.stamp), m.wrench.force.z)), 100)
    pubs = {t: node.create_publisher(tp, t, profile_for_topic(t)) for t, tp in (
        ('/height_setpoint', PointStamped), ('/particle_state', JointState),
        ('/tip_state', JointState))}

    def send(k: int) -> None:
        t_ns = config.scenario.tick_time_ns(k)
        pubs['/height_setpoint'].publish(convert.point_msg(t_ns, 7.68e-8 + 1.0e-9))
        particle = convert.particle_state_msg(t_ns, plant.state, plant.packed)
        pubs['/particle_state'].publish(particle)
        pubs['/tip_state'].publish(convert.tip_state_msg(t_ns, plant.state, 0.0, 0.0))

    def spin_until(count: int, what: str) -> None:
        wait_until(lambda: executor.spin_once(timeout_sec=0.01) or len(answers) >= count,
                   30, what=what)

    log = open(tmp_path / 'controller.log', 'w+')
    try:
        with running([str(executable('pid_controller')), '--ros-args', '--params-file',
                      str(params)], ros_test_env(98), stdout=log, stderr=subprocess.STDOUT):
            wait_until(lambda: executor.spin_once(timeout_sec=0.01) or all(
                p.get_subscription_count() >= 1 for p in pubs.values()), 60,
                what='the controller subscribed')
            for k in range(n + 1):
                send(k)
                spin_until(k + 1, f'the answer to tick {k}')
                if k == 2:
                    send(0)  # tick 0 again mid-run: ignored
            send(0)  # after the last tick: a new run
            spin_until(n + 2, "the new run's first answer")
            time.sleep(0.3)
            executor.spin_once(timeout_sec=0.01)
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=context)
    log.seek(0)
    text = log.read()
    stamps = [t for t, _ in answers]
    assert stamps == [config.scenario.tick_time_ns(k) for k in range(n + 1)] + [0], text
    assert answers[-1] == answers[0]  # a reset controller answers as a new one
    assert len({u for _, u in answers[:n + 1]}) > 1  # its state did change over the run
    assert 'ignored a message stamped t=0 ns: it is for a tick already answered' in text
    assert 'a new run; controller reset' in text


class _Lines:
    def __init__(self) -> None:
        self.lines: list[str] = []
        self.infos: list[str] = []

    def warning(self, text: str) -> None:
        self.lines.append(text)

    def info(self, text: str) -> None:
        self.infos.append(text)


class _Graph:
    """The part of an rclpy node's graph API that InputPeers uses, set by hand."""

    def __init__(self) -> None:
        self.pubs: dict[str, list] = {}
        self.subs: dict[str, list] = {}

    @staticmethod
    def _info(node: str, gid: bytes = b''):
        return type('Info', (), {'node_name': node, 'node_namespace': '/',
                                 'endpoint_gid': list(gid)})()

    def publish(self, topic: str, node: str, gid: bytes) -> None:
        self.pubs.setdefault(topic, []).append(self._info(node, gid))

    def subscribe(self, topic: str, node: str) -> None:
        self.subs.setdefault(topic, []).append(self._info(node))

    def get_publishers_info_by_topic(self, topic: str) -> list:
        return self.pubs.get(topic, [])

    def get_subscriptions_info_by_topic(self, topic: str) -> list:
        return self.subs.get(topic, [])


def test_input_peers_take_the_peers_keep_the_unnamed_and_drop_strangers(monkeypatch):
    """
    The controller's inputs: from nodes in a peer's role alone, by publisher GID.

    A publisher discovery has not named yet waits (its messages kept, in order) and is
    taken once named as a peer, however late; a stranger is logged once, naming node and
    topic, its messages never taken, and dropped for good after IDENTIFY_TIMEOUT.
    """
    from afm_ros.nodes import peers
    now = [100.0]
    monkeypatch.setattr(peers, 'time', type('Clock', (), {'monotonic': lambda: now[0]}))
    graph, lines = _Graph(), _Lines()
    plant, player, stranger, late, anon = (bytes([i]) * 16 for i in range(1, 6))
    graph.publish('tip_state', 'plant_node', plant)
    graph.subscribe('piezo_force', 'plant_node')
    graph.publish('tip_state', 'input_stranger', stranger)
    graph.subscribe('particle_state', 'input_stranger')  # a reader, but not the role's
    graph.publish('height_setpoint', UNKNOWN_NODE, player)  # not named yet
    graph.publish('tip_state', 'late_plant', late)  # its /piezo_force reader comes late
    graph.publish('particle_state', UNKNOWN_NODE, anon)  # never named
    box = InputPeers(graph, CONTROLLER_PEERS, lines, hold=3)

    # The plant: its first message comes back from release(), the next ones at once.
    assert not box.admit('/tip_state', 0, plant, 'p0')
    assert box.release() == ['p0']
    assert box.admit('/tip_state', 1000, plant, 'p1')
    assert lines.lines == []
    # A stranger: one line naming it and the topic; never taken.
    for k in range(5):
        assert not box.admit('/tip_state', 2000 + k, stranger, f's{k}')
    assert box.release() == []
    assert len(lines.lines) == 1, lines.lines
    assert lines.lines[0] == (
        f'/tip_state: ignoring the messages of /input_stranger (publisher {stranger.hex()}, '
        'first stamped t=2000 ns): it is not the plant (a node that publishes /tip_state '
        'and subscribes /piezo_force)')
    # Not named yet: kept, the newest `hold`, until discovery names a peer's node.
    for k in range(4):
        assert not box.admit('/height_setpoint', k * 1000, player, f'h{k}')
    assert not box.admit('/tip_state', 0, late, 'l0')
    assert not box.admit('/particle_state', 0, anon, 'a0')
    now[0] += 1.0
    assert box.release() == []
    assert len(lines.lines) == 2 and '/late_plant (publisher' in lines.lines[1]  # not yet
    graph.pubs['height_setpoint'] = [graph._info('player_node', player)]
    graph.subscribe('piezo_force', 'player_node')  # a player with --answers /piezo_force
    graph.subscribe('piezo_force', 'late_plant')
    now[0] += 1.0
    assert box.release() == ['h1', 'h2', 'h3', 'l0']
    assert box.admit('/height_setpoint', 4000, player, 'h4')
    assert box.admit('/tip_state', 1000, late, 'l1')
    assert lines.infos == [
        f'/tip_state: publisher {late.hex()} of /late_plant is the plant (a node that '
        'publishes /tip_state and subscribes /piezo_force) after all (discovery named its '
        'subscription late): its 1 waiting messages are taken']
    # After IDENTIFY_TIMEOUT: the named non-peer is a stranger for good, without another
    # line; the unnamed one is logged once and still waits, never taken.
    now[0] += IDENTIFY_TIMEOUT
    assert box.release() == []
    assert set(box.identifying) == {anon} and set(box.strangers) == {stranger}
    assert len(lines.lines) == 3, lines.lines
    assert lines.lines[2] == (
        f'/particle_state: not taking the messages of publisher {anon.hex()} (first stamped '
        f't=0 ns): its node is still unknown after {IDENTIFY_TIMEOUT:g} s; they wait until '
        'discovery names the plant (a node that publishes /particle_state and subscribes '
        '/piezo_force)')
    graph.subscribe('piezo_force', 'input_stranger')  # a role taken later changes nothing
    assert not box.admit('/tip_state', 9000, stranger, 's9')
    assert not box.admit('/particle_state', 1000, anon, 'a1')
    now[0] += 1.0
    assert box.release() == []
    assert len(lines.lines) == 3, lines.lines
    # Named at last, as the plant: what it sent is taken.
    graph.pubs['particle_state'] = [graph._info('plant_node', anon)]
    now[0] += 1.0
    assert box.release() == ['a0', 'a1']
    assert box.identifying == {}
    assert not box.admit('/tip_state', 0, None, 'x')  # no GID: nothing to tell it by
    assert 'no publisher GID' in lines.lines[-1]
    # The stranger's 5 + 1, the player's oldest (past `hold`), the GID-less 1.
    assert box.dropped == 8


def test_answer_box_takes_the_peer_and_the_window_only():
    lines = _Lines()
    box = AnswerBox('/piezo_force', 'controller', RateLimitedLog(lines, interval=60.0))
    peer, other = b'\x01' * 16, b'\x02' * 16
    assert box.offer(0, 1.0, peer, (0,)) is None and box.values == {}  # nobody matched yet
    box.match([type('E', (), {'gid': peer, 'node': '/ctrl'})()])
    assert box.offer(0, 1.0, other, (0,)) is None and box.values == {}
    assert box.offer(5000, 1.0, peer, (0,)) is None and box.values == {}  # not awaited
    assert box.offer(0, 1.5, peer, (0, 1000)) is None
    assert box.offer(0, 1.5, peer, (0, 1000)) is None  # the same again: harmless
    assert box.offer(1000, 2.0, peer, (0, 1000)) is None
    assert box.values == {0: 1.5, 1000: 2.0}
    assert box.take(0) == 1.5
    assert box.offer(0, 1.5, peer, (1000,)) is None  # a repeat of the taken one
    assert 'two different answers for t=0 ns' in box.offer(0, 9.0, peer, (1000,))
    assert 'two different answers for t=1000 ns' in box.offer(1000, 3.0, peer, (1000,))
    assert 'non-finite' in box.offer(1000, float('nan'), peer, (1000,))
    assert len(box.values) <= 2
    # One line per kind within the interval; the counts keep every drop.
    assert len(lines.lines) == 3, lines.lines
    assert 'before the peers were matched' in lines.lines[0]
    assert 'not the controller matched at start-up (/ctrl)' in lines.lines[1]
    assert 'waiting for t=0 ns' in lines.lines[2]
    assert sum(box.log.counts.values()) == 3


def test_rate_limited_log_says_how_many_it_left_out(monkeypatch):
    lines = _Lines()
    log = RateLimitedLog(lines, interval=2.0)
    now = [100.0]
    from afm_ros.nodes import peers
    monkeypatch.setattr(peers, 'time', type('Clock', (), {'monotonic': lambda: now[0]}))
    for _ in range(5):
        log.warn('a', 'x')
    now[0] += 2.5
    log.warn('a', 'y')
    log.warn('b', 'z')
    assert lines.lines == ['x', 'y (4 more like it since the last line)', 'z']
    assert log.counts == {'a': 6, 'b': 1}

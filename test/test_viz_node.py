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
viz_node (a real process) beside a real workcell: markers and diagnostics of the run.

The reference is the in-process run (:func:`afm_ros.embedded.run_embedded`), which the ROS
run equals bit for bit (test_workcell): every MarkerArray stamped t_k must be
:func:`afm_ros.scene.shapes` of tick k's state, and every diagnostic value that names its
tick must be that tick's separation, force, command and saturation. The view must not
take part in the lockstep: started first, it is not taken for a peer (the plant does not
start on its subscription), and it shows the run from its first tick.

``/tf`` is checked against the model's own geometry rather than against the frames the
node was given: the TF tree composed here (quaternions to rotation matrices) must put the
tip apex where the plant's outputs say it is (y_a, z_a: Eqs. 10-12) and apex and particle
frames the model's separation h apart (|d| - R_t - R_p). These tests need ``tf2_msgs``:
every ROS install has it, and ``scripts/setup.sh`` builds it for the PyPI venv.
"""
import re
import subprocess
import sys
import threading

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
import numpy as np
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rosutil import executable, REPO_ROOT, ros_test_env, run_domain, running, wait_until
from visualization_msgs.msg import Marker, MarkerArray
import yaml

from afm_ros import scene
from afm_ros.config import load_config, read_parameters_file
from afm_ros.embedded import run_embedded
from afm_ros.model import dynamics
from afm_ros.nodes.convert import stamp_ns

pytestmark = [pytest.mark.ros, pytest.mark.slow, pytest.mark.timeout(300)]
DOMAIN = 91
SHIPPED = REPO_ROOT / 'config' / 'default.yaml'
PARAMS = ['--ros-args', '--params-file', str(SHIPPED)]
QOS = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                 durability=DurabilityPolicy.VOLATILE)


def _check_scene(array, ref, geometry, period_ns: int, n: int) -> int:
    """Check that MarkerArray ``array`` is the scene of its tick; return the tick."""
    t_ns = stamp_ns(array.markers[0].header.stamp)
    k = t_ns // period_ns
    assert k * period_ns == t_ns and 0 <= k <= n
    x = ref['state'][k]
    state = scene.SceneState(t_ns, x[dynamics.THETA], x[dynamics.Z], ref['stage'][k],
                             x[dynamics.YP])
    out = ref['outputs'][k]
    expected = {s.id: s for s in scene.shapes(geometry, state, scene.label_text(
        state, out[dynamics.O_H], out[dynamics.O_F]))}
    got = {m.id: m for m in array.markers}
    assert set(got) - {scene.MARKER_IDS['label']} == set(expected) - {
        scene.MARKER_IDS['label']}
    for mid, m in got.items():
        s = expected[mid]
        assert m.header.frame_id == 'substrate' and m.ns == 'afm_workcell'
        assert m.type == {'cube': Marker.CUBE, 'sphere': Marker.SPHERE,
                          'cylinder': Marker.CYLINDER,
                          'text': Marker.TEXT_VIEW_FACING}[s.kind]
        p, q = m.pose.position, m.pose.orientation
        assert (p.x, p.y, p.z) == pytest.approx(s.position, rel=1e-12, abs=1e-15)
        assert (q.x, q.y, q.z, q.w) == pytest.approx(s.rotation, abs=1e-15)
        assert (m.scale.x, m.scale.y, m.scale.z) == pytest.approx(s.scale, rel=1e-12)
        assert m.text == s.text
    return k


def _tf_message():
    """Return tf2_msgs' TFMessage, or fail naming where it comes from."""
    try:
        from tf2_msgs.msg import TFMessage
    except ImportError as exc:
        pytest.fail(f'tf2_msgs is not importable ({exc}): every ROS install has it; for the '
                    'PyPI venv, bash scripts/setup.sh builds it into .venv/opt/tf2_msgs '
                    '(source scripts/env.sh puts it on PYTHONPATH)')
    return TFMessage


def _rotation(q) -> np.ndarray:
    """Return the rotation matrix of unit quaternion ``q`` (x, y, z, w)."""
    x, y, z, w = q.x, q.y, q.z, q.w
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


def _in_substrate(transforms) -> dict[str, np.ndarray]:
    """Compose a TF tree rooted at ``substrate``: each child's origin in substrate [m]."""
    by_child = {t.child_frame_id: t for t in transforms}
    poses = {'substrate': (np.eye(3), np.zeros(3))}

    def pose(name):
        if name not in poses:
            t = by_child[name]
            rot, origin = pose(t.header.frame_id)
            tr = t.transform.translation
            poses[name] = (rot @ _rotation(t.transform.rotation),
                           origin + rot @ np.array([tr.x, tr.y, tr.z]))
        return poses[name]
    return {name: pose(name)[1] for name in by_child}


#: The moving frames (REP-103: x, y, z right-handed, metres), child: parent.
TF_TREE = {'stage': 'substrate', 'cantilever_base': 'stage', 'tip_apex': 'cantilever_base',
           'particle': 'substrate'}


def _check_tf(msg, ref, config, period_ns: int, n: int) -> int:
    """Check that TFMessage ``msg`` puts its tick's apex and particle where the model does."""
    stamps = {stamp_ns(t.header.stamp) for t in msg.transforms}
    assert len(stamps) == 1, stamps
    t_ns = stamps.pop()
    k = t_ns // period_ns
    assert k * period_ns == t_ns and 0 <= k <= n
    assert {t.child_frame_id: t.header.frame_id for t in msg.transforms} == TF_TREE
    at = _in_substrate(msg.transforms)
    out = ref['outputs'][k]
    # The apex: y_a, z_a of the model (substrate origin below the initial apex).
    assert at['tip_apex'][0] == 0.0
    assert at['tip_apex'][1:] == pytest.approx([out[dynamics.O_YA], out[dynamics.O_ZA]],
                                               rel=0.0, abs=1e-17)
    # The contact: apex and particle centre the model's separation h apart.
    gap = float(np.linalg.norm(at['tip_apex'] - at['particle']))
    assert gap - config.plant.tip.radius - config.plant.particle.radius == pytest.approx(
        out[dynamics.O_H], rel=0.0, abs=1e-17)
    # The stage: where the trajectory moved it.
    assert at['stage'][1] == ref['stage'][k]
    return k


def _read(path):
    with open(path, encoding='utf-8', errors='replace') as handle:
        return handle.read()


#: Ticks of the run the markers and diagnostics are checked on. The default scenario's 60
#: take ~0.2 s through the workcell: too short for a view that must discover the
#: controller's writers, which start last (once, on a loaded machine, the view saw no
#: /piezo_force of the run at all). 400 ticks give it ~1-2 s.
VIEW_TICKS = 400


@pytest.fixture(scope='module')
def long_run(tmp_path_factory):
    """Return (config, reference arrays, ROS args) of a VIEW_TICKS-tick default scenario."""
    raw = read_parameters_file(SHIPPED)
    raw['scenario']['segment_durations'] = [20.0e-6, (VIEW_TICKS - 20) * 1.0e-6]
    path = tmp_path_factory.mktemp('viz') / 'params.yaml'
    path.write_text(yaml.safe_dump({'/**': {'ros__parameters': raw}}))
    config = load_config(path)
    rec = run_embedded(config)
    ref = {'state': np.asarray(rec.state), 'stage': np.asarray(rec.stage_position),
           'outputs': np.asarray(rec.outputs), 'force': np.asarray(rec.force)}
    return config, ref, ['--ros-args', '--params-file', str(path)]


def test_markers_and_diagnostics_follow_the_run(tmp_path, long_run):
    config, ref, params = long_run
    geometry = scene.Geometry.from_params(config.plant)
    period_ns = config.scenario.tick_time_ns(1)
    n = config.scenario.n_ticks
    env = ros_test_env(DOMAIN)
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=run_domain(DOMAIN))
    tf_message = _tf_message()
    arrays: list[MarkerArray] = []
    diagnostics: list[DiagnosticArray] = []
    tfs: list = []
    statics: list = []
    lock = threading.Lock()

    def keep(store):
        def callback(msg):
            with lock:
                store.append(msg)
        return callback

    node = Node('viz_probe', context=context)
    node.create_subscription(MarkerArray, '/visualization/markers', keep(arrays), QOS)
    node.create_subscription(DiagnosticArray, '/diagnostics', keep(diagnostics), QOS)
    node.create_subscription(tf_message, '/tf', keep(tfs), QOS)
    # tf2's static profile: the one message is kept for late joiners.
    node.create_subscription(tf_message, '/tf_static', keep(statics), QoSProfile(
        depth=1, reliability=ReliabilityPolicy.RELIABLE,
        durability=DurabilityPolicy.TRANSIENT_LOCAL))
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    spinner = threading.Thread(target=executor.spin, daemon=True)
    spinner.start()
    logs = {name: tmp_path / f'{name}.log' for name in ('viz', 'plant', 'controller')}
    try:
        with running([sys.executable, '-m', 'afm_ros.nodes.viz_node', '--rate', '0']
                     + params, env, stdout=open(logs['viz'], 'w'),
                     stderr=subprocess.STDOUT), \
                running([str(executable('trajectory_node'))] + params, env,
                        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL), \
                running([str(executable('plant_node'))] + params, env,
                        stdout=open(logs['plant'], 'w'), stderr=subprocess.STDOUT) as plant:
            # Without a controller the view says that no tick came; the plant, which
            # finds its peers by role, does not take the view's /tip_state reader for one.
            wait_until(lambda: 'no tick yet: the plant waits for its peers' in
                       _read(logs['viz']), 30.0, what='viz_node to say it has no tick')
            assert plant.poll() is None
            assert 'plant ready' not in _read(logs['plant'])
            with running([str(executable('controller_node'))] + params, env,
                         stdout=open(logs['controller'], 'w'), stderr=subprocess.STDOUT):
                rc = plant.wait(timeout=180)
            assert rc == 0, _read(logs['plant'])
            # The view's last diagnostics say the run is complete (within a second).
            wait_until(lambda: any(s.message.startswith('run complete')
                                   for d in diagnostics[-3:] for s in d.status),
                       15.0, what='a "run complete" diagnostic')
    finally:
        executor.shutdown()
        node.destroy_node()
        rclpy.shutdown(context=context)
    viz_log = _read(logs['viz'])
    assert f'completed {n} of {n} periods' in _read(logs['plant'])
    assert 'tf2_msgs is not installed' not in viz_log
    assert 'viz ready: /visualization/markers, /diagnostics, /tf, /tf_static' in viz_log

    # Markers: each array is the scene of the tick it is stamped with.
    assert len(arrays) >= 5, viz_log
    seen = set()
    for array in arrays:
        seen.add(_check_scene(array, ref, geometry, period_ns, n))
    assert len(seen) == len(arrays)  # one array per tick shown, never twice
    assert min(seen) <= 5, sorted(seen)  # started first, it sees the run's beginning

    # TF: each /tf is its tick's geometry, one message per tick shown, as the markers.
    assert len(tfs) == len(arrays), (len(tfs), len(arrays))
    assert {_check_tf(msg, ref, config, period_ns, n) for msg in tfs} == seen
    # /tf_static: the particle's initial centre, which tick 0's particle frame is at.
    assert len(statics) == 1
    (fixed,) = statics[0].transforms
    assert (fixed.header.frame_id, fixed.child_frame_id) == ('substrate', 'particle_initial')
    assert stamp_ns(fixed.header.stamp) == 0
    tr = fixed.transform.translation
    start = ref['state'][0][dynamics.YP]
    assert (tr.x, tr.y - start, tr.z) == pytest.approx(
        (0.0, geometry.d_set, config.plant.particle.radius), rel=1e-15, abs=1e-30)

    # Diagnostics: every value that names its tick is that tick's.
    limit = config.controller.saturation
    a0 = config.plant.interaction.interatomic_distance
    checked = {'afm_ros: controller': 0, 'afm_ros: contact': 0}
    for array in diagnostics:
        for status in array.status:
            values = {kv.key: kv.value for kv in status.values}
            if 'tick' not in values or status.name == 'afm_ros: lockstep':
                continue
            k = int(values['tick'])
            if status.name == 'afm_ros: controller':
                if k == n:
                    continue  # the controller answers t_n too; no period uses it
                u = ref['force'][k]
                assert float(values['u_N']) == u
                assert values['saturated'] == str(bool(abs(u) >= limit)).lower()
            elif status.name == 'afm_ros: contact':
                out = ref['outputs'][k]
                assert float(values['separation']) == out[dynamics.O_H]
                assert float(values['normal_force']) == out[dynamics.O_F]
                assert values['in_contact'] == str(bool(out[dynamics.O_H] < a0)).lower()
            checked[status.name] += 1
    assert min(checked.values()) >= 5, checked
    lockstep = [s for d in diagnostics for s in d.status if s.name == 'afm_ros: lockstep']
    last = {kv.key: kv.value for kv in lockstep[-1].values}
    assert last['tick'] == str(n) and lockstep[-1].level == DiagnosticStatus.OK
    assert float(last['watchdog_timeout_s']) == config.workcell.watchdog_timeout
    rates = [float(kv.value) for s in lockstep for kv in s.values if kv.key == 'tick_rate_hz']
    assert max(rates) > 0.0


def test_workcell_viz_records_the_views_topics_in_the_bag(tmp_path, shipped_reference):
    """``workcell --viz``: the view's markers and diagnostics are in the bag from tick 0."""
    from afm_ros.bag.decode import decode
    from afm_ros.bag.reader import bag_info
    config, ref = shipped_reference
    period_ns = config.scenario.tick_time_ns(1)
    env = ros_test_env(DOMAIN)
    result = subprocess.run(
        [str(executable('workcell')), '--viz', '--bag-dir', str(tmp_path), '--name', 'run',
         '--quiet', '--no-report', '--domain-id', env['ROS_DOMAIN_ID']],
        env=env, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stdout + result.stderr
    bag = tmp_path / 'run'
    counts = {name: t.message_count for name, t in bag_info(bag).topics.items()}
    # Every contract topic as without --viz, plus the view's (throttled: not every tick).
    assert counts['/tip_state'] == config.scenario.n_ticks + 1
    assert counts['/visualization/markers'] >= 1 and counts['/diagnostics'] >= 1, counts
    geometry = scene.Geometry.from_params(config.plant)
    shown = [_check_scene(array, ref, geometry, period_ns, config.scenario.n_ticks)
             for _, array, _ in decode(bag, ('/visualization/markers',))]
    # From the run's beginning: the recorder subscribed the contract's topics, which the
    # plant waits for, only once the view's were matched (recorder_node --wait-for), so it
    # has every marker array the view sent, from its first. (Which tick that is depends on
    # the phase of the view's 30 Hz reads against the tick rate: 0-7 were seen here.)
    viz_log = (tmp_path / 'run.logs' / 'viz_node.log').read_text()
    sent = re.search(r'viz published \d+ views, (\d+) marker arrays, the first stamped '
                     r'(\d+) ns', viz_log)
    assert sent is not None, viz_log
    assert len(shown) == int(sent[1]), (shown, sent[0])
    assert min(shown) * period_ns == int(sent[2]), (shown, sent[0])
    names = {s.name for _, d, _ in decode(bag, ('/diagnostics',)) for s in d.status}
    assert 'afm_ros: lockstep' in names
    # /tf and /tf_static, decoded from the schemas the bag stores (tf2_msgs' definition
    # with every nested one): the same geometry as the markers, from the same ticks.
    _tf_message()
    assert counts['/tf_static'] == 1 and counts['/tf'] == len(shown), counts
    ticks = [_check_tf(msg, ref, config, period_ns, config.scenario.n_ticks)
             for _, msg, _ in decode(bag, ('/tf',))]
    assert ticks == shown
    ((_, fixed, _),) = list(decode(bag, ('/tf_static',)))
    assert [t.child_frame_id for t in fixed.transforms] == ['particle_initial']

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
The workcell's topic contract: one definition every node, the recorder and the README use.

Pure data (no ROS imports), so the contract can be read, tested and rendered without rclpy.
Types are rosidl names (``pkg/msg/Type``). All values are SI (REP-103); every message is
stamped with simulation time. Named vectors use ``sensor_msgs/JointState`` (name + position
arrays), the ROS idiom for generalized coordinates; the channel names and their units are
listed in :data:`CHANNELS`.

Lockstep handshake (README, "Topics"): at tick k the plant publishes the state
stamped t_k on ``/tip_state`` and ``/particle_state``; the controller answers with
``/piezo_force`` stamped t_k. The trajectory node publishes ``/stage_velocity`` and
``/height_setpoint`` one tick ahead (they depend on the tick alone): tick k+1 when it sees
``/tip_state`` stamped t_k. The plant integrates [t_k, t_k+1] only when it holds both
answers for t_k. ``/clock`` is informative only (its subscriptions are best effort).

Names and namespaces: every topic of the contract is *relative* (:func:`ros_name`:
``tip_state``, ``plant/substeps``, ``clock``), so a node started in a namespace
(``--ros-args -r __ns:=/cell1``, ``workcell --namespace cell1``) uses ``/cell1/tip_state``
and two workcells share a domain without seeing each other's messages. The entries below
are keyed by their *contract name*, the name in the root namespace (``/tip_state``), which
is what an un-namespaced run and every older bag hold; :func:`resolve` and
:func:`contract_name` go from one to the other. ``clock`` is relative too, against the ROS
habit of an absolute ``/clock``: each workcell is a simulation with a time of its own, and
two plants publishing one ``/clock`` would give every sim-time node two time sources. A
sim-time tool in a namespace remaps its clock there (``-r /clock:=clock``, what
:func:`namespace_args` gives the workcell's nodes).
"""
from __future__ import annotations

from dataclasses import dataclass
import importlib.util
import re

from afm_ros.model import dynamics
from afm_ros.runrecord import EXTREME_KEYS

#: QoS profiles by name: (reliability, durability, depth), as the publishers offer them.
#: ``clock``: a reliable writer serves best-effort readers (rclpy's use_sim_time
#: subscription) as well as a recorder. ``lockstep``: reliable and transient-local offered;
#: the nodes' lockstep subscriptions request reliable and volatile
#: (:func:`afm_ros.nodes.qos.subscription_profile`), which matches both, so a peer that
#: publishes with rclpy's default QoS connects. A late joiner (a controller swapped in with
#: ``ros2 run`` while the plant waits) is covered by the order of the start-up instead: no
#: node publishes a tick before its writer matched the readers it waits for
#: (:mod:`afm_ros.nodes.peers`). The depth keeps a slow recorder from losing a tick: the
#: lockstep does not wait for the recorder, so the writer's history is all that covers a
#: recorder starved of CPU (depth 100 lost 18-198 samples in 3 of ~20 long recorded runs
#: at load 5-10 on 2 cores; 1000: none in the runs since; the plant's memory grew by ~1 MB).
QOS = {
    'lockstep': ('reliable', 'transient_local', 1000),
    'stream': ('reliable', 'transient_local', 1000),
    'clock': ('reliable', 'transient_local', 1000),
}
#: The views' profiles (:data:`VIEWS`, viz_node): RViz's defaults for markers and
#: /diagnostics, tf2's for /tf and /tf_static.
VIEW_QOS = {
    'view': ('reliable', 'volatile', 10),
    'tf': ('reliable', 'volatile', 100),
    'tf_static': ('reliable', 'transient_local', 1),
}


@dataclass(frozen=True)
class Topic:
    """One topic of the contract."""

    name: str
    type: str  # noqa: A003  (the ROS interface type, as `ros2 topic type` says)
    units: str
    publisher: str
    subscribers: tuple[str, ...]
    qos: str
    description: str


TOPICS: tuple[Topic, ...] = (
    Topic('/clock', 'rosgraph_msgs/msg/Clock', 's (sim time)', 'plant_node', ('any',),
          'clock', 'Simulation time, published at every tick. Not a handshake. Offered '
          'reliable so a recorder keeps every tick; use_sim_time subscribers (best effort, '
          'depth 1) match it too. Relative like the others: one clock per workcell.'),
    Topic('/tip_state', 'sensor_msgs/msg/JointState', 'rad, m; rad/s, m/s',
          'plant_node', ('controller', 'trajectory_node', 'recorder_node'), 'lockstep',
          'Cantilever state at t_k: torsion theta, base deflection z (up), stage position '
          'y_c; velocities alike. Stamp t_k is the tick the answers must carry.'),
    Topic('/particle_state', 'sensor_msgs/msg/JointState', 'm; m/s',
          'plant_node', ('controller', 'recorder_node'), 'lockstep',
          'Particle displacement y_p and LuGre bristle deflection b_p, and their rates.'),
    Topic('/particle_pose', 'geometry_msgs/msg/PoseStamped', 'm', 'plant_node',
          ('recorder_node',), 'stream',
          'Particle centre at t_k in the frame "substrate": origin below the initial apex, '
          'y along the push, z up. Every `workcell.stream_stride`-th tick and the last.'),
    Topic('/plant/substeps', 'sensor_msgs/msg/PointCloud2', 'see SUBSTEP_COLUMNS',
          'plant_node', ('recorder_node',), 'stream',
          'Sub-period detail: the full state at every integrator step of the period that '
          'ended at the stamp, a float64 table (slips last nanoseconds; a period is 1 us).'),
    Topic('/interaction', 'sensor_msgs/msg/JointState', 'see CHANNELS', 'plant_node',
          ('recorder_node',), 'stream',
          'Interaction outputs at t_k (separation, forces, JKR depths, apex position) and '
          'their extremes over the periods since the previous sample (every '
          '`workcell.stream_stride`-th tick and the last; default: every tick).'),
    Topic('/stage_velocity', 'geometry_msgs/msg/TwistStamped', 'm/s', 'trajectory_node',
          ('plant_node', 'recorder_node'), 'lockstep',
          'Stage (cantilever base) velocity, linear.y, held over [t_k, t_k+1).'),
    Topic('/height_setpoint', 'geometry_msgs/msg/PointStamped', 'm', 'trajectory_node',
          ('controller', 'recorder_node'), 'lockstep',
          'Set height of the tip apex centre above the substrate, point.z, for tick t_k.'),
    Topic('/piezo_force', 'geometry_msgs/msg/WrenchStamped', 'N', 'controller',
          ('plant_node', 'recorder_node'), 'lockstep',
          'Control force u on the cantilever base, force.z (up), held over [t_k, t_k+1); '
          'stamped with the t_k of the state it answers.'),
    Topic('/controller/diagnostics', 'sensor_msgs/msg/JointState', 'see CHANNELS',
          'controller', ('recorder_node',), 'stream',
          'Controller internals at t_k (sliding variable, equivalent control, gains...).'),
)

#: The recorder's progress, the plant's backpressure (``workcell.record_lead``): not a topic
#: of the run (not in :data:`TOPICS`: neither recorded nor replayed) but a control topic
#: between the launcher's recorder and the plant. ``name[i]`` is a contract topic's name
#: (``/tip_state``, in any namespace), ``position[i]`` the messages of it the recorder has
#: written so far (reliable readers deliver each writer's samples in order: a count means
#: every earlier sample arrived). Published in the namespace recorded, after the wake-ups
#: that recorded something (at most every ``record_progress.PROGRESS_PERIOD``). Reliable,
#: volatile, depth :data:`PROGRESS_DEPTH`: only the newest report matters.
PROGRESS = Topic('/recorder/progress', 'sensor_msgs/msg/JointState', 'messages',
                 'recorder_node', ('plant_node',), 'progress',
                 'Messages recorded so far per contract topic (name: the contract name, '
                 'position: the count); the plant waits while it leads a count by '
                 '`workcell.record_lead` or more. Not recorded.')
PROGRESS_DEPTH = 10

#: What ``viz_node`` publishes: views of the run, not part of it (the lockstep never waits
#: for them, a replay does not replay them); ``workcell --viz`` records them in the run's
#: bag. ``visualization/markers`` is relative like the contract; ``/diagnostics`` and the
#: TF topics are absolute, by ROS convention (diagnostic aggregators and tf2 read them
#: there). The TF topics exist only where ``tf2_msgs`` is installed (:func:`view_names`).
VIEWS: tuple[Topic, ...] = (
    Topic('visualization/markers', 'visualization_msgs/msg/MarkerArray', 'm (drawn: 1 nm '
          'as 1 cm)', 'viz_node', ('RViz, Foxglove', 'recorder_node'), 'view',
          'The scene of the newest tick (substrate, particle, tip, cantilever, a label), '
          'frame "substrate", at most `--rate` times a wall second.'),
    Topic('/diagnostics', 'diagnostic_msgs/msg/DiagnosticArray', 'see docs/VISUALIZATION.md',
          'viz_node', ('rqt, Foxglove', 'recorder_node'), 'view',
          'Tick rate, watchdog margin, the control force against its saturation, contact '
          'state; with the markers. Absolute (ROS convention).'),
    Topic('/tf', 'tf2_msgs/msg/TFMessage', 'm', 'viz_node', ('RViz, Foxglove',
                                                             'recorder_node'), 'tf',
          'Moving frames (stage, tip apex, particle) in true metres. Only where tf2_msgs '
          'is installed (a ROS install; scripts/setup.sh builds it for the PyPI venv).'),
    Topic('/tf_static', 'tf2_msgs/msg/TFMessage', 'm', 'viz_node', ('RViz, Foxglove',
                                                                    'recorder_node'),
          'tf_static', 'Fixed frames, once. Only where tf2_msgs is installed.'),
)


def view_names(ns: str = '/', tf: bool | None = None) -> list[str]:
    """
    Return the full names of what ``viz_node`` publishes in namespace ``ns``.

    ``tf``: whether the TF topics are published; by default, whether ``tf2_msgs`` is
    installed (looked up, not imported), as viz_node decides.
    """
    if tf is None:
        tf = importlib.util.find_spec('tf2_msgs') is not None
    prefix = namespace(ns).rstrip('/')
    return [t.name if t.name.startswith('/') else f'{prefix}/{t.name}' for t in VIEWS
            if tf or t.type != 'tf2_msgs/msg/TFMessage']


def progress_name(ns: str = '/') -> str:
    """Return the full name of :data:`PROGRESS` in namespace ``ns`` (/cell1/recorder/progress)."""
    return namespace(ns).rstrip('/') + PROGRESS.name


#: Units of the interaction outputs and of the per-period extremes, by name.
_INTERACTION_UNITS = {
    'separation': 'm', 'normal_force': 'N', 'friction_force': 'N', 'jkr_depth_tp': 'm',
    'jkr_depth_ps': 'm', 'apex_height': 'm', 'apex_y': 'm', 'substrate_load': 'N',
    'push_force_y': 'N', 'push_force_z': 'N', 'separation_min': 'm', 'separation_max': 'm',
    'particle_velocity_max': 'm/s', 'normal_force_max': 'N',
}

#: Channel names of the JointState-typed topics, in order, with units. ``/interaction``
#: is the model's outputs (:data:`afm_ros.model.dynamics.OUTPUT_NAMES`), then the extremes
#: of the period that ended at the stamp (:data:`afm_ros.runrecord.EXTREME_KEYS`): one
#: source for those names (a new output without a unit here fails at import).
CHANNELS: dict[str, tuple[tuple[str, str], ...]] = {
    '/tip_state': (('torsion', 'rad'), ('deflection', 'm'), ('stage', 'm')),
    '/particle_state': (('particle', 'm'), ('bristle', 'm')),
    '/interaction': tuple((name, _INTERACTION_UNITS[name])
                          for name in dynamics.OUTPUT_NAMES + EXTREME_KEYS),
}

#: Columns of /plant/substeps (PointCloud2 fields, float64): time, then the plant state
#: (:data:`afm_ros.model.dynamics.STATE_NAMES`, in the state vector's order).
SUBSTEP_COLUMNS: tuple[tuple[str, str], ...] = (('t', 's'),) + tuple(
    zip(dynamics.STATE_NAMES, dynamics.STATE_UNITS))

FRAME_ID = 'substrate'


def topic(name: str) -> Topic:
    """Return the entry of ``/tip_state`` or ``tip_state``; ValueError lists the known topics."""
    key = name if name.startswith('/') else '/' + name
    for entry in TOPICS:
        if entry.name == key:
            return entry
    known = ', '.join(t.name for t in TOPICS)
    raise ValueError(f'unknown topic {name!r}; the contract has: {known}')


#: One token of a ROS name (design article "Topic and Service name mapping").
_TOKEN = re.compile(r'[A-Za-z_][A-Za-z0-9_]*')


def namespace(text: str | None) -> str:
    """
    Return the ROS namespace ``text`` as rcl writes it: ``/cell1``, ``/a/b``; ``/`` for none.

    ``cell1`` and ``/cell1/`` are accepted (a namespace is always absolute); ValueError for
    a token ROS rejects (empty, starting with a digit, other than ``[A-Za-z0-9_]``).
    """
    stripped = (text or '').strip('/')
    tokens = stripped.split('/') if stripped else []
    for token in tokens:
        if not _TOKEN.fullmatch(token):
            raise ValueError(f'namespace {text!r}: {token!r} is not a ROS name token '
                             f'(letters, digits and "_", not starting with a digit)')
    return '/' + '/'.join(tokens)


def ros_name(name: str) -> str:
    """Return the relative name a node creates contract topic ``name`` with (``tip_state``)."""
    return topic(name).name.lstrip('/')


def resolve(name: str, ns: str = '/') -> str:
    """Return the full name of contract topic ``name`` in namespace ``ns`` (/cell1/tip_state)."""
    prefix = namespace(ns).rstrip('/')
    return f'{prefix}/{ros_name(name)}'


def contract_name(full: str, ns: str = '/') -> str:
    """
    Return the contract name of the full topic name ``full`` in namespace ``ns``.

    ``/cell1/tip_state`` in ``/cell1`` is ``/tip_state``; a name that is no contract topic
    of that namespace (another node's topic, another workcell's) is returned unchanged.
    """
    prefix = namespace(ns).rstrip('/')
    if prefix and full.startswith(prefix + '/'):
        candidate = full[len(prefix):]
        if any(t.name == candidate for t in TOPICS):
            return candidate
    return full


def namespace_args(ns: str) -> list[str]:
    """
    Return the ``--ros-args`` rules that put a node into namespace ``ns`` (none for ``/``).

    ``__ns`` moves the node's relative names; the remap rules move the contract's topics of
    a node that still names them absolutely (``/tip_state:=tip_state``: the replacement is
    expanded in the node's namespace), graph look-ups by name included (rclpy remaps those,
    but for ``count_publishers``), and rclpy's own ``/clock`` subscription of a sim-time node.
    """
    ns = namespace(ns)
    if ns == '/':
        return []
    args = ['-r', f'__ns:={ns}']
    for entry in TOPICS:
        args += ['-r', f'{entry.name}:={ros_name(entry.name)}']
    return args


def channel_names(topic: str) -> tuple[str, ...]:
    """Return the channel names of the JointState topic ``topic``, in order."""
    return tuple(name for name, _ in CHANNELS[topic])


def markdown_table() -> str:
    """Return the contract as the README's topic table (test_readme.py keeps the two equal)."""
    rows = ['Names are relative: in namespace `/cell1`, `tip_state` is `/cell1/tip_state`; '
            'without one, `/tip_state` (docs: `afm_ros.topics`, "Names and namespaces").',
            '',
            '| topic | type | units | publisher | subscribers | QoS | content |',
            '|---|---|---|---|---|---|---|']
    for t in TOPICS:
        rel, dur, depth = QOS[t.qos]
        rows.append(f'| `{ros_name(t.name)}` | `{t.type}` | {t.units} | {t.publisher} | '
                    f'{", ".join(t.subscribers)} | {rel}, {dur}, depth {depth} | '
                    f'{t.description} |')
    t = PROGRESS  # the recorder's handshake with the plant: not recorded, not replayed
    rows.append(f'| `{t.name.lstrip("/")}` | `{t.type}` | {t.units} | {t.publisher} | '
                f'{", ".join(t.subscribers)} | reliable, volatile, depth {PROGRESS_DEPTH} | '
                f'{t.description} |')
    for t in VIEWS:  # viz_node's (workcell --viz): recorded, not part of the lockstep
        rel, dur, depth = VIEW_QOS[t.qos]
        rows.append(f'| `{t.name}` | `{t.type}` | {t.units} | {t.publisher} | '
                    f'{", ".join(t.subscribers)} | {rel}, {dur}, depth {depth} | '
                    f'{t.description} |')
    rows.append('')
    rows.append('Channels of the `sensor_msgs/JointState` topics (`name[i]` and '
                '`position[i]`; `velocity[i]` is the rate where given):')
    rows.append('')
    for name, channels in CHANNELS.items():
        listed = ', '.join(f'`{c}` [{u}]' for c, u in channels)
        rows.append(f'- `{ros_name(name)}`: {listed}')
    listed = ', '.join(f'`{c}` [{u}]' for c, u in SUBSTEP_COLUMNS)
    rows.append(f'- `plant/substeps` (PointCloud2 float64 fields, one point per step): '
                f'{listed}')
    return '\n'.join(rows)

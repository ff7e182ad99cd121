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
plant_node: owns the plant state and integrates it one control period at a time.

Lockstep (afm_ros/topics.py): publish the state stamped t_k, wait for /piezo_force and
/stage_velocity stamped t_k, integrate [t_k, t_k+1], repeat. A watchdog ends the run with
a clear error when an answer does not arrive within ``workcell.watchdog_timeout``.

Peers (:mod:`afm_ros.nodes.peers`): at start-up the plant waits, logging what is missing
every :data:`STATUS_INTERVAL` s, for one controller (the node that publishes
/piezo_force and subscribes /tip_state) and one trajectory node (publishes
/stage_velocity, subscribes /tip_state), and then takes answers only from their
publishers (by GID) and only for the ticks awaited; anything else is logged and dropped.

Only the tick (``/particle_state``, ``/tip_state``) is published from the lockstep loop;
the stream topics of t_k go out from a worker thread (:mod:`afm_ros.nodes.background`)
while the next period is integrated (composed: inline, before it; ``inline_streams``).
``/plant/substeps`` (every integrator step of period
k, stamped t_k+1) goes out only for the periods ``workcell.keeps_substeps`` keeps (the
``workcell.substeps`` policy). ``/particle_pose`` and ``/interaction`` go out at the ticks
k with ``k % workcell.stream_stride == 0`` and at the last tick (every tick at the default
1); the extremes on ``/interaction`` then cover every period since the previous one it was
published at (:func:`merge_extremes`: the min of the minima, the max of the maxima), so no
extreme is lost. ``/clock`` and every lockstep topic go out every tick.

Backpressure (``workcell.record_lead`` W, with ``workcell.record``): the recorder reports
the messages it wrote per topic on ``recorder/progress`` (:data:`afm_ros.topics.PROGRESS`);
before publishing each tick the plant spins its executor while it has published W or more
messages of a topic beyond that count, so every sample the recorder lacks is still in the
writers' KEEP_LAST history (depth 1000) for reliability to repair, and a late repair stays
within the bag reader's reorder window. A recorder silent for ``workcell.watchdog_timeout``
s ends the run (exit 3). Without ``workcell.record`` (an outside ``ros2 bag record``), or
with W = 0, the plant does not wait.

Memory does not grow with the run's length: per tick, the node holds the answers it waits
for (the tick awaited, and the next one of /stage_velocity), the one held stream job, the
worker's bounded backlog, the publishers' KEEP_LAST histories (``afm_ros.topics.QOS``
depths) and fixed-size counters.

Status lines (logged at INFO, so they reach /rosout and the console in rcutils' format; the
launcher and the tests read their messages with :mod:`afm_ros.statuslines`): ``ready
memory ...`` when the run starts, ``progress T_NOW_NS T_END_NS`` every
:data:`PROGRESS_INTERVAL` s and at the last tick, ``completed K of N periods`` and ``exit
memory ...`` however the run ends, and ``published /clock=N ...`` (the messages per topic)
after a complete run.
"""
from __future__ import annotations

import math
import sys
import time
from typing import Callable

from geometry_msgs.msg import PoseStamped, TwistStamped, WrenchStamped
import numpy as np
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState, PointCloud2

from afm_ros.messages import interaction_values
from afm_ros.model import dynamics
from afm_ros.model.plant import IntegrationError, PeriodResult, Plant, warm_up
from afm_ros.nodes.background import BackgroundPublisher, memory_line, reset_peak_memory
from afm_ros.nodes.convert import (
    clock_cdr,
    codec,
    joint_state_cdr,
    particle_state_cdr,
    pose_cdr,
    stamp_ns,
    substeps_msg,
    tip_state_cdr,
)
from afm_ros.nodes.parameters import node_config
from afm_ros.nodes.peers import (
    PlantPeers,
    publisher_gid,
    RateLimitedLog,
    recorder_of,
    subscribe_with_info,
)
from afm_ros.nodes.qos import incompatible_qos_events, profile_for_topic, subscription_profile
from afm_ros.nodes.runtime import (
    EXIT_BAD_INPUT,
    EXIT_FAILURE,
    EXIT_OK,
    EXIT_WATCHDOG,
    flush_publishers,
    NodeExit,
    run_node,
    spin_once,
    StopRequested,
)
from afm_ros.timing import LoopTimes
from afm_ros.topics import PROGRESS, PROGRESS_DEPTH, ros_name

#: The lockstep topics the loop itself publishes; the others are stream topics.
TICK_TOPICS = ('/particle_state', '/tip_state')
#: Seconds a thread may hold the GIL while another waits for it (CPython's default 5 ms).
#: The lockstep thread needs the GIL between kernel calls; with the default it could wait
#: for the stream worker's slice. Measured over 4 paired 440-tick runs: physics 1.79 vs
#: 2.22, 1.75 vs 1.94, 1.67 vs 1.83, 1.52 vs 1.58 s (this value vs the default).
GIL_SWITCH_INTERVAL = 1e-4
#: Seconds of waiting for the answers after which the newest tick's stream topics are
#: released anyway (a round trip takes about a millisecond).
STREAM_HOLD = 0.01
#: Wall seconds between ``progress`` log lines (the launcher shows them; a line per
#: tick cost 0.1 ms of the lockstep thread's time, and as many log lines as ticks). Through
#: the rclpy logger a line costs ~1.5 ms (measured: 200 calls, load ~5; rclpy finds the
#: caller with ``inspect.getframeinfo``, and publishes on /rosout): at 0.1 s that was 1.5 %
#: of the lockstep's wall time, at 0.5 s it is 0.3 %.
PROGRESS_INTERVAL = 0.5
#: Wall seconds between the start-up status lines (what the plant still waits for).
STATUS_INTERVAL = 3.0
#: Ticks a peer's answers may run ahead of the tick awaited (the trajectory node publishes
#: tick k+1 on /tip_state t_k; the controller answers the tick it was sent).
AHEAD = {'/piezo_force': 0, '/stage_velocity': 1}
#: The peers' topics the recorder reports on (:data:`afm_ros.topics.PROGRESS`) that the
#: plant's backpressure covers too: each peer has published at least one message per answer
#: the plant took, less one (/controller/diagnostics follows /piezo_force).
RECORDED_PEERS = ('/piezo_force', '/controller/diagnostics', '/stage_velocity',
                  '/height_setpoint')
#: The relative name of the recorder's progress (in a namespace: its topic).
PROGRESS_TOPIC = PROGRESS.name.lstrip('/')
#: The extremes (``PeriodResult.extremes``) that are minima; the others are maxima.
MIN_EXTREMES = frozenset({'separation_min'})


def merge_extremes(since: dict[str, float] | None, extremes: dict[str, float]
                   ) -> dict[str, float]:
    """
    Return the extremes over the periods of ``since`` and one more period's ``extremes``.

    ``since`` None: no period yet, ``extremes`` itself (the same object: one period's
    extremes are published as they are, bit for bit). Otherwise a new mapping: the min of
    the minima (:data:`MIN_EXTREMES`), the max of the maxima.
    """
    if since is None:
        return extremes
    return {key: (min if key in MIN_EXTREMES else max)(since[key], value)
            for key, value in extremes.items()}


def streams_tick(k: int, stride: int, n_ticks: int) -> bool:
    """Whether tick ``k`` publishes ``/particle_pose`` and ``/interaction``."""
    return k % stride == 0 or k == n_ticks


class PlantNode:
    """The plant's ROS edge: publishers, answer buffers, the lockstep loop."""

    def __init__(self, node: Node, inline_streams: bool = False) -> None:
        self.node = node
        self.config = node_config(node)
        self.plant = Plant(self.config.plant)
        self.period = self.config.scenario.control_period
        self.peers = PlantPeers(node, RateLimitedLog(node.get_logger()))
        # Relative names (topics.ros_name): in a namespace they are its topics.
        self.pubs = {name: node.create_publisher(tp, ros_name(name), profile_for_topic(name),
                                                 event_callbacks=self._qos_events(name, True))
                     for name, tp in (('/clock', Clock), ('/tip_state', JointState),
                                      ('/particle_state', JointState),
                                      ('/particle_pose', PoseStamped),
                                      ('/plant/substeps', PointCloud2),
                                      ('/interaction', JointState))}
        self.answers = self.peers.answers
        self.forces = self.answers['/piezo_force'].values
        self.velocities = self.answers['/stage_velocity'].values
        subscribe_with_info(node, WrenchStamped, ros_name('/piezo_force'), self._on_force,
                            subscription_profile('/piezo_force'), codec('/piezo_force'),
                            event_callbacks=self._qos_events('/piezo_force'))
        subscribe_with_info(node, TwistStamped, ros_name('/stage_velocity'), self._on_velocity,
                            subscription_profile('/stage_velocity'), codec('/stage_velocity'),
                            event_callbacks=self._qos_events('/stage_velocity'))
        #: The error an answer callback found, raised by the loop (callbacks cannot stop it).
        self.error: NodeExit | None = None
        self.published = dict.fromkeys(TICK_TOPICS, 0)
        self.streams = BackgroundPublisher(
            {name: pub for name, pub in self.pubs.items() if name not in TICK_TOPICS},
            name='plant_streams', threaded=not inline_streams)
        #: The stream-topic job of the newest tick, until released to the worker.
        self._held: Callable[[], list[tuple[str, object]]] | None = None
        #: The extremes of the periods since the last tick that published /interaction.
        self._since: dict[str, float] | None = None
        #: Periods integrated and published so far.
        self.completed = 0
        #: Seconds waiting, integrating and publishing, and the long waits.
        self.times = LoopTimes()
        #: Index of the tick whose answers the loop waits for (others are dropped).
        self.awaiting = 0
        #: Backpressure (``workcell.record_lead``, with ``workcell.record``): the counts
        #: each recorder (by publisher GID) reported on recorder/progress, the answers
        #: taken, and the waits for the recorder (count, seconds, longest).
        wc = self.config.workcell
        self.lead = wc.record_lead if wc.record else 0
        self.recorded: dict[bytes | None, dict[str, int]] = {}
        self.reports = 0
        self.taken = 0
        self.recorder_waits = [0, 0.0, 0.0]
        self._progress_strangers: set[bytes | None] = set()
        self._progress_sub = None
        if self.lead:
            self._progress_sub = subscribe_with_info(
                node, JointState, PROGRESS_TOPIC, self._on_progress,
                QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=PROGRESS_DEPTH,
                           reliability=ReliabilityPolicy.RELIABLE,
                           durability=DurabilityPolicy.VOLATILE))

    def _qos_events(self, topic: str, publisher: bool = False):
        def report(text: str) -> None:
            self.peers.incompatible[topic] = text
            self.node.get_logger().warning(text)
        return incompatible_qos_events(topic, report, publisher)

    def _send(self, name: str, msg) -> None:
        self.pubs[name].publish(msg)
        self.published[name] += 1

    def _on_force(self, msg: WrenchStamped, info: dict | None = None) -> None:
        self._store('/piezo_force', stamp_ns(msg.header.stamp), msg.wrench.force.z, info)

    def _on_velocity(self, msg: TwistStamped, info: dict | None = None) -> None:
        self._store('/stage_velocity', stamp_ns(msg.header.stamp), msg.twist.linear.y, info)

    def _on_progress(self, msg: JointState, info: dict | None = None) -> None:
        """
        Keep a recorder's counts; ignore another publisher's (logged once per publisher).

        Only the recorder's reports count (:func:`~afm_ros.nodes.peers.recorder_of`): a
        stranger's stale counts would hold the plant until the watchdog. A report from a
        publisher discovery has not named yet is skipped; the recorder reports again
        within 0.1 s.
        """
        gid = publisher_gid(info)
        if gid not in self.recorded:
            is_recorder, who = recorder_of(self.node, self._progress_sub.topic_name, gid)
            if not is_recorder:
                if who is not None and gid not in self._progress_strangers:
                    self._progress_strangers.add(gid)
                    self.node.get_logger().warning(
                        f'{self._progress_sub.topic_name} from {who}, not the recorder: '
                        f'ignored')
                return
        self.recorded[gid] = dict(zip(msg.name, map(int, msg.position)))
        self.reports += 1

    def _recorder_lead(self) -> tuple[int, str, int, int]:
        """
        Return the largest lead of a topic over a recorder's count: (lead, topic, sent, recorded).

        The plant's own topics count as unrecorded until reported (0 before the first
        report); the peers' topics (:data:`RECORDED_PEERS`) only where reported.
        """
        worst = (-1, '', 0, 0)
        streams = self.streams.published
        peers = max(self.taken - 1, 0)
        for counts in self.recorded.values() or ({},):
            for name, sent in (*self.published.items(), *streams.items()):
                done = counts.get(name, 0)
                if sent - done > worst[0]:
                    worst = (sent - done, name, sent, done)
            for name in RECORDED_PEERS:
                if name in counts and peers - counts[name] > worst[0]:
                    worst = (peers - counts[name], name, peers, counts[name])
        return worst

    def _wait_for_recorder(self) -> None:
        """
        Spin while a topic leads the recorder's count by ``workcell.record_lead`` or more.

        The writers keep KEEP_LAST histories (``afm_ros.topics.QOS``, depth 1000): a sample
        the recorder has not got yet (dropped in the shared-memory transport, a recorder
        starved of CPU) is repaired from that history only while the history holds it.
        Below the lead, every unacknowledged sample is still held. Spinning runs the
        composed peers too. The watchdog: ``workcell.watchdog_timeout`` s without a new
        report that moves the counts ends the run.
        """
        lead, topic, sent, done = self._recorder_lead()
        if lead < self.lead:
            return
        timeout = self.config.workcell.watchdog_timeout
        start = time.monotonic()
        deadline = start + timeout
        before = lead
        while lead >= self.lead:
            if self.error is not None:
                raise self.error
            if time.monotonic() > deadline:
                gone = self._progress_sub.get_publisher_count() == 0
                raise NodeExit(EXIT_WATCHDOG, (
                    f'watchdog: the recorder (/recorder_node, on {PROGRESS_TOPIC}) '
                    f'reported no progress within {timeout} s: {topic} published {sent}, '
                    f'recorded {done}, a lead of {lead} >= workcell.record_lead '
                    f'{self.lead}' + (' (the recorder is gone from the graph)' if gone
                                      else '')))
            spin_once(self.node, timeout_sec=0.05)
            lead, topic, sent, done = self._recorder_lead()
            if lead < before:
                deadline, before = time.monotonic() + timeout, lead
        waited = time.monotonic() - start
        stats = self.recorder_waits
        stats[0] += 1
        stats[1] += waited
        stats[2] = max(stats[2], waited)

    def _store(self, topic: str, t_ns: int, value: float, info: dict | None) -> None:
        sc = self.config.scenario
        k = self.awaiting
        allowed = tuple(sc.tick_time_ns(k + i) for i in range(AHEAD[topic] + 1)
                        if k + i <= sc.n_ticks)
        error = self.answers[topic].offer(t_ns, value, publisher_gid(info), allowed)
        if error is not None and self.error is None:
            self.error = NodeExit(EXIT_BAD_INPUT, error)

    def _publish_tick(self, k: int, last_velocity: float,
                      period: PeriodResult | None = None, keep: bool = False) -> None:
        """
        Publish tick ``k``; hold the job that builds its stream topics.

        The job captures the values now (the plant replaces, never mutates, its state
        arrays). :meth:`_release_streams` hands it to the worker when the next integration
        starts, so that it does not compete for the GIL with the wait for the answers, or
        once that wait is long (a slow peer, the watchdog): nothing computed is held back.
        ``keep``: the period's steps go out on ``/plant/substeps`` (its log was kept).
        ``period``: the result of period k-1 (None at tick 0); its extremes are merged into
        those since the last tick that published ``/interaction`` (:func:`streams_tick`).
        """
        sc, wc = self.config.scenario, self.config.workcell
        t_ns = sc.tick_time_ns(k)
        p = self.plant
        x = p.state
        # The peers answer the tick: /particle_state, then /tip_state, which completes it.
        self._send('/particle_state', particle_state_cdr(t_ns, x, p.packed))
        self._send('/tip_state', tip_state_cdr(t_ns, x, p.stage_position, last_velocity))
        # The outputs at t_ns: Plant.advance computed them with the period's result.
        out = period.outputs if period is not None else p.outputs()
        stride = wc.substep_stride
        if period is not None:
            self._since = merge_extremes(self._since, period.extremes)
        extremes = self._since
        streams = streams_tick(k, wc.stream_stride, sc.n_ticks)
        if streams:
            self._since = None
        self._held = lambda: self._streams(t_ns, x, out, stride, period, keep, streams,
                                           extremes)

    def _release_streams(self) -> None:
        if self._held is None:
            return
        job, self._held = self._held, None
        try:
            self.streams.submit(job)
        except RuntimeError as exc:
            raise NodeExit(EXIT_FAILURE, str(exc)) from None

    def _streams(self, t_ns: int, x: np.ndarray, out: np.ndarray, stride: int,
                 period: PeriodResult | None, keep: bool, streams: bool = True,
                 extremes: dict[str, float] | None = None) -> list[tuple[str, object]]:
        """
        Build the stream messages of tick ``t_ns`` (runs in the worker thread, or inline).

        ``streams`` False: only ``/clock`` and ``/plant/substeps`` (a tick between two of
        ``workcell.stream_stride``); ``extremes``: those of ``/interaction``.
        """
        msgs: list[tuple[str, object]] = [('/clock', clock_cdr(t_ns))]
        if streams:
            # Pose y = D_set + y_p: the origin is below the initial apex (topics.py).
            msgs.append(('/particle_pose', pose_cdr(t_ns, self.plant.derived.d_set + float(
                x[dynamics.YP]), self.config.plant.particle.radius)))
        if keep and period is not None:
            # Sub-period detail: slips last nanoseconds, a period is a microsecond.
            rows = np.column_stack([period.log_t[1::stride], period.log_x[1::stride]])
            msgs.append(('/plant/substeps', substeps_msg(t_ns, rows)))
        if streams:
            # t_0 has no period yet (extremes None): its extremes are the state's own values.
            values = interaction_values(out, extremes, x)
            msgs.append(('/interaction', joint_state_cdr('/interaction', t_ns, values)))
        return msgs

    def _wait_for_answers(self, k: int) -> tuple[float, float]:
        # The first answers may wait for peers still starting (discovery under load).
        wc = self.config.workcell
        t_ns = self.config.scenario.tick_time_ns(k)
        timeout = wc.startup_timeout if k == 0 else wc.watchdog_timeout
        self.awaiting = k
        start = time.monotonic()
        deadline = start + timeout
        while t_ns not in self.forces or t_ns not in self.velocities:
            if self._held is not None and time.monotonic() - start > STREAM_HOLD:
                self._release_streams()
            if self.error is not None:
                raise self.error
            if time.monotonic() > deadline:
                raise NodeExit(EXIT_WATCHDOG, self.peers.watchdog_text(t_ns, timeout))
            spin_once(self.node, timeout_sec=0.05)
        if self.error is not None:
            raise self.error
        self.taken += 1
        return (self.answers['/piezo_force'].take(t_ns),
                self.answers['/stage_velocity'].take(t_ns))

    def _wait_for_peers(self) -> None:
        """Block until :meth:`_missing_peers` is empty; log it every STATUS_INTERVAL s."""
        log = self.node.get_logger()
        timeout = self.config.workcell.startup_timeout
        start = time.monotonic()
        shown = start
        while True:
            missing = self.peers.missing(self.pubs, TICK_TOPICS, self.config.workcell.record)
            if self.lead and not self._progress_sub.get_publisher_count():
                missing.append(f'the progress of the recorder on {PROGRESS_TOPIC} '
                               f'(workcell.record_lead {self.lead})')
            if not missing:
                break
            now = time.monotonic()
            if now - start > timeout:
                raise NodeExit(EXIT_WATCHDOG, f'startup: after {timeout} s still waiting '
                               f'for: {"; ".join(missing)}')
            if now - shown >= STATUS_INTERVAL:
                log.info(f'waiting ({now - start:.0f} s of {timeout:g}) for: '
                         f'{"; ".join(missing)}')
                shown = now
            spin_once(self.node, timeout_sec=0.05)
        log.info(f'peers matched: {self.peers.names()}; answers from other publishers are '
                 f'dropped')

    def _close_streams(self) -> None:
        try:
            self.streams.close(self.config.workcell.watchdog_timeout)
        except (RuntimeError, TimeoutError) as exc:
            raise NodeExit(EXIT_FAILURE, str(exc)) from None

    def _flush(self) -> None:
        """
        Wait until every reader acknowledged what was published, at the end of the run.

        Not per tick: an acknowledgement can take a DDS heartbeat period (seconds). The
        launcher compares the bag's counts with :attr:`published` instead.
        """
        timeout = self.config.workcell.watchdog_timeout
        late = flush_publishers(self.node, timeout)
        if late:
            raise NodeExit(EXIT_WATCHDOG, f'watchdog: {", ".join(late)} not acknowledged by '
                           f'their subscribers within {timeout} s')

    def run(self) -> int:
        sc = self.config.scenario
        log = self.node.get_logger()
        sys.setswitchinterval(GIL_SWITCH_INTERVAL)
        warm_up(self.config.plant)
        self._wait_for_peers()
        log.info(f'plant ready: {sc.n_ticks} periods of {self.period:g} s')
        reset_peak_memory()  # the exit figure is then the run's own peak
        log.info(f'ready {memory_line()}')
        cpu = time.process_time()
        try:
            self._lockstep()
        except (NodeExit, StopRequested):
            # What was computed goes out before the node ends (watchdog, NaN, Ctrl-C).
            try:
                self._release_streams()
                self._close_streams()
            except NodeExit as exc:
                log.error(str(exc))
            raise
        finally:
            log.info(f'completed {self.completed} of {sc.n_ticks} periods')
            log.info(f'exit {memory_line()}')
        self._close_streams()
        # CPU of the whole process (every thread; composed: the three nodes), which the
        # machine's load moves less than the wall times.
        cpu = time.process_time() - cpu
        where = 'in parallel' if self.streams.threaded else 'inline, in publishing'
        log.info(f'lockstep loop done: {self.times.summary()} (stream topics, {where}: '
                 f'{self.streams.busy:.3f} s; process CPU {cpu:.3f} s); '
                 f'{self.times.long_waits.summary()}')
        if self.lead:
            n, total, longest = self.recorder_waits
            log.info(f'waited for the recorder {n} times, {total:.3f} s in all (longest '
                     f'{longest:.3f} s; workcell.record_lead {self.lead}, {self.reports} '
                     f'progress reports)')
        self._flush()
        published = self.published | self.streams.published
        counts = ' '.join(f'{name}={n}' for name, n in sorted(published.items()))
        log.info(f'published {counts}')
        log.info('scenario complete')
        return EXIT_OK

    def _lockstep(self) -> None:
        """Run every period, charging the wall time to :attr:`times`."""
        sc = self.config.scenario
        log = self.node.get_logger()
        last_velocity = 0.0
        self._since = None
        self._publish_tick(0, last_velocity)
        times = self.times = LoopTimes()
        shown = -math.inf  # the first period is shown, then one line per PROGRESS_INTERVAL
        for k in range(sc.n_ticks):
            force, velocity = self._wait_for_answers(k)
            times.charge('waiting')
            self._release_streams()  # out while the kernel runs (it releases the GIL); or inline
            if not self.streams.threaded:
                times.charge('publishing')  # inline: publishing, not physics
            # Period k = [t_k, t_k+1]: its integrator log is kept only when it is published.
            keep = self.config.workcell.keeps_substeps(k, sc)
            try:
                result = self.plant.advance(self.period, force, velocity, keep_log=keep)
            except IntegrationError as exc:
                raise NodeExit(EXIT_FAILURE, str(exc)) from None
            last_velocity = velocity
            clock = times.charge('physics')
            if self.lead:
                waits = self.recorder_waits[0]
                self._wait_for_recorder()
                if self.recorder_waits[0] != waits:
                    times.charge('waiting')
            self._publish_tick(k + 1, last_velocity, result, keep)
            self.completed = k + 1
            if k + 1 == sc.n_ticks or clock - shown >= PROGRESS_INTERVAL:
                log.info(f'progress {sc.tick_time_ns(k + 1)} {sc.tick_time_ns(sc.n_ticks)}')
                shown = clock
            times.charge('publishing')
        self.awaiting = sc.n_ticks  # the answers to the last state are expected, not used
        self._release_streams()


def main(args: list[str] | None = None) -> None:
    """Entry point of ``ros2 run afm_ros plant_node``."""
    sys.exit(run_node('plant_node', PlantNode, args))


if __name__ == '__main__':
    main()

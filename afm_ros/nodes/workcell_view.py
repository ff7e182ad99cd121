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
The newest tick of a running workcell, read without taking part in the lockstep.

:class:`WorkcellView` is what the views (``viz_node``, ``live_node``) share: best-effort,
keep-last-1 subscriptions to the workcell's topics, made once the lockstep's peers are in
the graph; callbacks that only store the newest messages, paired by stamp; and the
:class:`Status` list of ``/diagnostics`` (lockstep, controller, contact), built at the
caller's rate.
"""
from __future__ import annotations

from dataclasses import dataclass
import math
import time
from typing import Any, Callable

from geometry_msgs.msg import PointStamped, WrenchStamped
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState

from afm_ros import scene
from afm_ros.nodes import runtime
from afm_ros.nodes.convert import stamp_ns
from afm_ros.nodes.parameters import node_config
from afm_ros.nodes.runtime import spin_once
from afm_ros.topics import channel_names, ros_name

#: What the view reads: best effort, keep last 1, volatile; a reliable writer never waits
#: for such a reader, and a late one gets no history (the newest tick is all it shows).
WATCH_QOS = QoSProfile(depth=1, history=HistoryPolicy.KEEP_LAST,
                       reliability=ReliabilityPolicy.BEST_EFFORT,
                       durability=DurabilityPolicy.VOLATILE)
#: Wall seconds between two lines saying which peers the view still waits for.
WAIT_LOG_INTERVAL = 5.0
#: Particle states kept to pair with the /tip_state of the same stamp.
PAIR_WINDOW = 8


@dataclass(frozen=True)
class Status:
    """One diagnostic status: name, level ('ok', 'warn', 'error', 'stale'), values."""

    name: str
    level: str
    message: str
    values: tuple[tuple[str, str], ...]


def _keep(store: dict[int, Any], t_ns: int, msg: Any) -> None:
    """Store ``msg`` under its stamp, keeping the newest :data:`PAIR_WINDOW` stamps."""
    store[t_ns] = msg
    while len(store) > PAIR_WINDOW:
        del store[min(store)]


def _g(value: float) -> str:
    return f'{value:.17g}'  # round-trips a float64 exactly


class WorkcellView:
    """
    The newest tick of a running workcell, read without taking part in the lockstep.

    Shared by :class:`VizNode` and :mod:`afm_ros.nodes.live_node`. The callbacks only
    store the newest messages; the views are built from them at the caller's rate.
    """

    def __init__(self, node: Node,
                 forward: Callable[[str, Any], None] | None = None) -> None:
        self.node = node
        #: Called with (topic, message) for every message read (the live view's streams).
        self.forward = forward
        cfg = node_config(node)
        self.config = cfg
        self.geometry = scene.Geometry.from_params(cfg.plant)
        self.period_ns = cfg.scenario.tick_time_ns(1)
        self.n_ticks = cfg.scenario.n_ticks
        self.jkr = cfg.plant.options.jkr_feedback
        #: The newest /tip_state and /particle_state messages by stamp.
        self.tips: dict[int, Any] = {}
        self.particles: dict[int, Any] = {}
        self.interaction: Any = None
        self.force: tuple[int, float] | None = None
        self.controller: Any = None
        #: Stamp of the newest /tip_state, and the wall time it arrived.
        self.last_stamp = 0
        self.last_wall = math.nan
        #: (wall time, stamp) of the first /tip_state seen, for the mean tick rate.
        self.first: tuple[float, int] | None = None
        #: Commands seen, and those at the saturation limit.
        self.commands = 0
        self.saturated = 0
        self._shown = -1
        self._published_wall = -math.inf
        self._next_idle_log = 0.0
        self._next_pump = 0.0
        self._readers = 0
        self._own_executor = False
        self.subscribe()

    def subscribe(self) -> None:
        """
        Subscribe to the workcell's topics (best effort, keep last 1, volatile).

        At once, before or during a run: the plant finds its peers by role (a node that
        publishes /piezo_force or /stage_velocity and reads /tip_state), so a reader that
        publishes neither is never taken for one, and it waits for no reader but those.
        """
        node = self.node
        readers = [('/particle_state', JointState, self._on_particle),
                   ('/interaction', JointState, self._on_interaction),
                   ('/piezo_force', WrenchStamped, self._on_force),
                   ('/controller/diagnostics', JointState, self._on_controller),
                   ('/tip_state', JointState, self._on_tip)]
        if self.forward is not None:  # the set point only for the live streams
            readers.insert(0, ('/height_setpoint', PointStamped, None))
        for topic, tp, callback in readers:
            # Relative: a view started in a workcell's namespace watches that workcell.
            node.create_subscription(tp, ros_name(topic), self._reader(topic, callback),
                                     WATCH_QOS)
            self._readers += 1

    def pump(self, period: float) -> None:
        """
        Read what came, once every ``period`` wall seconds (0: each message as it comes).

        Between two reads the view sleeps: a keep-last-1 reader's middleware cache keeps
        only the newest sample, so the messages in between are dropped in C++ and never
        deserialized in Python, and the view's CPU scales with its rate, not the run's
        tick rate. The node spins a wait-set executor (level-triggered: a reader is ready
        once, whatever it missed); the lockstep nodes' EventsExecutor queues one event per
        arriving message, which a view that sleeps would let pile up.
        """
        if not self._own_executor:
            runtime.use_executor(self.node, SingleThreadedExecutor())
            self._own_executor = True
        if period <= 0.0:
            spin_once(self.node, timeout_sec=0.05)
            return
        now = time.monotonic()
        if now < self._next_pump:
            time.sleep(self._next_pump - now)
        self._next_pump = max(now, self._next_pump) + period
        for _ in range(self._readers + 1):  # each ready reader once, and a service
            spin_once(self.node, timeout_sec=0.0)

    def log_idle(self) -> None:
        """Say every WAIT_LOG_INTERVAL s that no tick came yet, and what starts one."""
        now = time.monotonic()
        if self.first is None and now >= self._next_idle_log:
            if self._next_idle_log > 0:
                plant = self.node.count_publishers(ros_name('/tip_state'))
                self.node.get_logger().info(
                    'no tick yet: ' + ('the plant waits for its peers' if plant else
                                       'no plant (/tip_state publisher) in the graph')
                    + '; start the workcell, e.g. ros2 run afm_ros workcell')
            self._next_idle_log = now + WAIT_LOG_INTERVAL

    def _reader(self, topic: str, store: Callable[[Any], None] | None) -> Callable[[Any], None]:
        def callback(msg: Any) -> None:
            if store is not None:
                store(msg)
            if self.forward is not None:
                self.forward(topic, msg)
        return callback

    def _on_tip(self, msg: JointState) -> None:
        t_ns = stamp_ns(msg.header.stamp)
        now = time.monotonic()
        if self.first is None or t_ns < self.last_stamp:  # a new run restarts the rate
            self.first = (now, t_ns)
        if t_ns < self.last_stamp:
            self.tips.clear()
            self.particles.clear()
            self._shown = -1
        self.last_stamp, self.last_wall = t_ns, now
        _keep(self.tips, t_ns, msg)

    def _on_particle(self, msg: JointState) -> None:
        _keep(self.particles, stamp_ns(msg.header.stamp), msg)

    def _on_interaction(self, msg: JointState) -> None:
        self.interaction = msg

    def _on_force(self, msg: WrenchStamped) -> None:
        u = float(msg.wrench.force.z)
        self.force = (stamp_ns(msg.header.stamp), u)
        self.commands += 1
        self.saturated += abs(u) >= self.config.controller.saturation

    def _on_controller(self, msg: JointState) -> None:
        self.controller = msg

    def tick(self, t_ns: int) -> int:
        """Return the tick index of stamp ``t_ns``."""
        return round(t_ns / self.period_ns)

    def due(self, period: float, read_period: float | None = None) -> bool:
        """
        Tell whether a view is due: a new tick after ``period`` s, or 1 s without one.

        ``read_period``: the interval of :meth:`pump` (default ``period``); half of it is
        slack, since the reads come once per interval, with jitter.
        """
        now = time.monotonic()
        fresh = bool(self.tips) and self.last_stamp != self._shown
        slack = 0.5 * (period if read_period is None else read_period)
        if (fresh and now - self._published_wall >= period - slack) or \
                now - self._published_wall >= 1.0:
            self._published_wall = now
            return True
        return False

    def newest(self) -> tuple[scene.SceneState, str] | None:
        """
        Return the newest tick's scene state and label, or None if there is none new.

        The newest tick for which both ``/tip_state`` and ``/particle_state`` arrived (a
        best-effort reader may lose either); a tick is returned once.
        """
        pairs = [t for t in self.tips if t in self.particles and t > self._shown]
        if not pairs:
            return None
        t_ns = max(pairs)
        inter = self.interaction_values(t_ns)
        delta = inter.get('jkr_depth_ps', 0.0) if self.jkr else 0.0
        state = scene.state_from_messages(self.tips[t_ns], self.particles[t_ns], delta)
        label = scene.label_text(state, inter['separation'], inter['normal_force']) \
            if inter else ''
        self._shown = t_ns
        return state, label

    def interaction_values(self, t_ns: int | None = None) -> dict[str, float]:
        """Return /interaction by channel name ({} if none, or not stamped ``t_ns``)."""
        msg = self.interaction
        if msg is None or (t_ns is not None and stamp_ns(msg.header.stamp) != t_ns):
            return {}
        return dict(zip(msg.name, (float(v) for v in msg.position)))

    def statuses(self) -> list[Status]:
        """Return the lockstep, controller and contact statuses of the newest values."""
        return [self._lockstep(), self._controller(), self._contact()]

    def _lockstep(self) -> Status:
        timeout = self.config.workcell.watchdog_timeout
        if self.first is None:
            return Status('afm_ros: lockstep', 'stale', 'no tick seen yet', ())
        k = self.tick(self.last_stamp)
        since = time.monotonic() - self.last_wall
        wall0, t0 = self.first
        span = self.last_wall - wall0
        rate = (self.tick(self.last_stamp) - self.tick(t0)) / span if span > 0 else 0.0
        if k >= self.n_ticks:
            level, text = 'ok', f'run complete: tick {k} of {self.n_ticks}'
        elif since > timeout:
            level, text = 'error', f'no tick for {since:.1f} s: past the watchdog ({timeout:g} s)'
        elif since > timeout / 2:
            level, text = 'warn', f'no tick for {since:.1f} s (watchdog {timeout:g} s)'
        else:
            level, text = 'ok', f'tick {k} of {self.n_ticks}, {rate:.0f} ticks/s'
        return Status('afm_ros: lockstep', level, text, (
            ('tick', str(k)), ('ticks', str(self.n_ticks)), ('sim_time_s', _g(k * self.period_ns
                                                                              * 1e-9)),
            ('tick_rate_hz', f'{rate:.3f}'), ('wall_since_last_tick_s', f'{since:.3f}'),
            ('watchdog_timeout_s', _g(timeout)),
            ('watchdog_margin_s', f'{timeout - since:.3f}')))

    def _controller(self) -> Status:
        limit = self.config.controller.saturation
        if self.force is None:
            return Status('afm_ros: controller', 'stale', 'no command seen yet', ())
        t_ns, u = self.force
        at_limit = abs(u) >= limit
        values = [('tick', str(self.tick(t_ns))), ('u_N', _g(u)), ('abs_u_N', _g(abs(u))),
                  ('saturation_N', _g(limit)), ('saturated', str(at_limit).lower()),
                  ('commands_seen', str(self.commands)),
                  ('saturated_seen', str(self.saturated))]
        msg = self.controller
        if msg is not None and stamp_ns(msg.header.stamp) == t_ns:
            values += [(f'diag.{n}', _g(float(v))) for n, v in zip(msg.name, msg.position)]
        text = (f'saturated: |u| = {abs(u):.3g} N at the limit' if at_limit
                else f'|u| = {abs(u):.3g} N ({abs(u) / limit:.0%} of the limit)')
        return Status('afm_ros: controller', 'warn' if at_limit else 'ok', text, tuple(values))

    def _contact(self) -> Status:
        msg = self.interaction
        if msg is None:
            return Status('afm_ros: contact', 'stale', 'no /interaction seen yet', ())
        t_ns = stamp_ns(msg.header.stamp)
        v = self.interaction_values()
        a0 = self.config.plant.interaction.interatomic_distance
        touching = v['separation'] < a0  # the DMT contact branch (Eq. 13)
        text = (f'in contact, F = {v["normal_force"] * 1e9:.3g} nN' if touching
                else f'free, gap {v["separation"] * 1e9:.3g} nm')
        values = [('tick', str(self.tick(t_ns))), ('in_contact', str(touching).lower())]
        values += [(name, _g(v[name])) for name in channel_names('/interaction') if name in v]
        return Status('afm_ros: contact', 'ok', text, tuple(values))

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
trajectory_node (a real process) publishes one tick ahead of the plant's state, no further.

Ticks 0 and 1 go out on the plant's ``/tip_state`` stamped t_0 (once a controller is
seen); each ``/tip_state`` stamped t_k releases tick k+1; nothing is published past the
scenario's last tick. A ``/tip_state`` from a publisher that is not the plant, or at a
stamp that is not the next tick, releases nothing. Values: the scenario's commands.
"""
import subprocess
import threading
import time

from geometry_msgs.msg import PointStamped, TwistStamped, WrenchStamped
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rosutil import executable, REPO_ROOT, ros_test_env, run_domain, running, wait_until
from sensor_msgs.msg import JointState

from afm_ros.config import load_config
from afm_ros.nodes.convert import stamp, stamp_ns
from afm_ros.nodes.qos import profile_for_topic

pytestmark = [pytest.mark.ros, pytest.mark.timeout(180)]
DOMAIN = 77
SHIPPED = REPO_ROOT / 'config' / 'default.yaml'


def test_publishes_one_tick_ahead_of_the_state_and_stops_at_the_last_tick(monkeypatch):
    scenario = load_config(SHIPPED).scenario
    n = scenario.n_ticks
    env = ros_test_env(DOMAIN)
    monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=run_domain(DOMAIN))
    got: dict[str, dict[int, float]] = {'/stage_velocity': {}, '/height_setpoint': {}}
    lock = threading.Lock()

    def keep(topic, value):
        def callback(msg):
            with lock:
                got[topic][stamp_ns(msg.header.stamp)] = value(msg)
        return callback

    def ticks(topic):
        with lock:
            return sorted(got[topic])

    node = Node('plant_probe', context=context)
    stranger = Node('stranger', context=context)  # publishes /tip_state, no plant
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    spinner = threading.Thread(target=executor.spin, daemon=True)
    try:
        node.create_subscription(TwistStamped, '/stage_velocity',
                                 keep('/stage_velocity', lambda m: m.twist.linear.y),
                                 profile_for_topic('/stage_velocity'))
        node.create_subscription(PointStamped, '/height_setpoint',
                                 keep('/height_setpoint', lambda m: m.point.z),
                                 profile_for_topic('/height_setpoint'))
        tip = node.create_publisher(JointState, '/tip_state', profile_for_topic('/tip_state'))
        # The probe is also the controller the trajectory node waits for (by its role).
        node.create_publisher(WrenchStamped, '/piezo_force', 10)
        node.create_subscription(JointState, '/tip_state', lambda msg: None, 10)
        other = stranger.create_publisher(JointState, '/tip_state', 10)
        spinner.start()

        def send_state(k, pub=tip, t_ns=None):
            msg = JointState()
            msg.header.stamp = stamp(scenario.tick_time_ns(k) if t_ns is None else t_ns)
            pub.publish(msg)

        t = [scenario.tick_time_ns(k) for k in range(n + 2)]
        with running([str(executable('trajectory_node')), '--ros-args', '--params-file',
                      str(SHIPPED)], env, stdout=subprocess.DEVNULL,
                     stderr=subprocess.DEVNULL):
            # The probe's own /tip_state reader, then the trajectory node's (it is volatile:
            # a state sent before the match would not reach it).
            wait_until(lambda: tip.get_subscription_count() >= 2, 60, what='its /tip_state')
            wait_until(lambda: other.get_subscription_count() >= 2, 30, what='the stranger')
            send_state(0, pub=other)  # not the plant: releases nothing
            time.sleep(0.5)
            assert ticks('/stage_velocity') == []
            send_state(0)
            wait_until(lambda: len(ticks('/stage_velocity')) >= 2, 30, what='ticks 0 and 1')
            send_state(5)  # a tick not next: released nothing
            send_state(0, t_ns=t[1] // 2)  # no tick's stamp
            send_state(40, pub=other)  # the stranger's far-future tick
            time.sleep(0.5)
            assert ticks('/stage_velocity') == t[:2]  # one tick ahead, no further
            for k in range(1, n + 1):
                send_state(k)
                wait_until(lambda k=k: len(ticks('/stage_velocity')) >= min(k + 2, n + 1),
                           30, what=f'tick {k + 1}')
            time.sleep(0.5)
        assert ticks('/stage_velocity') == t[:n + 1]  # nothing past the last tick
        assert ticks('/height_setpoint') == t[:n + 1]
        for k in range(n + 1):
            velocity, height, _ = scenario.command(k)
            assert got['/stage_velocity'][t[k]] == velocity
            assert got['/height_setpoint'][t[k]] == height
    finally:
        executor.shutdown()
        stranger.destroy_node()
        node.destroy_node()
        rclpy.shutdown(context=context)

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
The per-tick messages as CDR bytes (afm_ros.nodes.wire) against two independent codecs.

References: rclpy's own serializer and deserializer (rmw_fastrtps, what every ROS 2 node
of the workcell's RMW reads and writes) and mcap-ros2-support's pure-Python CDR decoder
(another implementation, from the message definitions). Every per-tick builder's bytes
must deserialize to the typed builder's message, field for field and bit for bit; bytes
that rclpy wrote must read back through the fast path; anything else of the type through
rclpy's deserializer; undecodable bytes raise an error that names the topic.
"""
import math

from geometry_msgs.msg import PoseStamped, WrenchStamped
from mcap.records import Schema
from mcap_ros2.decoder import DecoderFactory
import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState, PointCloud2

from afm_ros import messages
from afm_ros.bag import schema
from afm_ros.model import dynamics
from afm_ros.nodes import convert, wire
from afm_ros.topics import channel_names

RNG = np.random.default_rng(20261225)


def _values(n: int) -> list[float]:
    # Magnitudes of the workcell's SI values and beyond, both signs.
    return list(RNG.normal(size=n) * 10.0 ** RNG.integers(-15, 3, size=n))


def _stamp() -> int:
    return int(RNG.integers(0, 10**12))  # up to 1000 s of simulated time


def _cases():
    """(label, bytes of the fast builder, the typed builder's message), fresh values."""
    x = np.array(_values(dynamics.N_STATES))
    packed = np.abs(np.array(_values(dynamics.N_PARAMS))) + 1e-9
    yc, vc, v1, v2 = _values(4)
    t = _stamp()
    n_out = len(channel_names('/interaction'))
    out = _values(n_out)
    diag = dict(zip(('u', 'sigma', 'K_0', 'a_long_diagnostic_name'), _values(4)))
    return [
        ('tip_state', convert.tip_state_cdr(t, x, yc, vc), convert.tip_state_msg(t, x, yc, vc)),
        ('particle_state', convert.particle_state_cdr(t, x, packed),
         convert.particle_state_msg(t, x, packed)),
        ('interaction', convert.joint_state_cdr('/interaction', t, out),
         convert.joint_state('/interaction', t, out)),
        ('diagnostics', convert.diagnostics_cdr(t, diag), convert.diagnostics_msg(t, diag)),
        ('wrench', convert.wrench_cdr(t, v1), convert.wrench_msg(t, v1)),
        ('twist', convert.twist_cdr(t, v1), convert.twist_msg(t, v1)),
        ('point', convert.point_cdr(t, v1), convert.point_msg(t, v1)),
        ('pose', convert.pose_cdr(t, v1, v2), convert.pose_msg(t, v1, v2)),
        ('clock', convert.clock_cdr(t), Clock(clock=convert.stamp(t))),
    ]


def _type_name(msg) -> str:
    return f'{type(msg).__module__.split(".")[0]}/msg/{type(msg).__name__}'


def _mcap_decode(msg, data: bytes):
    name = _type_name(msg)
    text = schema.full_text(name)
    data_text = text.encode() if isinstance(text, str) else text
    decoder = DecoderFactory().decoder_for(
        'cdr', Schema(id=1, name=name, encoding='ros2msg', data=data_text))
    return decoder(data)


def _leaves(typed, other):
    """Yield (typed value, other value) of every leaf field, walking the typed message."""
    for name in typed.get_fields_and_field_types():
        want, got = getattr(typed, name), getattr(other, name)
        if hasattr(want, 'get_fields_and_field_types'):
            yield from _leaves(want, got)
        elif isinstance(want, str):
            yield want, got
        else:
            try:
                yield list(want), list(got)
            except TypeError:  # a scalar
                yield want, got


@pytest.mark.parametrize('repeat', range(5))
def test_the_fast_bytes_deserialize_to_the_typed_builders_message(repeat):
    for label, data, typed in _cases():
        back = deserialize_message(data, type(typed))
        assert back == typed, label
        # And to the bit: == compares values; repr of a float is exact.
        for want, got in _leaves(typed, back):
            assert repr(got) == repr(want), label


def test_the_fast_bytes_are_rclpys_bytes_except_its_uninitialized_padding():
    layouts = {'tip_state': convert.codec('/tip_state').layout,
               'particle_state': convert.codec('/particle_state').layout,
               'wrench': convert.codec('/piezo_force').layout,
               'twist': convert.codec('/stage_velocity').layout,
               'point': convert.codec('/height_setpoint').layout}
    for label, data, typed in _cases():
        theirs = serialize_message(typed)
        # rclpy's buffer may be longer (its size estimate aligns empty float64 sequences,
        # 4 bytes each); every byte they share is equal, or one rclpy left uninitialized
        # (alignment padding), which is zero in ours.
        assert len(theirs) - 8 <= len(data) <= len(theirs), label
        differ = [i for i in range(len(data)) if data[i] != theirs[i]]
        assert all(data[i] == 0 for i in differ), (label, differ)
        if label in layouts:
            assert layouts[label].nbytes == len(data)
            assert set(differ) <= set(layouts[label].padding), (label, differ)


def test_another_cdr_implementation_reads_the_fast_bytes():
    for label, data, typed in _cases():
        decoded = _mcap_decode(typed, data)
        for want, got in _leaves(typed, decoded):
            assert repr(got) == repr(want), label


def test_a_layout_reads_back_what_rclpy_wrote_through_the_fast_path():
    for topic in ('/tip_state', '/particle_state', '/piezo_force', '/stage_velocity',
                  '/height_setpoint'):
        codec = convert.codec(topic)
        typed = codec.layout.type()
        template = deserialize_message(convert.codec(topic).layout.pack(0, [0.0] *
                                       codec.layout.size), codec.layout.type)
        values = _values(codec.layout.size)
        t = _stamp()
        data = serialize_message(deserialize_message(codec.layout.pack(t, values),
                                                     codec.layout.type))
        assert codec.layout.unpack(data) == (t, tuple(values)), topic
        view = codec.decode(data)
        assert not isinstance(view, type(typed)), topic  # the fast path, not rclpy's
        assert messages.stamp_ns(view.header.stamp) == t
        assert view.header.frame_id == template.header.frame_id


def test_the_look_alike_reads_as_the_message_does():
    x = np.array(_values(dynamics.N_STATES))
    packed = np.abs(np.array(_values(dynamics.N_PARAMS))) + 1e-9
    tip, particle = convert.tip_state_msg(5, x, 1.5, -2.5), convert.particle_state_msg(
        5, x, packed)
    views = [convert.codec(topic).decode(serialize_message(msg))
             for topic, msg in (('/tip_state', tip), ('/particle_state', particle))]
    got_x, got_yc, got_vc = messages.state_from_msgs(*views)
    want_x, want_yc, want_vc = messages.state_from_msgs(tip, particle)
    assert np.array_equal(got_x, want_x) and (got_yc, got_vc) == (want_yc, want_vc)
    assert list(views[0].name) == list(channel_names('/tip_state'))


def test_a_non_finite_value_passes_the_wire_and_is_refused_by_the_check():
    x = np.zeros(dynamics.N_STATES)
    x[dynamics.Z] = math.nan
    view = convert.codec('/tip_state').decode(convert.tip_state_cdr(7, x, 0.0, 0.0))
    assert math.isnan(view.position[1])
    with pytest.raises(messages.MessageError, match='/tip_state at t=7 ns .*non-finite'):
        messages.check_joint_state('/tip_state', view)


def test_another_shape_of_the_type_is_read_by_rclpy():
    # An outside node's message: another frame, other joint names, an effort column.
    other = JointState(name=['torsion', 'deflection', 'stage', 'extra'],
                       position=[1.0, 2.0, 3.0, 4.0], velocity=[5.0, 6.0, 7.0, 8.0],
                       effort=[9.0])
    other.header.frame_id = 'world'
    other.header.stamp.sec, other.header.stamp.nanosec = 3, 4
    got = convert.codec('/tip_state').decode(serialize_message(other))
    assert isinstance(got, JointState) and got == other
    with pytest.raises(messages.MessageError, match='expected joints'):
        messages.check_joint_state('/tip_state', got)


def test_bytes_that_do_not_decode_raise_an_error_naming_the_topic():
    data = convert.tip_state_cdr(7, np.zeros(dynamics.N_STATES), 0.0, 0.0)
    for bad in (data[:20], b'', b'\x00\x01\x00\x00' + b'\xff' * 12):
        with pytest.raises(wire.WireError, match=r'/tip_state: a message of \d+ bytes '
                           r'does not decode as JointState'):
            convert.codec('/tip_state').decode(bad)


def test_a_layout_refuses_what_it_cannot_lay_out():
    with pytest.raises(TypeError, match='no CDR layout for a field of type'):
        wire.Layout(PointCloud2())
    with pytest.raises(TypeError, match='has no builtin_interfaces/Time'):
        wire.Layout(PoseStamped().pose)
    with pytest.raises(ValueError, match='takes 6 values, got 2'):
        convert.codec('/tip_state').layout.pack(0, [1.0, 2.0])


def test_diagnostics_with_changing_names_stay_correct_and_bounded():
    for i in range(3 * 8):
        values = {f'k{j}': float(i + j) for j in range(i % 5 + 1)}
        data = convert.diagnostics_cdr(i, values)
        assert deserialize_message(data, JointState) == convert.diagnostics_msg(i, values)
    assert len(convert._DIAGNOSTICS._layouts) <= 8


def test_every_layout_reads_its_own_bytes_back():
    """Each builder's layout (one literal or many: /clock has only the encapsulation)."""
    for label, data, typed in _cases():
        view = wire.Layout(typed).view(data)
        assert view is not None, label
        for want, got in _leaves(typed, view):
            assert repr(got) == repr(want), label


class _FakeNode:
    """What subscribe_with_info uses of a node: create_subscription and get_logger."""

    def __init__(self):
        self.warnings = []
        self.subscribed = {}

    def create_subscription(self, msg_type, topic, callback, qos, raw=False, **kwargs):
        from types import SimpleNamespace
        self.subscribed = {'topic': topic, 'callback': callback, 'raw': raw}
        return SimpleNamespace(_callback_type=None)

    def get_logger(self):
        node = self

        class _Log:
            def warning(self, text, **kwargs):
                node.warnings.append((text, kwargs))
        return _Log()


def test_a_raw_subscription_hands_on_decoded_messages_and_drops_bad_bytes_with_a_warning():
    from afm_ros.nodes.peers import subscribe_with_info
    from afm_ros.nodes.qos import subscription_profile
    node, got = _FakeNode(), []
    subscribe_with_info(node, WrenchStamped, '/piezo_force', lambda msg, info: got.append(
        (msg, info)), subscription_profile('/piezo_force'), convert.codec('/piezo_force'))
    assert node.subscribed['raw'] is True
    receive = node.subscribed['callback']
    info = {'publisher_gid': {'data': [1] * 16}}
    receive((convert.wrench_cdr(42, -1.5e-9), info))  # the EventsExecutor's (msg, info)
    assert len(got) == 1 and got[0][1] is info
    assert messages.stamp_ns(got[0][0].header.stamp) == 42
    assert got[0][0].wrench.force.z == -1.5e-9
    receive(b'\x00\x01\x00\x00\x07', info)  # a stranger's garbage: logged, not handed on
    assert len(got) == 1
    assert len(node.warnings) == 1
    text, kwargs = node.warnings[0]
    assert text.startswith('dropped: /piezo_force: a message of 5 bytes does not decode')
    assert kwargs.get('throttle_duration_sec', 0) > 0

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
live_node (a real process) serves a running workcell over the Foxglove WebSocket protocol.

The client here is written from the protocol alone, independent of the server's library:
RFC 6455 framing over a plain socket, the JSON control messages (serverInfo, advertise,
subscribe) and binary message data (opcode 1, u32 subscription id, u64 log time,
payload), and a protobuf wire-format decoder driven by the FileDescriptorSet the server
advertises as a channel's schema, so protobuf messages are decoded by field name. It
connects before the run, subscribes, and every message it decodes is checked against the
in-process run (:func:`afm_ros.embedded.run_embedded`, equal to the ROS run bit for bit).
"""
import base64
import contextlib
import hashlib
import json
import os
import re
import socket
import struct
import subprocess
import sys
import threading
from typing import Any

import pytest
from rosutil import executable, REPO_ROOT, ros_test_env, running, wait_until

from afm_ros import scene
from afm_ros.model import dynamics
from afm_ros.nodes.convert import message_class
from afm_ros.topics import channel_names
from afm_ros.topics import topic as contract_topic

DOMAIN = 92
SHIPPED = REPO_ROOT / 'config' / 'default.yaml'
PARAMS = ['--ros-args', '--params-file', str(SHIPPED)]
LAYOUT = REPO_ROOT / 'config' / 'foxglove' / 'afm_workcell.json'

PROTOCOLS = ('foxglove.sdk.v1', 'foxglove.websocket.v1')
_GUID = b'258EAFA5-E914-47DA-95CA-C5AB0DC85B11'


class WebSocket:
    """A blocking RFC 6455 client: text out (masked), text and binary frames in."""

    def __init__(self, host: str, port: int, protocol: str, timeout: float = 10.0) -> None:
        self.sock = socket.create_connection((host, port), timeout=timeout)
        key = base64.b64encode(os.urandom(16))
        self.sock.sendall(
            b'GET / HTTP/1.1\r\nHost: %s:%d\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n'
            b'Sec-WebSocket-Key: %s\r\nSec-WebSocket-Version: 13\r\n'
            b'Sec-WebSocket-Protocol: %s\r\n\r\n' % (host.encode(), port, key,
                                                     protocol.encode()))
        head = b''
        while b'\r\n\r\n' not in head:
            chunk = self.sock.recv(1)
            if not chunk:
                raise ConnectionError('closed during the handshake')
            head += chunk
        lines = head.decode('latin-1').split('\r\n')
        if ' 101 ' not in lines[0]:
            raise ConnectionError(f'handshake refused: {lines[0]}')
        headers = {k.strip().lower(): v.strip() for k, _, v in
                   (line.partition(':') for line in lines[1:] if line)}
        accept = base64.b64encode(hashlib.sha1(key + _GUID).digest()).decode()
        if headers.get('sec-websocket-accept') != accept:
            raise ConnectionError('bad Sec-WebSocket-Accept')
        #: The subprotocol the server chose.
        self.protocol = headers.get('sec-websocket-protocol')

    def _exact(self, n: int) -> bytes:
        out = b''
        while len(out) < n:
            chunk = self.sock.recv(n - len(out))
            if not chunk:
                raise ConnectionError('connection closed')
            out += chunk
        return out

    def _send(self, opcode: int, payload: bytes) -> None:
        mask = os.urandom(4)
        n = len(payload)
        head = bytes([0x80 | opcode])
        if n < 126:
            head += bytes([0x80 | n])
        elif n < 1 << 16:
            head += bytes([0x80 | 126]) + struct.pack('>H', n)
        else:
            head += bytes([0x80 | 127]) + struct.pack('>Q', n)
        self.sock.sendall(head + mask + bytes(b ^ mask[i % 4] for i, b in enumerate(payload)))

    def send_json(self, value: Any) -> None:
        """Send a text frame holding ``value`` as JSON."""
        self._send(0x1, json.dumps(value).encode())

    def recv(self) -> tuple[int, bytes]:
        """Return the next data message: (1 text | 2 binary, payload); answers pings."""
        opcode, data = None, b''
        while True:
            b0, b1 = self._exact(2)
            n = b1 & 0x7F
            if n == 126:
                n = struct.unpack('>H', self._exact(2))[0]
            elif n == 127:
                n = struct.unpack('>Q', self._exact(8))[0]
            mask = self._exact(4) if b1 & 0x80 else None
            payload = self._exact(n)
            if mask:
                payload = bytes(b ^ mask[i % 4] for i, b in enumerate(payload))
            op = b0 & 0x0F
            if op == 0x9:
                self._send(0xA, payload)
                continue
            if op == 0x8:
                raise ConnectionError('server closed the connection')
            if op in (0x1, 0x2):
                opcode, data = op, payload
            elif op == 0x0:
                data += payload
            if b0 & 0x80 and opcode is not None:
                return opcode, data

    def close(self) -> None:
        self.sock.close()


# --- protobuf wire format ------------------------------------------------------------

def _varint(buf: bytes, i: int) -> tuple[int, int]:
    shift = value = 0
    while True:
        b = buf[i]
        i += 1
        value |= (b & 0x7F) << shift
        shift += 7
        if not b & 0x80:
            return value, i


def fields(buf: bytes) -> list[tuple[int, int, Any]]:
    """Return (field number, wire type, raw value) of each field of a protobuf message."""
    out = []
    i = 0
    while i < len(buf):
        key, i = _varint(buf, i)
        number, wire = key >> 3, key & 7
        if wire == 0:
            value, i = _varint(buf, i)
        elif wire == 1:
            value, i = buf[i:i + 8], i + 8
        elif wire == 2:
            n, i = _varint(buf, i)
            value, i = buf[i:i + n], i + n
        elif wire == 5:
            value, i = buf[i:i + 4], i + 4
        else:
            raise ValueError(f'unsupported wire type {wire}')
        out.append((number, wire, value))
    return out


class Descriptors:
    """Message descriptors from a FileDescriptorSet: fields by number, named."""

    def __init__(self, file_descriptor_set: bytes) -> None:
        #: Full message name ('.pkg.Name') -> {number: (name, type, type_name, repeated)}.
        self.messages: dict[str, dict[int, tuple[str, int, str, bool]]] = {}
        for number, _, file_bytes in fields(file_descriptor_set):
            if number != 1:
                continue
            parts = fields(file_bytes)
            package = next((v.decode() for n, _, v in parts if n == 2), '')
            for n, _, msg in parts:
                if n == 4:
                    self._message(f'.{package}' if package else '', msg)

    def _message(self, scope: str, msg: bytes) -> None:
        parts = fields(msg)
        name = f'{scope}.{next(v.decode() for n, _, v in parts if n == 1)}'
        table = self.messages[name] = {}
        for n, _, value in parts:
            if n == 2:  # FieldDescriptorProto: 1 name, 3 number, 4 label, 5 type, 6 type_name
                f = {k: v for k, _, v in fields(value)}
                table[f[3]] = (f[1].decode(), f[5], f.get(6, b'').decode(), f.get(4) == 3)
            elif n == 3:  # a nested message type
                self._message(name, value)

    def decode(self, message: str, buf: bytes) -> dict[str, Any]:
        """Decode ``buf`` as ``message`` ('.pkg.Name') into {field name: value}."""
        table = self.messages[message]
        out: dict[str, Any] = {}
        for number, wire, raw in fields(buf):
            if number not in table:
                continue
            name, tp, type_name, repeated = table[number]
            if tp in (1, 2) and wire == 2:  # packed doubles / floats
                fmt, size = ('<d', 8) if tp == 1 else ('<f', 4)
                values = [struct.unpack(fmt, raw[i:i + size])[0]
                          for i in range(0, len(raw), size)]
                out.setdefault(name, []).extend(values)
                continue
            if tp == 1:
                value = struct.unpack('<d', raw)[0]
            elif tp == 2:
                value = struct.unpack('<f', raw)[0]
            elif tp == 9:
                value = raw.decode()
            elif tp == 11:
                value = self.decode(type_name, raw)
            elif tp == 12:
                value = raw
            else:  # integers, bools and enums: varints
                value = raw
            if repeated:
                out.setdefault(name, []).append(value)
            else:
                out[name] = value
        return out


class FoxgloveClient:
    """Connects, reads the advertised channels, subscribes, decodes message data."""

    def __init__(self, host: str, port: int) -> None:
        self.ws = WebSocket(host, port, ', '.join(PROTOCOLS))
        self.server_info: dict[str, Any] = {}
        #: Advertised channels by topic.
        self.channels: dict[str, dict[str, Any]] = {}
        self._subscriptions: dict[int, dict[str, Any]] = {}
        self._descriptors: dict[int, Descriptors] = {}

    def _control(self, msg: dict[str, Any]) -> None:
        if msg.get('op') == 'serverInfo':
            self.server_info = msg
        elif msg.get('op') == 'advertise':
            for channel in msg['channels']:
                self.channels[channel['topic']] = channel

    def wait_for_channels(self, topics: list[str]) -> None:
        """Read control messages until every topic in ``topics`` is advertised."""
        while not all(t in self.channels for t in topics):
            opcode, data = self.ws.recv()
            if opcode == 1:
                self._control(json.loads(data))

    def subscribe(self, topics: list[str]) -> None:
        """Subscribe to ``topics`` (advertised), one subscription id each."""
        subs = []
        for i, topic in enumerate(topics, start=len(self._subscriptions) + 1):
            channel = self.channels[topic]
            self._subscriptions[i] = channel
            subs.append({'id': i, 'channelId': channel['id']})
            if channel['encoding'] == 'protobuf':
                self._descriptors[i] = Descriptors(base64.b64decode(channel['schema']))
        self.ws.send_json({'op': 'subscribe', 'subscriptions': subs})

    def next_message(self) -> tuple[str, int, Any]:
        """Return the next message data as (topic, log time ns, decoded payload)."""
        while True:
            opcode, data = self.ws.recv()
            if opcode == 1:
                self._control(json.loads(data))
                continue
            if data[0] != 0x01:  # not MessageData (e.g. time)
                continue
            sub_id, log_time = struct.unpack_from('<IQ', data, 1)
            payload = data[13:]
            channel = self._subscriptions[sub_id]
            if channel['encoding'] == 'json':
                value = json.loads(payload)
            else:
                value = self._descriptors[sub_id].decode(f'.{channel["schemaName"]}', payload)
            return channel['topic'], log_time, value

    def close(self) -> None:
        self.ws.close()


# --- the test ------------------------------------------------------------------------

TOPICS = ['/tip_state', '/interaction', '/workcell/height_error', '/visualization/scene',
          '/tf', '/diagnostics']


def _read(path) -> str:
    with open(path, encoding='utf-8', errors='replace') as handle:
        return handle.read()


def _vec(d: dict[str, float], keys: str = 'xyz') -> tuple[float, ...]:
    return tuple(d.get(k, 0.0) for k in keys)  # proto3 leaves zeros out


def _stamp_ns(ts: dict[str, int]) -> int:
    return ts.get('seconds', 0) * 1_000_000_000 + ts.get('nanos', 0)


def _scene_state(ref, k: int, period_ns: int) -> scene.SceneState:
    x = ref['state'][k]
    return scene.SceneState(k * period_ns, x[dynamics.THETA], x[dynamics.Z], ref['stage'][k],
                            x[dynamics.YP])


@pytest.mark.ros
@pytest.mark.slow
@pytest.mark.timeout(300)
def test_a_client_subscribes_during_a_run_and_decodes_each_channel(
        tmp_path, shipped_reference):
    config, ref = shipped_reference
    geometry = scene.Geometry.from_params(config.plant)
    period_ns = config.scenario.tick_time_ns(1)
    n = config.scenario.n_ticks
    env = ros_test_env(DOMAIN)
    logs = {name: tmp_path / f'{name}.log' for name in ('live', 'plant')}
    received: list[tuple[str, int, Any]] = []
    with running([sys.executable, '-m', 'afm_ros.nodes.live_node', '--port', '0', '--rate',
                  '0', '--stream-rate', '0'] + PARAMS, env, stdout=open(logs['live'], 'w'),
                 stderr=subprocess.STDOUT):
        address = re.compile(r'ws://127\.0\.0\.1:(\d+)')
        wait_until(lambda: address.search(_read(logs['live'])), 60.0,
                   what='live_node to log its address')
        client = FoxgloveClient('127.0.0.1', int(address.search(_read(logs['live']))[1]))

        def read_all():
            try:
                while True:
                    received.append(client.next_message())
            except (ConnectionError, OSError):
                return  # closed at the end of the test

        try:
            assert client.ws.protocol == 'foxglove.sdk.v1'
            client.wait_for_channels(TOPICS)
            assert client.server_info['name'] == 'afm_ros workcell'
            ch = client.channels
            assert (ch['/tip_state']['encoding'], ch['/tip_state']['schemaName']) == (
                'json', 'sensor_msgs/msg/JointState')
            assert (ch['/tf']['encoding'], ch['/tf']['schemaName']) == (
                'protobuf', 'foxglove.FrameTransforms')
            assert ch['/visualization/scene']['schemaName'] == 'foxglove.SceneUpdate'
            schema = json.loads(ch['/tip_state']['schema'])
            assert schema['properties']['position'] == {'type': 'array',
                                                        'items': {'type': 'number'}}
            client.subscribe(TOPICS)
            reader = threading.Thread(target=read_all, daemon=True)
            reader.start()
            with running([str(executable('trajectory_node'))] + PARAMS, env,
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL), \
                    running([str(executable('plant_node'))] + PARAMS, env,
                            stdout=open(logs['plant'], 'w'),
                            stderr=subprocess.STDOUT) as plant:
                # The controller last, once the view has seen the waiting plant: a run of
                # 60 ticks lasts less than participant discovery can take on a loaded
                # machine, and the plant waits only for the readers it discovered.
                wait_until(lambda: 'the plant waits for its peers' in _read(logs['live']),
                           30.0, what='live_node to see the waiting plant')
                with running([str(executable('controller_node'))] + PARAMS, env,
                             stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL):
                    rc = plant.wait(timeout=200)
            assert rc == 0, _read(logs['plant'])
            # The last tick reaches the client (or 10 s pass: then the counts below fail).
            last = {'stamp': {'sec': 0, 'nanosec': n * period_ns}}
            with contextlib.suppress(AssertionError):
                wait_until(lambda: any(t == '/tip_state' and v['header'] == {
                    **v['header'], **last} for t, _, v in list(received)), 10.0,
                    what='the last tick at the client')
        finally:
            client.close()
    assert 'completed 60 of 60 periods' in _read(logs['plant'])

    counts = {topic: sum(t == topic for t, _, _ in received) for topic in TOPICS}
    # /diagnostics goes out with each scene update and once a second when idle.
    assert min(counts.values()) >= 5, (counts, _read(logs['live']))
    stamps = [log_time for _, log_time, _ in received]
    assert stamps == sorted(stamps)  # log times: the server's wall clock, in order
    names = channel_names('/interaction')
    n_outputs = len(dynamics.OUTPUT_NAMES)
    labels = contacts = 0
    for topic, _, value in received:
        if topic == '/tip_state':
            stamp = value['header']['stamp']
            k, rest = divmod(stamp['sec'] * 1_000_000_000 + stamp['nanosec'], period_ns)
            assert rest == 0 and 0 <= k <= n
            x = ref['state'][k]
            assert value['name'] == list(channel_names('/tip_state'))
            assert value['position'] == [x[dynamics.THETA], x[dynamics.Z], ref['stage'][k]]
        elif topic == '/interaction':
            stamp = value['header']['stamp']
            k = (stamp['sec'] * 1_000_000_000 + stamp['nanosec']) // period_ns
            assert value['name'] == list(names)
            assert value['position'][:n_outputs] == list(ref['outputs'][k])
        elif topic == '/workcell/height_error':
            k = round(value['t'] * 1e9 / period_ns)
            assert value['t'] == k * period_ns * 1e-9
            apex = ref['outputs'][k][dynamics.O_ZA]
            assert value['apex_height'] == apex
            assert value['set_height'] == ref['set_height'][k]
            assert value['height_error'] == apex - ref['set_height'][k]
        elif topic == '/diagnostics':
            for status in value['status']:
                values = {kv['key']: kv['value'] for kv in status['values']}
                if status['name'] == 'afm_ros: contact' and 'tick' in values:
                    out = ref['outputs'][int(values['tick'])]
                    assert float(values['separation']) == out[dynamics.O_H]
                    assert status['level'] == 0 and status['hardware_id'] == 'afm_workcell'
                    contacts += 1
        elif topic == '/tf':
            frames = value['transforms']
            t_ns = _stamp_ns(frames[-1].get('timestamp', {}))
            k = t_ns // period_ns
            state = _scene_state(ref, k, period_ns)
            expected = scene.static_frames(geometry) + scene.frames(geometry, state)
            assert [(f['parent_frame_id'], f['child_frame_id']) for f in frames] == [
                (f.parent, f.child) for f in expected]
            for got, want in zip(frames, expected):
                assert _vec(got.get('translation', {})) == pytest.approx(
                    want.translation, rel=1e-12, abs=1e-30)
                assert _vec(got.get('rotation', {}), 'xyzw') == pytest.approx(
                    want.rotation, abs=1e-15)
        elif topic == '/visualization/scene':
            entities = {e['id']: e for e in value['entities']}
            t_ns = _stamp_ns(entities['particle'].get('timestamp', {}))
            k = t_ns // period_ns
            state = _scene_state(ref, k, period_ns)
            for shape in scene.shapes(geometry, state):
                entity = entities[shape.name]
                assert entity['frame_id'] == 'substrate'
                kind = {'sphere': 'spheres', 'cube': 'cubes', 'cylinder': 'cylinders'}[
                    shape.kind]
                (primitive,) = entity[kind]
                assert _vec(primitive['pose']['position']) == pytest.approx(
                    shape.position, rel=1e-12, abs=1e-15)
                assert _vec(primitive['pose']['orientation'], 'xyzw') == pytest.approx(
                    shape.rotation, abs=1e-15)
                assert _vec(primitive['size']) == pytest.approx(shape.scale, rel=1e-12)
            if 'label' in entities:  # present when /interaction of the tick was read
                label = entities['label']['texts'][0]['text']
                out = ref['outputs'][k]
                assert label == scene.label_text(state, out[dynamics.O_H], out[dynamics.O_F])
                labels += 1
    # Every label seen is checked above; whether one is seen at all is timing: a scene of
    # tick k goes out when /tip_state k arrives, and carries a label only if /interaction k
    # (published by the plant a period later) was already read. Unloaded, none may be: a
    # run in a fresh clone saw 0 labels (the contact statuses, read from /interaction
    # alone, always come).
    assert contacts >= 1, (labels, contacts)


# --- the shipped layout ---------------------------------------------------------------

#: What each plotted series of the layout must show: (topic, channel or None).
SERIES = {
    'height error (live) [m]': ('/workcell/height_error', None),
    'apex height [m]': ('/interaction', 'apex_height'),
    'set height [m]': ('/height_setpoint', None),
    'tip-particle force F [N]': ('/interaction', 'normal_force'),
    'push force F n_y [N]': ('/interaction', 'push_force_y'),
    'control force u [N]': ('/piezo_force', None),
    'particle y_p [m]': ('/particle_state', 'particle'),
    'stage y_c [m]': ('/tip_state', 'stage'),
    'apex y_a [m]': ('/interaction', 'apex_y'),
    'LuGre friction [N]': ('/interaction', 'friction_force'),
    'bristle b_p [m]': ('/particle_state', 'bristle'),
    'particle velocity [m/s]': ('/particle_state', 'particle'),
    'period max |velocity| [m/s]': ('/interaction', 'particle_velocity_max'),
}


def _panels(item):
    if item.get('type') == 'panel':
        yield item
    for child in item.get('items', ()):
        yield from _panels(child['content'])


def test_layout_paths_name_the_channels_their_labels_say():
    panels = list(_panels(json.loads(LAYOUT.read_text(encoding='utf-8'))['content']))
    assert sorted(p['panelType'] for p in panels) == [
        'DiagnosticsSummary', 'Plot', 'Plot', 'Plot', 'Plot', 'ThreeDee']
    plots = {p['title']: p['config']['paths'] for p in panels if p['panelType'] == 'Plot'}
    assert set(plots) == {'Height error', 'Force', 'Particle position', 'Slip detail'}
    (three,) = [p['config'] for p in panels if p['panelType'] == 'ThreeDee']
    assert three['followTf'] == three['fixedFrame'] == 'substrate'
    assert set(three['topics']) == {'/visualization/markers', '/visualization/scene'}
    path = re.compile(r'^(/[a-z_/]+?)\.([a-z_]+)(?:\[(\d+)\])?((?:\.[a-z_]+)*)$')
    labels = []
    for series in (s for paths in plots.values() for s in paths):
        labels.append(series['label'])
        want_topic, channel = SERIES[series['label']]
        name, field, index, rest = path.match(series['value']).groups()
        assert name == want_topic, series
        if name == '/workcell/height_error':
            assert field == 'height_error'
            continue
        # Every field on the path exists in the topic's ROS type (the bag's messages).
        cls = message_class(contract_topic(name).type)
        for part in [field] + rest.split('.')[1:]:
            types = cls.get_fields_and_field_types()
            assert part in types, (series, sorted(types))
            inner = types[part]
            if '/' in inner:
                package, _, type_name = inner.partition('/')
                cls = message_class(f'{package}/msg/{type_name}')
        if channel is not None:  # a JointState position/velocity index names the channel
            assert field in ('position', 'velocity') and index is not None
            assert channel_names(name)[int(index)] == channel, series
    assert sorted(labels) == sorted(SERIES)


@pytest.mark.ros
@pytest.mark.timeout(120)
def test_a_taken_port_is_refused_with_the_reason():
    with socket.socket() as taken:
        taken.bind(('127.0.0.1', 0))
        taken.listen()
        port = taken.getsockname()[1]
        result = subprocess.run(
            [sys.executable, '-m', 'afm_ros.nodes.live_node', '--port', str(port)] + PARAMS,
            env=ros_test_env(DOMAIN), capture_output=True, text=True, timeout=100)
    assert result.returncode == 2, result.stderr
    assert f'cannot serve ws://127.0.0.1:{port}' in result.stderr
    assert 'Address already in use' in result.stderr
    assert 'Traceback' not in result.stderr

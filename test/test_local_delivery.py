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
The composed process's in-process delivery without ROS: its Fast DDS profile and its queue.

The profile is checked by parsing what :func:`add_property` writes (the user's settings
kept, the property in the default participant profile, read back as Fast DDS would find
it); the queue against the order and the info rmw gives. The real-process tests are in
test_composed.py.
"""
from pathlib import Path
from types import SimpleNamespace
import xml.etree.ElementTree as ET

import pytest
from rosutil import REPO_ROOT

from afm_ros.nodes import local_delivery
from afm_ros.nodes.local_delivery import (
    add_property,
    composed_profile,
    LocalDelivery,
    ProfileError,
    PROPERTY,
    XMLNS,
)
from afm_ros.nodes.peers import publisher_gid

NS = {'d': XMLNS}


def _properties(text: str) -> dict[str, list[str]]:
    """Return the default participant profile's properties (name -> values) of ``text``."""
    root = ET.fromstring(text)
    found: dict[str, list[str]] = {}
    for participant in root.iter(f'{{{XMLNS}}}participant'):
        if participant.get('is_default_profile') != 'true':
            continue
        for prop in participant.findall('d:rtps/d:propertiesPolicy/d:properties/d:property',
                                        NS):
            found.setdefault(prop.findtext('d:name', namespaces=NS),
                             []).append(prop.findtext('d:value', namespaces=NS))
    return found


def test_shipped_profile_keeps_its_settings_and_gains_the_property():
    shipped = (REPO_ROOT / 'config' / 'fastdds.xml').read_text()
    merged = add_property(shipped)
    assert _properties(merged) == {PROPERTY: ['true']}
    root = ET.fromstring(merged)
    lease = root.find('.//d:participant/d:rtps/d:builtin/d:discovery_config/'
                      'd:leaseAnnouncement/d:nanosec', NS)
    assert lease is not None and lease.text == '500000000'
    heartbeat = root.find('.//d:data_writer/d:times/d:heartbeat_period/d:nanosec', NS)
    assert heartbeat is not None and heartbeat.text == '500000000'


def test_property_set_false_by_the_user_is_set_true_once():
    text = (f'<profiles xmlns="{XMLNS}"><participant profile_name="p" '
            'is_default_profile="true"><rtps><propertiesPolicy><properties>'
            f'<property><name>other</name><value>1</value></property>'
            f'<property><name>{PROPERTY}</name><value>false</value></property>'
            '</properties></propertiesPolicy></rtps></participant></profiles>')
    assert _properties(add_property(text)) == {'other': ['1'], PROPERTY: ['true']}


def test_a_file_without_a_default_participant_gets_one():
    text = (f'<dds xmlns="{XMLNS}"><profiles><participant profile_name="named">'
            '<rtps/></participant></profiles></dds>')
    merged = add_property(text)
    assert _properties(merged) == {PROPERTY: ['true']}
    names = [p.get('profile_name') for p in ET.fromstring(merged).iter(
        f'{{{XMLNS}}}participant')]
    assert names == ['named', 'afm_ros_composed']


@pytest.mark.parametrize('text, why', [('<dds', 'not XML'),
                                       (f'<dds xmlns="{XMLNS}"/>', 'no <profiles>')])
def test_a_profile_that_cannot_be_extended_is_named(text, why):
    with pytest.raises(ProfileError, match=why):
        add_property(text)


def test_composed_profile_says_why_it_is_off(tmp_path):
    path, why = composed_profile({'RMW_IMPLEMENTATION': 'rmw_cyclonedds_cpp'}, tmp_path)
    assert path is None and why == 'RMW_IMPLEMENTATION is rmw_cyclonedds_cpp, not Fast DDS'
    missing = tmp_path / 'mine.xml'
    path, why = composed_profile({'FASTDDS_DEFAULT_PROFILES_FILE': str(missing)}, tmp_path)
    assert path is None and why.startswith(f'FASTDDS_DEFAULT_PROFILES_FILE {missing}: ')
    missing.write_text('<dds')
    path, why = composed_profile({'FASTDDS_DEFAULT_PROFILES_FILE': str(missing)}, tmp_path)
    assert path is None and 'not XML' in why
    assert list(tmp_path.iterdir()) == [missing]  # nothing written when off


def test_composed_profile_extends_the_users_file(tmp_path):
    mine = tmp_path / 'mine.xml'
    mine.write_text((REPO_ROOT / 'config' / 'fastdds.xml').read_text())
    path, why = composed_profile({'FASTDDS_DEFAULT_PROFILES_FILE': str(mine)}, tmp_path)
    assert path is not None and Path(path).parent == tmp_path
    assert why == f'{PROPERTY} added to {mine}'
    assert _properties(Path(path).read_text()) == {PROPERTY: ['true']}
    path, why = composed_profile({}, tmp_path)  # no file: Fast DDS's defaults and it
    assert why == f'{PROPERTY} added to Fast DDS defaults'
    assert _properties(Path(path).read_text()) == {PROPERTY: ['true']}


class _Publisher:
    """What LocalPublisher uses of an rclpy publisher, with a node's graph."""

    def __init__(self, topic: str, matched: int = 1) -> None:
        self.topic_name = topic
        self.sent: list[bytes] = []
        self.matched = matched

    def publish(self, msg: bytes) -> None:
        self.sent.append(msg)

    def get_subscription_count(self) -> int:
        return self.matched


class _Node:
    def __init__(self, name: str, gids: dict[str, bytes]) -> None:
        self.name, self.gids = name, gids

    def get_name(self) -> str:
        return self.name

    def get_namespace(self) -> str:
        return '/'

    def get_publishers_info_by_topic(self, topic: str) -> list[SimpleNamespace]:
        return [SimpleNamespace(node_name=self.name, node_namespace='/',
                                endpoint_gid=list(self.gids[topic])),
                SimpleNamespace(node_name='recorder_node', node_namespace='/',
                                endpoint_gid=[9] * 16)]


def test_queue_delivers_in_order_with_the_publishers_gid_after_dds():
    delivery = LocalDelivery()
    plant = _Node('plant_node', {'/tip_state': bytes(range(16))})
    pubs = {'/tip_state': _Publisher('/tip_state'), '/clock': _Publisher('/clock')}
    raw = dict(pubs)
    delivery.serve(plant)
    delivery.wrap(plant, pubs)
    got = []
    delivery.subscribe('/tip_state', lambda msg, info: got.append(('a', msg, info)))
    delivery.subscribe('/tip_state', lambda msg, info: got.append(('b', msg, info)))
    pubs['/tip_state'].publish(b'1')
    pubs['/tip_state'].publish(b'2')
    pubs['/clock'].publish(b'c')  # no reader in process: DDS only
    assert raw['/tip_state'].sent == [b'1', b'2'] and raw['/clock'].sent == [b'c']
    assert got == []  # nothing runs inside publish
    assert delivery.drain() and not delivery.drain()
    assert [(who, msg) for who, msg, _ in got] == [('a', b'1'), ('b', b'1'), ('a', b'2'),
                                                   ('b', b'2')]
    assert {publisher_gid(info) for _, _, info in got} == {bytes(range(16))}
    assert [info['publication_sequence_number'] for _, _, info in got] == [1, 1, 2, 2]
    assert delivery.delivered == 4
    # DDS's matched reader (the recorder) plus the two in process.
    assert pubs['/tip_state'].get_subscription_count() == 3
    assert pubs['/clock'].get_subscription_count() == 1


def test_what_a_receiver_publishes_is_delivered_in_the_same_drain():
    delivery = LocalDelivery()
    node = _Node('n', {'/a': b'\x01' * 16, '/b': b'\x02' * 16})
    pubs = {'/a': _Publisher('/a'), '/b': _Publisher('/b')}
    delivery.serve(node)
    delivery.wrap(node, pubs)
    got = []
    delivery.subscribe('/a', lambda msg, info: pubs['/b'].publish(msg + b'!'))
    delivery.subscribe('/b', lambda msg, info: got.append(msg))
    pubs['/a'].publish(b'x')
    assert delivery.drain()
    assert got == [b'x!']


def test_a_dds_copy_of_a_local_message_is_recognised_and_counted():
    delivery = LocalDelivery()
    node = _Node('n', {'/a': b'\x01' * 16})
    pubs = {'/a': _Publisher('/a')}
    delivery.serve(node)
    delivery.wrap(node, pubs)
    delivery.subscribe('/a', lambda msg, info: None)
    pubs['/a'].publish(b'x')
    delivery.drain()
    assert delivery.is_local_copy('/a', b'\x01' * 16)
    assert not delivery.is_local_copy('/a', b'\x02' * 16)  # another process's writer
    assert not delivery.is_local_copy('/a', None)
    assert delivery.duplicates == 1
    assert 'did not take effect' in delivery.summary()


def test_one_delivery_per_process():
    first = local_delivery.activate()
    try:
        with pytest.raises(RuntimeError, match='already active'):
            local_delivery.activate()
        node = _Node('n', {})
        assert local_delivery.active_for(node) is None
        first.serve(node)
        assert local_delivery.active_for(node) is first
    finally:
        local_delivery.deactivate()
    assert not local_delivery.drain()

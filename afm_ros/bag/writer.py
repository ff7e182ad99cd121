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
Write a rosbag2-compatible MCAP bag folder (what ``ros2 bag record -s mcap`` writes).

Layout: ``<name>/<name>_0.mcap`` and, written on :meth:`BagWriter.close`, ``<name>/
metadata.yaml`` (``rosbag2_bagfile_information`` version 9). Inside the MCAP: profile
``ros2``; one ``ros2msg`` schema per type with the full definition text; channels with
encoding ``cdr`` and metadata ``offered_qos_profiles`` (YAML) and ``topic_type_hash``;
``log_time`` = receive time, ``publish_time`` = send time; chunked and indexed, optional
zstd; a ``rosbag2`` metadata record (``serialized_metadata``) at close.

The run configuration goes in an MCAP metadata record named :data:`CONFIG_RECORD` (key
:data:`CONFIG_KEY`, YAML text), written right after the header so that even an unfinished
bag carries it, and again in ``metadata.yaml`` ``custom_data``.

Flush policy (what survives SIGKILL): a chunk is closed and handed to the operating system
(``write`` + ``flush``, no ``fsync``) as soon as it holds :data:`DEFAULT_CHUNK_SIZE` bytes of
records, or when :meth:`BagWriter.flush_if_due` finds its oldest message older than
``max_chunk_age`` seconds, or on :meth:`BagWriter.flush`. Every closed chunk is therefore in
the file after a SIGKILL of the writing process (not after a power loss: no ``fsync``); only
the open chunk is lost. :mod:`afm_ros.bag.recover` reads those chunks back.
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
import os
from pathlib import Path
import time
from typing import Any

from mcap.writer import CompressionType, LIBRARY_IDENTIFIER, Writer
import yaml

from afm_ros.bag import BagError
from afm_ros.bag import schema as schema_text

CONFIG_RECORD = 'afm_ros_config'
CONFIG_KEY = 'config_yaml'
ROSBAG2_RECORD = 'rosbag2'
METADATA_VERSION = 9
#: Bytes of records per chunk before it is closed and written (rosbag2's default is 768 KiB;
#: smaller chunks lose less on SIGKILL and cost a few percent of file size).
DEFAULT_CHUNK_SIZE = 64 * 1024
#: Seconds a chunk may stay open while messages trickle in (see :meth:`flush_if_due`).
DEFAULT_MAX_CHUNK_AGE = 0.5
#: Per-message record overhead in a chunk: opcode, length, channel, sequence, two times.
_MESSAGE_OVERHEAD = 1 + 8 + 2 + 4 + 8 + 8
#: rmw's "infinite" duration as rosbag2 serializes it.
_INFINITE = {'sec': 9223372036, 'nsec': 854775807}
_COMPRESSION = {'none': CompressionType.NONE, 'zstd': CompressionType.ZSTD}


class _Dumper(yaml.SafeDumper):
    """Safe YAML dumper writing multi-line strings (the stored configuration) as blocks."""


def _represent_str(dumper: yaml.SafeDumper, value: str) -> yaml.Node:
    style = '|' if '\n' in value else None
    return dumper.represent_scalar('tag:yaml.org,2002:str', value, style=style)


_Dumper.add_representer(str, _represent_str)


def qos_dict(reliability: str, durability: str, depth: int,
             history: str = 'keep_last') -> dict[str, Any]:
    """Return one offered QoS profile in rosbag2's version-9 form (names, not enum values)."""
    return {
        'history': history,
        'depth': int(depth),
        'reliability': reliability,
        'durability': durability,
        'deadline': dict(_INFINITE),
        'lifespan': dict(_INFINITE),
        'liveliness': 'automatic',
        'liveliness_lease_duration': dict(_INFINITE),
        'avoid_ros_namespace_conventions': False,
    }


def parse_config(text: str, what: str) -> dict[str, Any]:
    """Parse a run configuration's YAML text; BagError naming ``what`` unless a mapping."""
    try:
        data = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise BagError(f'{what} is not valid YAML: {exc}') from None
    if not isinstance(data, dict):
        raise BagError(f'{what} is not a YAML mapping')
    return data


def config_to_yaml(config: Mapping[str, Any] | str) -> str:
    """Return the YAML text stored for a configuration (a mapping, or YAML text as is)."""
    if isinstance(config, str):
        return config
    return yaml.safe_dump(dict(config), sort_keys=False, default_flow_style=False)


@dataclass
class _Topic:
    name: str
    type: str  # noqa: A003  (rosbag2 metadata calls it "type")
    channel_id: int
    offered_qos: list[dict[str, Any]]
    type_hash: str
    count: int = 0


class BagWriter:
    """
    Write one bag folder; use as a context manager or call :meth:`close`.

    :param path: the bag folder to create (must not exist, or be an empty folder); the
        MCAP file is ``<path>/<name>_0.mcap`` with ``name`` the folder's name.
    :param compression: ``'none'`` or ``'zstd'`` (per chunk, as rosbag2's zstd presets).
    :param config: the run configuration (a mapping dumped to YAML, or YAML text), or None.
    :param chunk_size: bytes of records after which a chunk is closed and flushed.
    :param max_chunk_age: seconds after which :meth:`flush_if_due` closes an open chunk.
    :param ros_distro: written to ``metadata.yaml``; default ``$ROS_DISTRO`` or ``kilted``.
    """

    def __init__(self, path: str | os.PathLike[str], *, compression: str = 'none',
                 config: Mapping[str, Any] | str | None = None,
                 chunk_size: int = DEFAULT_CHUNK_SIZE,
                 max_chunk_age: float = DEFAULT_MAX_CHUNK_AGE,
                 ros_distro: str | None = None) -> None:
        if compression not in _COMPRESSION:
            raise BagError(f'unknown compression {compression!r}; choose from '
                           f'{", ".join(_COMPRESSION)}')
        if chunk_size <= 0:
            raise BagError(f'chunk_size must be positive, got {chunk_size}')
        self.path = Path(path)
        if self.path.exists() and (not self.path.is_dir() or any(self.path.iterdir())):
            raise BagError(f'output {self.path} already exists; choose a new bag folder')
        self.path.mkdir(parents=True, exist_ok=True)
        self.mcap_path = self.path / f'{self.path.name}_0.mcap'
        self.compression = compression
        self.chunk_size = chunk_size
        self.max_chunk_age = max_chunk_age
        self.ros_distro = ros_distro or os.environ.get('ROS_DISTRO') or 'kilted'
        self.config_yaml = None if config is None else config_to_yaml(config)
        self._topics: dict[str, _Topic] = {}
        self._schemas: dict[str, int] = {}
        self._pending_bytes = 0
        self._pending_messages = 0
        self._chunk_opened = 0.0
        self._start_ns: int | None = None
        self._end_ns: int | None = None
        #: Messages in chunks already handed to the operating system.
        self.flushed_message_count = 0
        self._closed = False
        self._file = open(self.mcap_path, 'wb')
        # The library never closes a chunk on its own (huge chunk_size): this class owns
        # the flush policy, so that every closed chunk is also flushed to the OS.
        self._mcap = Writer(self._file, chunk_size=2**62,
                            compression=_COMPRESSION[compression], enable_data_crcs=True)
        self._mcap.start(profile='ros2', library=f'afm_ros; {LIBRARY_IDENTIFIER}')
        if self.config_yaml is not None:
            self._mcap.add_metadata(CONFIG_RECORD, {CONFIG_KEY: self.config_yaml})
        self._file.flush()

    def __enter__(self) -> BagWriter:
        """Return self."""
        return self

    def __exit__(self, *exc: object) -> None:
        """Finalize the bag, also when the block raised."""
        self.close()

    @property
    def topics(self) -> dict[str, str]:
        """Return the registered topics and their types."""
        return {name: t.type for name, t in self._topics.items()}

    def add_topic(self, name: str, msgtype: str,
                  offered_qos: Sequence[Mapping[str, Any]] = (), *,
                  definition: str | None = None, type_hash: str | None = None) -> None:
        """
        Register a topic; its schema is written once per type.

        :param offered_qos: the publishers' QoS profiles in :func:`qos_dict` form.
        :param definition: full ``ros2msg`` text; default: built from the installed ``.msg``.
        :param type_hash: ``RIHS01_...``; default: from the installed ``.json``.
        """
        self._check_open()
        if name in self._topics:
            if self._topics[name].type != msgtype:
                raise BagError(f'topic {name} already registered with type '
                               f'{self._topics[name].type}, not {msgtype}')
            return
        if type_hash is None:
            type_hash = schema_text.type_hash(msgtype)
        if msgtype not in self._schemas:
            text = schema_text.full_text(msgtype) if definition is None else definition
            self._schemas[msgtype] = self._mcap.register_schema(
                msgtype, 'ros2msg', text.encode('utf-8'))
        qos = [dict(q) for q in offered_qos]
        channel_id = self._mcap.register_channel(
            name, 'cdr', self._schemas[msgtype],
            {'offered_qos_profiles': _qos_yaml(qos), 'topic_type_hash': type_hash})
        self._topics[name] = _Topic(name, msgtype, channel_id, qos, type_hash)

    def write(self, topic: str, data: bytes, log_time_ns: int, publish_time_ns: int) -> None:
        """Append one CDR-serialized message (times in integer nanoseconds)."""
        self._check_open()
        entry = self._topics.get(topic)
        if entry is None:
            raise BagError(f'topic {topic} is not registered; call add_topic first')
        entry.count += 1
        self._mcap.add_message(entry.channel_id, log_time=int(log_time_ns), data=bytes(data),
                               publish_time=int(publish_time_ns), sequence=entry.count)
        self._start_ns = (log_time_ns if self._start_ns is None
                          else min(self._start_ns, log_time_ns))
        self._end_ns = log_time_ns if self._end_ns is None else max(self._end_ns, log_time_ns)
        if self._pending_messages == 0:
            self._chunk_opened = time.monotonic()
        self._pending_messages += 1
        self._pending_bytes += len(data) + _MESSAGE_OVERHEAD
        if self._pending_bytes >= self.chunk_size:
            self.flush()

    def flush(self) -> None:
        """Close the open chunk (if it holds messages) and hand the file data to the OS."""
        self._check_open()
        if self._pending_messages:
            self._mcap.flush()
            self.flushed_message_count += self._pending_messages
        self._file.flush()
        self._pending_bytes = 0
        self._pending_messages = 0

    def flush_if_due(self) -> bool:
        """
        Flush when the open chunk is older than ``max_chunk_age``; return whether it did.

        Call it periodically (the recorder does, from a timer) so that a slow topic does not
        keep messages in memory.
        """
        if self._closed or not self._pending_messages:
            return False
        if time.monotonic() - self._chunk_opened < self.max_chunk_age:
            return False
        self.flush()
        return True

    def close(self) -> None:
        """Finish the MCAP (summary, indexes, ``rosbag2`` record), write ``metadata.yaml``."""
        if self._closed:
            return
        self.flush()
        info = self.metadata()
        serialized = yaml.dump(info['rosbag2_bagfile_information'], Dumper=_Dumper,
                               sort_keys=False)
        self._mcap.add_metadata(ROSBAG2_RECORD, {'serialized_metadata': serialized})
        self._mcap.finish()
        self._file.close()
        self._closed = True
        target = self.path / 'metadata.yaml'
        tmp = target.with_suffix('.yaml.tmp')
        tmp.write_text(yaml.dump(info, Dumper=_Dumper, sort_keys=False), encoding='utf-8')
        tmp.replace(target)

    def metadata(self) -> dict[str, Any]:
        """Return the ``metadata.yaml`` content for the messages written so far."""
        start = self._start_ns or 0
        duration = 0 if self._end_ns is None else self._end_ns - start
        count = sum(t.count for t in self._topics.values())
        name = self.mcap_path.name
        return {'rosbag2_bagfile_information': {
            'version': METADATA_VERSION,
            'storage_identifier': 'mcap',
            'duration': {'nanoseconds': duration},
            'starting_time': {'nanoseconds_since_epoch': start},
            'message_count': count,
            'topics_with_message_count': [
                {'topic_metadata': {
                    'name': t.name,
                    'type': t.type,
                    'serialization_format': 'cdr',
                    'offered_qos_profiles': t.offered_qos,
                    'type_description_hash': t.type_hash,
                }, 'message_count': t.count}
                for t in self._topics.values()
            ],
            # Compression is inside the MCAP (per chunk), which rosbag2 reports as none.
            'compression_format': '',
            'compression_mode': '',
            'relative_file_paths': [name],
            'files': [{
                'path': name,
                'starting_time': {'nanoseconds_since_epoch': start},
                'duration': {'nanoseconds': duration},
                'message_count': count,
            }],
            'custom_data': None if self.config_yaml is None else {
                CONFIG_RECORD: self.config_yaml},
            'ros_distro': self.ros_distro,
        }}

    def _check_open(self) -> None:
        if self._closed:
            raise BagError(f'bag {self.path} is already closed')


def _qos_yaml(profiles: list[dict[str, Any]]) -> str:
    if not profiles:
        return ''
    return yaml.safe_dump(profiles, sort_keys=False).strip()

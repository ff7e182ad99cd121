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
Read rosbag2 MCAP bags: a bag folder (with ``metadata.yaml``) or a bare ``.mcap`` file.

Messages come back as CDR bytes with their topic, type and times (integer nanoseconds), in
``log_time`` order. Every failure is a :class:`~afm_ros.bag.BagError` naming the path and
the problem: missing path, a folder that is not a bag, a truncated (unfinished) or corrupt
file, an unknown topic. Files are only ever opened for reading.
"""
from __future__ import annotations

from bisect import bisect_left
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from operator import itemgetter
import os
from pathlib import Path
import struct
from typing import Any, BinaryIO
import zlib

from mcap.data_stream import ReadDataStream
from mcap.reader import SeekingReader
from mcap.records import Channel, Chunk, Footer, Header, Message, Metadata, Schema
from mcap.stream_reader import breakup_chunk, StreamReader
from mcap.summary import Summary
import yaml

from afm_ros.bag import BagError
from afm_ros.bag.integrity import check_counts, chunk_at, confined, problem, summary_counts
from afm_ros.bag.writer import CONFIG_KEY, CONFIG_RECORD, parse_config, ROSBAG2_RECORD

MAGIC = b'\x89MCAP0\r\n'
_FOOTER_RECORD = 1 + 8 + 8 + 8 + 4
_FOOTER_OPCODE = 0x02


@dataclass(frozen=True)
class BagMessage:
    """One recorded message: CDR bytes and integer-nanosecond times."""

    topic: str
    type: str  # noqa: A003  (rosbag2 metadata calls it "type")
    data: bytes
    log_time_ns: int
    publish_time_ns: int


@dataclass(frozen=True)
class TopicInfo:
    """One topic of a bag."""

    name: str
    type: str  # noqa: A003  (rosbag2 metadata calls it "type")
    message_count: int
    type_hash: str
    offered_qos_profiles: list[dict[str, Any]] = field(default_factory=list)


@dataclass(frozen=True)
class BagInfo:
    """What ``afm_bag info`` shows; built by a full, checksum-validating pass."""

    path: Path
    files: tuple[Path, ...]
    size_bytes: int
    ros_distro: str
    compression: str
    topics: dict[str, TopicInfo]
    message_count: int
    start_ns: int
    end_ns: int
    config_yaml: str | None

    @property
    def duration_ns(self) -> int:
        """Return end minus start of the log times (0 for an empty bag)."""
        return self.end_ns - self.start_ns


def _metadata_yaml(folder: Path) -> dict[str, Any] | None:
    meta = folder / 'metadata.yaml'
    if not meta.is_file():
        return None
    try:
        info = yaml.safe_load(meta.read_text(encoding='utf-8'))['rosbag2_bagfile_information']
        if not isinstance(info, dict):
            raise TypeError('not a mapping')
    except (yaml.YAMLError, UnicodeDecodeError, KeyError, TypeError) as exc:
        raise BagError(f'{meta} is not a rosbag2 metadata file ({problem(exc)})') from None
    storage = info.get('storage_identifier')
    if storage != 'mcap':
        raise BagError(f'{folder} uses storage {storage!r}; only mcap bags are supported')
    return info


def mcap_files(path: str | Path) -> list[Path]:
    """Return the MCAP files of a bag folder (in order) or ``[path]`` for a ``.mcap`` file."""
    path = Path(path)
    if not path.exists():
        raise BagError(f'no such file or folder: {path}')
    if path.is_file() and path.name == 'metadata.yaml':
        path = path.parent
    if path.is_file():
        return [path]
    info = _metadata_yaml(path)
    if info is None:
        found = sorted(path.glob('*.mcap'))
        if not found:
            raise BagError(f'{path} is not a bag: no metadata.yaml and no .mcap file')
        if len(found) > 1:
            raise BagError(f'{path} has no metadata.yaml and several .mcap files; '
                           'pass one file')
        return found
    names = info.get('relative_file_paths') or []
    if not isinstance(names, list) or not names:
        raise BagError(f'{path / "metadata.yaml"} lists no files')
    files = [confined(path, name) for name in names]
    for file in files:
        if not file.is_file():
            raise BagError(f'{path / "metadata.yaml"} lists {file.name}, which is missing')
    return files


def _check_complete(stream: BinaryIO, path: Path) -> tuple[int, int, int]:
    """Check magic, footer and summary CRC; return the file size and the summary's start, CRC."""
    stream.seek(0, 2)
    size = stream.tell()
    stream.seek(0)
    if stream.read(len(MAGIC)) != MAGIC:
        raise BagError(f'{path} is not an MCAP file (bad magic bytes)')
    tail_len = _FOOTER_RECORD + len(MAGIC)
    if size < len(MAGIC) + tail_len:
        raise BagError(f'{path} is truncated or unfinished (no footer); '
                       '`afm_bag recover` can rescue its completed chunks')
    stream.seek(size - tail_len)
    tail = stream.read(tail_len)
    if tail[-len(MAGIC):] != MAGIC or tail[0] != _FOOTER_OPCODE:
        raise BagError(f'{path} is truncated or unfinished (no footer); '
                       '`afm_bag recover` can rescue its completed chunks')
    summary_start, _, summary_crc = struct.unpack('<QQI', tail[9:29])
    if summary_crc and summary_start:
        if summary_start > size - tail_len:
            raise BagError(f'{path} is corrupt: footer points past the end of the file')
        stream.seek(summary_start)
        covered = stream.read(size - tail_len - summary_start) + tail[:25]
        if zlib.crc32(covered) != summary_crc:
            raise BagError(f'{path} is corrupt: summary checksum mismatch')
    return size, summary_start, summary_crc


#: Parsed summaries of the files opened last, by path, inode, mtime, size and the footer's
#: summary start and CRC: reading a bag opens each file several times (configuration,
#: topics, time range, messages), and a long run's summary (thousands of chunk indexes)
#: takes ~0.2 s to parse each time. Every open checks the summary's bytes against that CRC
#: first, so a file rewritten since (even to the same size within a clock tick) has
#: another key; a file without a summary CRC is not kept.
_SUMMARIES: dict[tuple[str, int, int, int, int, int], Summary] = {}
_SUMMARIES_KEPT = 8


class _McapFile:
    """One complete MCAP file opened for reading, with its summary."""

    def __init__(self, path: Path) -> None:
        self.path = path
        try:
            self.stream: BinaryIO = open(path, 'rb')
        except OSError as exc:
            raise BagError(f'cannot open {path}: {exc.strerror}') from None
        try:
            self.size, summary_start, summary_crc = _check_complete(self.stream, path)
            self.stream.seek(0)
            self.reader = SeekingReader(self.stream, validate_crcs=True,
                                        record_size_limit=self.size)
            profile = self.reader.get_header().profile
            stat = os.fstat(self.stream.fileno())
            key = (str(path.resolve()), stat.st_ino, stat.st_mtime_ns, self.size,
                   summary_start, summary_crc)
            summary = _SUMMARIES.get(key) if summary_crc else None
            if summary is None:
                summary = self.reader.get_summary()
                if summary is not None and summary_crc:
                    _SUMMARIES[key] = summary
                    while len(_SUMMARIES) > _SUMMARIES_KEPT:
                        del _SUMMARIES[next(iter(_SUMMARIES))]
        except BagError:
            self.stream.close()
            raise
        except Exception as exc:  # a damaged file fails in many layers of the library
            self.stream.close()
            raise BagError(f'{path} is corrupt: {exc}') from None
        if profile != 'ros2':
            self.stream.close()
            raise BagError(f'{path} is not a ROS 2 bag (MCAP profile {profile!r})')
        if summary is None:
            self.stream.close()
            raise BagError(f'{path} has no summary section; `afm_bag recover` rewrites it')
        self.summary: Summary = summary

    def close(self) -> None:
        self.stream.close()

    def __enter__(self) -> _McapFile:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def metadata(self) -> Iterator[Metadata]:
        """Yield the file's metadata records, found through the summary's indexes."""
        for index in self.summary.metadata_indexes:
            self.stream.seek(index.offset)
            record = next(StreamReader(self.stream, skip_magic=True,
                                       record_size_limit=self.size).records)
            if not isinstance(record, Metadata):
                raise BagError(f'{self.path} is corrupt: its metadata index points at a '
                               f'{type(record).__name__}')
            yield record

    def topics(self) -> dict[str, str]:
        return {ch.topic: _type_name(self.summary.schemas.get(ch.schema_id))
                for ch in self.summary.channels.values()}


def _type_name(schema: Schema | None) -> str:
    return '' if schema is None else schema.name


def message_counts(path: str | Path) -> dict[str, int]:
    """
    Return the bag's messages per topic, as its summaries count them.

    Checked against ``metadata.yaml`` where the bag has one (:func:`open_bag`); a file
    without summary statistics is counted by a full pass (:func:`bag_info`).
    """
    opened, _, expected = open_bag(path)
    for mcap in opened:
        mcap.close()
    if expected is None:
        return {name: t.message_count for name, t in bag_info(path).topics.items()}
    return expected


def topics(path: str | Path) -> dict[str, str]:
    """Return ``{topic: type}`` of a bag."""
    result: dict[str, str] = {}
    for file in mcap_files(path):
        with _McapFile(file) as mcap:
            result.update(mcap.topics())
    return result


def schemas(path: str | Path) -> dict[str, Schema]:
    """Return ``{type: schema record}`` of a bag (the first file's, per type)."""
    result: dict[str, Schema] = {}
    for file in mcap_files(path):
        with _McapFile(file) as mcap:
            for schema in mcap.summary.schemas.values():
                result.setdefault(schema.name, schema)
    return result


def time_range(path: str | Path) -> tuple[int, int]:
    """Return ``(first, last)`` message ``log_time`` of a bag in ns (``(0, 0)`` if empty)."""
    firsts, lasts = [], []
    for file in mcap_files(path):
        with _McapFile(file) as mcap:
            for index in mcap.summary.chunk_indexes:
                firsts.append(index.message_start_time)
                lasts.append(index.message_end_time)
    return (min(firsts), max(lasts)) if firsts else (0, 0)


def check_topics(wanted: Iterable[str] | None, known: Iterable[str], path: str | Path) -> None:
    """Raise BagError naming every topic of ``wanted`` the bag (``known``) lacks."""
    if wanted is None:
        return
    known = sorted(known)
    unknown = [t for t in wanted if t not in known]
    if unknown:
        raise BagError(f'unknown topic {", ".join(unknown)} in {path}; the bag has: '
                       f'{", ".join(known) or "no topics"}')


def read_messages(path: str | Path,
                  topics: Iterable[str] | None = None) -> Iterator[BagMessage]:
    """
    Yield the messages of a bag in ``log_time`` order, optionally only some ``topics``.

    Unknown topics raise before the first message; a corrupt chunk raises when reached.
    """
    opened, wanted, expected = open_bag(path, topics)
    return _iterate(opened, wanted, expected)


def open_bag(path: str | Path, topics: Iterable[str] | None = None
             ) -> tuple[list[_McapFile], list[str] | None, dict[str, int] | None]:
    """
    Open every file of a bag and check it before its messages are read.

    Returns (the open files, ``topics`` as a list or None, the summary's messages per
    topic or None); raises BagError for unknown ``topics`` or a ``metadata.yaml`` whose
    counts differ from the summary's (every file closed then). The caller closes the files.
    """
    files = mcap_files(path)
    wanted = None if topics is None else list(topics)
    opened = [_McapFile(f) for f in files]
    try:
        known: dict[str, str] = {}
        for mcap in opened:
            known.update(mcap.topics())
        check_topics(wanted, known, path)
        expected = summary_counts([m.summary for m in opened])
        folder = Path(path)
        meta = _metadata_yaml(folder) if folder.is_dir() else None
        if meta is not None and expected is not None:
            check_counts(meta, expected, folder, 'the MCAP summary says')
    except BagError:
        for mcap in opened:
            mcap.close()
        raise
    return opened, wanted, expected


#: The order key of a message: (log time, its chunk's file offset, its index in the chunk).
_ORDER = itemgetter(0, 1, 2)


def _in_log_time_order(mcap: _McapFile, wanted: list[str] | None,
                       ) -> Iterator[tuple[Schema | None, Channel, Message]]:
    """
    Yield ``mcap``'s messages of ``wanted`` (all: None) in the order mcap's reader gives.

    What ``SeekingReader.iter_messages(log_time_order=True)`` yields, message for message:
    ascending log time, ties by chunk offset, then by position in the chunk. mcap gets it
    from a heap that every message enters and leaves through a Python ``__lt__`` (~30 % of
    reading a long run's bag); here each chunk's messages join a list that one C-level sort
    orders (Timsort: the chunks are nearly in order already), and the messages before the
    next chunk's first log time (and file offset) go out: no later chunk holds an earlier
    one. Memory: the messages of the chunks whose log-time ranges overlap (as in mcap's
    heap): about two chunks for a recorder's bag.
    """
    summary = mcap.summary
    if not summary.chunk_indexes:
        # An unchunked file (valid MCAP, which other writers than rosbag2 make): no chunk
        # to order by; mcap's reader scans its records.
        yield from mcap.reader.iter_messages(topics=wanted, log_time_order=True)
        return
    topics = None if wanted is None else set(wanted)
    ids = None if topics is None else {
        i for i, channel in summary.channels.items() if channel.topic in topics}
    # A chunk whose message index names none of the wanted channels is not read (an index
    # left out: read, and its messages filtered), as mcap's reader does.
    chunks = sorted((c for c in summary.chunk_indexes if ids is None
                     or not c.message_index_offsets or ids & c.message_index_offsets.keys()),
                    key=lambda c: (c.message_start_time, c.chunk_start_offset))
    pending: list[tuple[int, int, int, Schema | None, Channel, Message]] = []
    for n, index in enumerate(chunks):
        mcap.stream.seek(index.chunk_start_offset + 1 + 8)
        chunk = Chunk.read(ReadDataStream(mcap.stream))
        for position, record in enumerate(breakup_chunk(chunk, validate_crc=True)):
            if not isinstance(record, Message):
                continue
            channel = summary.channels[record.channel_id]
            if topics is not None and channel.topic not in topics:
                continue
            schema = summary.schemas[channel.schema_id] if channel.schema_id else None
            pending.append((record.log_time, index.chunk_start_offset, position, schema,
                            channel, record))
        pending.sort(key=_ORDER)
        if n + 1 < len(chunks):
            bound = (chunks[n + 1].message_start_time, chunks[n + 1].chunk_start_offset)
            cut = bisect_left(pending, bound, key=itemgetter(0, 1))
        else:
            cut = len(pending)
        for item in pending[:cut]:
            yield item[3], item[4], item[5]
        del pending[:cut]


def _iterate(opened: list[_McapFile], wanted: list[str] | None,
             expected: dict[str, int] | None) -> Iterator[BagMessage]:
    read: dict[str, int] = dict.fromkeys(wanted if wanted is not None else expected or {}, 0)
    try:
        for mcap in opened:
            try:
                for schema, channel, message in _in_log_time_order(mcap, wanted):
                    read[channel.topic] = read.get(channel.topic, 0) + 1
                    yield BagMessage(channel.topic, _type_name(schema), message.data,
                                     message.log_time, message.publish_time)
            except Exception as exc:  # damaged chunks fail in many layers of the library
                raise BagError(f'{mcap.path} is corrupt: {exc}') from None
    finally:
        for mcap in opened:
            mcap.close()
    # The chunk indexes lead to the data; a summary that counts other messages than they
    # reach (an index left out, a rewritten file) is a damaged bag, not a shorter run.
    for topic, count in sorted(read.items()):
        if expected is not None and count != expected.get(topic, 0):
            raise BagError(f'{opened[0].path} is inconsistent: its summary counts '
                           f'{expected.get(topic, 0)} messages on {topic}, the chunks hold '
                           f'{count}')


def _config_from_records(records: Iterable[Metadata]) -> str | None:
    for record in records:
        if record.name == CONFIG_RECORD and CONFIG_KEY in record.metadata:
            return record.metadata[CONFIG_KEY]
    return None


def read_config_text(path: str | Path) -> str | None:
    """Return the run configuration stored in the bag, as YAML text, or None."""
    for file in mcap_files(path):
        with _McapFile(file) as mcap:
            try:
                text = _config_from_records(mcap.metadata())
            except BagError:
                raise
            except Exception as exc:  # see _McapFile
                raise BagError(f'{file} is corrupt: {exc}') from None
        if text is not None:
            return text
    folder = Path(path)
    info = _metadata_yaml(folder) if folder.is_dir() else None
    custom = (info or {}).get('custom_data') or {}
    return custom.get(CONFIG_RECORD)


def read_config(path: str | Path) -> dict[str, Any]:
    """Return the stored run configuration as a dict; BagError if there is none."""
    text = read_config_text(path)
    if text is None:
        raise BagError(f'{path} stores no run configuration ({CONFIG_RECORD})')
    return parse_config(text, f'stored configuration of {path}')


def bag_info(path: str | Path) -> BagInfo:
    """
    Scan a whole bag, checking every checksum, and summarize it.

    Counts come from the messages themselves; for a bag folder they must agree with
    ``metadata.yaml``.
    """
    files = mcap_files(path)
    by_topic: dict[str, tuple[Channel, Schema | None]] = {}
    counts: dict[str, int] = {}
    start, end, size = None, None, 0
    config, distro, kinds = None, '', set()
    for file in files:
        with _McapFile(file) as mcap:  # completeness and summary checks first
            size += mcap.size
            kinds |= {c.compression or 'none' for c in mcap.summary.chunk_indexes}
        channels: dict[int, Channel] = {}
        schemas: dict[int, Schema] = {}
        with open(file, 'rb') as stream:
            try:
                reader = StreamReader(stream, validate_crcs=True, record_size_limit=mcap.size)
                for record in reader.records:
                    if isinstance(record, Header) and record.profile != 'ros2':
                        raise BagError(f'{file} is not a ROS 2 bag')
                    if isinstance(record, Schema):
                        schemas[record.id] = record
                    elif isinstance(record, Channel):
                        channels[record.id] = record
                        by_topic[record.topic] = (record, schemas.get(record.schema_id))
                        counts.setdefault(record.topic, 0)
                    elif isinstance(record, Message):
                        counts[channels[record.channel_id].topic] += 1
                        start = record.log_time if start is None else min(start,
                                                                          record.log_time)
                        end = record.log_time if end is None else max(end, record.log_time)
                    elif isinstance(record, Metadata):
                        config = config or _config_from_records([record])
                        if record.name == ROSBAG2_RECORD:
                            distro = _distro(record) or distro
                    elif isinstance(record, Footer):
                        break
            except BagError:
                raise
            except Exception as exc:  # see _McapFile
                where = chunk_at(mcap.summary, stream.tell())
                raise BagError(f'{file} is corrupt{where}: {exc}') from None
    topics_info = {
        name: TopicInfo(name, _type_name(sch), counts[name],
                        ch.metadata.get('topic_type_hash', ''),
                        qos_profiles(ch))
        for name, (ch, sch) in by_topic.items()}
    folder = Path(path)
    meta = _metadata_yaml(folder) if folder.is_dir() else None
    if meta is not None:
        distro = str(meta.get('ros_distro') or distro)
        check_counts(meta, counts, folder)
        config = config or (meta.get('custom_data') or {}).get(CONFIG_RECORD)
    return BagInfo(Path(path), tuple(files), size, distro, ','.join(sorted(kinds)) or 'none',
                   topics_info, sum(counts.values()), start or 0, end or 0, config)


def verify(path: str | Path) -> BagInfo:
    """
    Check a whole bag before it is used as a source; return its :class:`BagInfo`.

    Every chunk read and its CRC checked, the counts of ``metadata.yaml`` (per topic and in
    total) compared with the messages: a re-simulation or replay then never runs for
    minutes to fail on the bag it started from. BagError names the file and the chunk.
    """
    return bag_info(path)


def qos_profiles(channel: Channel) -> list[dict[str, Any]]:
    """Return a channel's ``offered_qos_profiles`` (``[]`` if absent or unreadable)."""
    text = channel.metadata.get('offered_qos_profiles', '')
    try:
        profiles = yaml.safe_load(text) if text else []
    except yaml.YAMLError:
        return []
    return profiles if isinstance(profiles, list) else []


def _distro(record: Metadata) -> str:
    try:
        data = yaml.safe_load(record.metadata.get('serialized_metadata', '')) or {}
        return str(data.get('ros_distro', ''))
    except (yaml.YAMLError, AttributeError):
        return ''

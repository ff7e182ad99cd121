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
Make a finalized bag from an unfinished one (a recorder killed, a file cut short).

An unfinished MCAP has no summary and no footer, and its last chunk may be cut. This module
walks the records from the start, using each record's length prefix to frame it, keeps
every schema, channel, configuration record and every message of each chunk whose checksum
holds, and writes them to a new, complete bag folder with :class:`~afm_ros.bag.writer.
BagWriter`. A chunk that fails its checksum is skipped (its framing is intact, so reading
goes on); a record cut short ends the walk. The input is only opened for reading.
"""
from __future__ import annotations

from dataclasses import dataclass, field
import io
from pathlib import Path
import struct
from typing import BinaryIO, Iterator

from mcap.opcode import Opcode
from mcap.records import Channel, Chunk, McapRecord, Message, Metadata, Schema
from mcap.stream_reader import breakup_chunk, StreamReader

from afm_ros.bag import BagError
from afm_ros.bag.reader import MAGIC, mcap_files, qos_profiles
from afm_ros.bag.writer import BagWriter, CONFIG_KEY, CONFIG_RECORD

_RECORD_HEADER = 1 + 8


@dataclass
class RecoveryReport:
    """What :func:`recover` read and wrote."""

    output: Path
    messages: int = 0
    counts: dict[str, int] = field(default_factory=dict)
    chunks: int = 0
    skipped_chunks: int = 0
    bytes_read: int = 0
    bytes_total: int = 0
    complete: bool = False
    config_found: bool = False
    problems: list[str] = field(default_factory=list)


def _records(stream: BinaryIO, report: RecoveryReport, name: str) -> Iterator[McapRecord]:
    """Yield the records of an MCAP stream (chunks broken up) until its end or damage."""
    if stream.read(len(MAGIC)) != MAGIC:
        raise BagError(f'{name} is not an MCAP file (bad magic bytes)')
    report.bytes_read += len(MAGIC)
    while True:
        head = stream.read(_RECORD_HEADER)
        if not head:
            report.problems.append(f'{name}: ends without a footer (unfinished)')
            return
        if len(head) < _RECORD_HEADER:
            report.problems.append(f'{name}: record header cut short (truncated)')
            return
        opcode, length = struct.unpack('<BQ', head)
        body = stream.read(length)
        if len(body) < length:
            report.problems.append(
                f'{name}: last record ({_opcode_name(opcode)}, {length} bytes) cut short '
                f'after {len(body)} bytes (truncated)')
            return
        report.bytes_read += _RECORD_HEADER + length
        if opcode in (Opcode.DATA_END, Opcode.FOOTER):
            report.complete = True  # the summary repeats schemas and channels only
            return
        try:
            record = next(StreamReader(io.BytesIO(head + body), skip_magic=True,
                                       emit_chunks=True).records)
        except Exception as exc:  # a damaged record fails in many layers of the library
            report.problems.append(f'{name}: unreadable {_opcode_name(opcode)} record '
                                   f'skipped ({exc})')
            continue
        if isinstance(record, Chunk):
            try:
                inner = breakup_chunk(record, validate_crc=True)
            except Exception as exc:  # see above
                report.skipped_chunks += 1
                report.problems.append(f'{name}: damaged chunk skipped ({exc})')
                continue
            report.chunks += 1
            yield from inner
        else:
            yield record


def _opcode_name(opcode: int) -> str:
    try:
        return Opcode(opcode).name
    except ValueError:
        return f'opcode {opcode:#x}'


def _find_config(files: list[Path]) -> str | None:
    """Return the configuration record of the first file that has one (a first pass)."""
    for file in files:
        with open(file, 'rb') as stream:
            for record in _records(stream, RecoveryReport(Path()), file.name):
                if isinstance(record, Metadata) and record.name == CONFIG_RECORD:
                    return record.metadata.get(CONFIG_KEY)
    return None


def _check_magic(files: list[Path]) -> None:
    for file in files:
        try:
            with open(file, 'rb') as stream:
                magic = stream.read(len(MAGIC))
        except OSError as exc:
            raise BagError(f'cannot open {file}: {exc.strerror}') from None
        if magic != MAGIC:
            raise BagError(f'{file} is not an MCAP file (bad magic bytes)')


def recover(source: str | Path, output: str | Path,
            compression: str = 'none') -> RecoveryReport:
    """
    Write a complete bag folder ``output`` from what is readable in ``source``.

    ``source`` is a bag folder (finished or not) or a bare ``.mcap``; ``output`` must not
    exist. Schemas are copied from the input, so the types need not be installed.
    """
    source, output = Path(source), Path(output)
    files = mcap_files(source)
    if output.exists():
        raise BagError(f'output {output} already exists; choose a new bag folder')
    if output.resolve() == source.resolve() or source.resolve() in output.resolve().parents:
        raise BagError('the output must be outside the input bag')
    _check_magic(files)
    report = RecoveryReport(output)
    report.bytes_total = sum(f.stat().st_size for f in files)
    config = _find_config(files)
    report.config_found = config is not None
    with BagWriter(output, compression=compression, config=config) as writer:
        for file in files:
            schemas: dict[int, Schema] = {}
            channels: dict[int, Channel] = {}
            with open(file, 'rb') as stream:
                for record in _records(stream, report, file.name):
                    if isinstance(record, Schema):
                        schemas[record.id] = record
                    elif isinstance(record, Channel):
                        channels[record.id] = record
                    elif isinstance(record, Message):
                        _copy(writer, record, channels, schemas, report)
    return report


def _copy(writer: BagWriter, message: Message, channels: dict[int, Channel],
          schemas: dict[int, Schema], report: RecoveryReport) -> None:
    channel = channels.get(message.channel_id)
    if channel is None:
        report.problems.append(f'message on unknown channel {message.channel_id} dropped')
        return
    if channel.topic not in writer.topics:
        schema = schemas.get(channel.schema_id)
        if schema is None:
            report.problems.append(f'{channel.topic}: no schema, messages dropped')
            return
        writer.add_topic(channel.topic, schema.name, qos_profiles(channel),
                         definition=schema.data.decode('utf-8'),
                         type_hash=channel.metadata.get('topic_type_hash', ''))
    writer.write(channel.topic, message.data, message.log_time, message.publish_time)
    report.messages += 1
    report.counts[channel.topic] = report.counts.get(channel.topic, 0) + 1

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
A recorder's bag read into a :class:`~afm_ros.runrecord.RunRecord` column by column (pure).

The fast path of :func:`afm_ros.bag.record.record_from_bag`. The message reader there
decodes each message into an object and assembles one tick at a time (~200 us per tick
of a 100 nm push's bag, 103 000 ticks). Here a batch of chunks is read at once:

- each chunk's records are scanned for their offsets, and a topic's messages of one
  length are gathered into a uint8 matrix, one message per row;
- each matrix is read through the CDR layout of its shape (:meth:`afm_ros.cdr.Layout
  .read_rows`: the stamps and float64 values of every row with numpy), the layout learnt
  from the first message, decoded generically and read back as that decoder reads it;
- the ticks the batch completes are assembled with array operations by the rules of
  :class:`afm_ros.bag.record._Assembler` (the same stamps emitted, the last message of a
  stamp and topic kept, commands from the previous tick, the stride windows' extremes),
  and appended to the record in bulk.

``/plant/substeps`` (a table of variable length) is read per message, its PointCloud2
read field by field (:func:`_point_cloud`).

Anything the column reader does not take raises :class:`Unsupported` before a value is
trusted: another byte order or message shape that no layout reads, a topic whose joint
names change, a tick without ``/particle_state``, a non-finite state, a message older than
the ticks already assembled, a count that differs from the summary's, a damaged chunk or
message (any error). The caller then reads the bag with the message reader from the start,
which takes the bag or names its problem (BagError) as it always did; where the column
reader takes a bag, its record equals the message reader's, value for value (tested).
The one difference: the column reader assembles at the end of a batch, so a message that
the message reader refuses as logged after its stamp was assembled (out of stamp order on
its topic by more than REORDER_WINDOW, or more than MAX_PENDING ticks behind the others)
is taken when it comes within the same batch as the messages that passed it.
"""
from __future__ import annotations

from collections.abc import Callable, Sequence
import struct
from typing import Any

from mcap.data_stream import ReadDataStream
from mcap.records import Chunk, ChunkIndex, Schema
from mcap.stream_reader import get_chunk_data_stream
import numpy as np

from afm_ros import cdr
from afm_ros.bag.decode import generic_decoder, layout_of
from afm_ros.bag.names import contract_name, to_bag
from afm_ros.bag.reader import _McapFile, open_bag
from afm_ros.config import WorkcellConfig
from afm_ros.messages import check_joint_state, MessageError, named
from afm_ros.model import dynamics
from afm_ros.model.derived import derive
from afm_ros.runrecord import EXTREME_KEYS, RunRecord
from afm_ros.topics import SUBSTEP_COLUMNS

#: Chunks read per batch (a recorder's chunk is ~80 kB: ~37 ticks of a long run).
BATCH_CHUNKS = 64
_MESSAGE, _MESSAGE_INDEX = 0x05, 0x07
_INDEX_HEAD = struct.Struct('<HI')      # channel id, bytes of (log time, offset) entries
_RECORD = struct.Struct('<BQ')          # opcode, length
_MESSAGE_HEAD = struct.Struct('<HIQ')   # channel id, sequence, log time
#: Bytes of a message record before its data: opcode, length, channel, sequence, two times.
_DATA_AT = 1 + 8 + 2 + 4 + 8 + 8


class Unsupported(Exception):
    """The bag holds something the column reader does not take (the message reader does)."""


def _tip(probe: Any) -> list[int]:
    _joints(probe, '/tip_state')
    return [*probe.position, *probe.velocity]


def _particle(probe: Any) -> list[int]:
    _joints(probe, '/particle_state')
    return [*probe.position, *probe.velocity]


def _joints(probe: Any, topic: str) -> None:
    try:
        check_joint_state(topic, probe)  # the names and lengths (the values are columns)
    except MessageError as exc:
        raise Unsupported(str(exc)) from None


def _by_name(probe: Any, names: Sequence[str]) -> list[int]:
    """Value columns of ``names`` among a JointState's positions (-1: absent)."""
    if len(set(probe.name)) != len(probe.name) or len(probe.position) != len(probe.name):
        raise Unsupported('a JointState with repeated names or unnamed positions')
    return [int(c) if c == c else -1 for c in named(probe, names)]  # nan: absent


def _interaction(probe: Any) -> list[int]:
    """Columns of the outputs, the extremes, and whether the message has extremes (-2)."""
    has = bool(set(EXTREME_KEYS) & set(probe.name))
    return [*_by_name(probe, dynamics.OUTPUT_NAMES), *_by_name(probe, EXTREME_KEYS),
            -2 if has else -1]


#: Per topic: the value columns a message's layout probe gives (-1: nan, -2: 1.0).
_COLUMNS: dict[str, Callable[[Any], list[int]]] = {
    '/tip_state': _tip,
    '/particle_state': _particle,
    '/interaction': _interaction,
    '/piezo_force': lambda m: [m.wrench.force.z],
    '/stage_velocity': lambda m: [m.twist.linear.y],
    '/height_setpoint': lambda m: [m.point.z],
}
_DIAGNOSTICS = '/controller/diagnostics'
_SUBSTEPS = '/plant/substeps'


class _Table:
    """One topic's messages not yet assembled: stamps, log order, values (or tables)."""

    def __init__(self) -> None:
        # Pieces as read (one per chunk and length), joined when taken: a topic may hold
        # MAX_PENDING stamps, and joining per chunk would copy them per chunk.
        self.pieces: list[tuple[np.ndarray, np.ndarray, np.ndarray | None,
                                list[np.ndarray | None] | None]] = []

    def add(self, stamps: np.ndarray, order: np.ndarray, values: np.ndarray | None,
            tables: list[np.ndarray | None] | None = None) -> None:
        self.pieces.append((stamps, order, values, tables))

    def stamps(self) -> np.ndarray:
        return np.concatenate([p[0] for p in self.pieces]) if self.pieces \
            else np.empty(0, np.int64)

    def take(self, last: int) -> tuple[np.ndarray, np.ndarray | None, list[Any]]:
        """
        Remove the messages stamped up to ``last``; return them, one per stamp.

        The last in log order of each stamp (as the message reader keeps), by stamp.
        """
        pieces, self.pieces = self.pieces, []
        if not pieces:
            return np.empty(0, np.int64), None, []
        stamps = np.concatenate([p[0] for p in pieces])
        order = np.concatenate([p[1] for p in pieces])
        has_values = pieces[0][2] is not None
        values = np.concatenate([p[2] for p in pieces]) if has_values else None
        tables = [t for p in pieces for t in (p[3] or [])]
        mine = stamps <= last
        keep = ~mine
        if keep.any():
            self.pieces.append((stamps[keep], order[keep],
                                None if values is None else values[keep],
                                [t for t, k in zip(tables, keep) if k] if tables else None))
            stamps, order = stamps[mine], order[mine]
            values = None if values is None else values[mine]
            tables = [t for t, m in zip(tables, mine) if m] if tables else []
        sort = np.lexsort((order[:, 3], order[:, 2], order[:, 1], order[:, 0], stamps))
        stamps = stamps[sort]
        last_of = np.ones(len(stamps), dtype=bool)
        last_of[:-1] = stamps[1:] != stamps[:-1]
        pick = sort[last_of]
        return (stamps[last_of], None if values is None else values[pick],
                [tables[i] for i in pick] if tables else [])


class _Layouts:
    """The layout (and value columns) of each topic's message shapes, learnt once each."""

    def __init__(self, schemas: dict[str, Schema], path: str) -> None:
        self.schemas, self.path = schemas, path
        self.found: dict[tuple[str, int], tuple[cdr.Layout, list[int]]] = {}
        self.names: dict[str, tuple[str, ...]] = {}   # the diagnostics' keys

    def get(self, topic: str, type_name: str, data: bytes) -> tuple[cdr.Layout, list[int]]:
        key = (topic, len(data))
        if key not in self.found:
            schema = self.schemas.get(type_name)
            message = generic_decoder(type_name, schema, self.path)(data)  # Unsupported: caller
            assert schema is not None  # generic_decoder raises without one
            layout = layout_of(schema, data, message)
            if layout is None:
                raise Unsupported(f'{topic}: no layout reads its {len(data)}-byte messages')
            probe = layout.probe()
            if topic == _DIAGNOSTICS:
                names = tuple(probe.name)
                if self.names.setdefault(topic, names) != names:
                    raise Unsupported(f'{topic}: its names change')
                columns = _by_name(probe, names)
            else:
                columns = _COLUMNS[topic](probe)
            self.found[key] = layout, columns
        return self.found[key]


def _values(raw: np.ndarray, columns: list[int]) -> np.ndarray:
    """Return the ``columns`` of a layout's values (-1: nan, -2: 1.0)."""
    out = np.empty((len(raw), len(columns)))
    for j, c in enumerate(columns):
        out[:, j] = raw[:, c] if c >= 0 else (np.nan if c == -1 else 1.0)
    return out


def _chunk_bytes(mcap: _McapFile, index: ChunkIndex) -> bytes:
    mcap.stream.seek(index.chunk_start_offset + 1 + 8)
    chunk = Chunk.read(ReadDataStream(mcap.stream))
    stream, size = get_chunk_data_stream(chunk, validate_crc=True)
    return bytes(stream.read(size))


def _scan(data: bytes, channels: set[int]) -> dict[int, list[int]]:
    """Per wanted channel: the offsets of its message records in a chunk's records."""
    found: dict[int, list[int]] = {}
    pos, end = 0, len(data)
    unpack, head = _RECORD.unpack_from, _MESSAGE_HEAD.unpack_from
    while pos + 9 <= end:
        opcode, length = unpack(data, pos)
        if opcode == _MESSAGE and pos + _DATA_AT <= end:
            channel = head(data, pos + 9)[0]
            if channel in channels:
                found.setdefault(channel, []).append(pos)
        pos += 9 + length
    return found


def _indexed(mcap: _McapFile, index: ChunkIndex, channels: set[int]
             ) -> dict[int, np.ndarray] | None:
    """
    Per wanted channel: its message records' offsets, from the chunk's message indexes.

    None when the chunk has none (its records are scanned instead). The records the
    offsets point at are checked when read (:meth:`_Reader._batch`), and the messages
    counted against the summary, so a damaged index is found, not trusted.
    """
    if not index.message_index_offsets or not index.message_index_length:
        return None
    start = min(index.message_index_offsets.values())
    mcap.stream.seek(start)
    data = mcap.stream.read(index.message_index_length)
    found: dict[int, np.ndarray] = {}
    pos = 0
    while pos + 9 <= len(data):
        opcode, length = _RECORD.unpack_from(data, pos)
        if opcode == _MESSAGE_INDEX and length >= 6 and pos + 9 + length <= len(data):
            channel, size = _INDEX_HEAD.unpack_from(data, pos + 9)
            if channel in channels and size % 16 == 0 and 6 + size <= length:
                entries = np.frombuffer(data, '<u8', size // 8, pos + 15).reshape(-1, 2)
                found[channel] = entries[:, 1].astype(np.int64)
        pos += 9 + length
    if not channels.intersection(index.message_index_offsets).issubset(found):
        raise Unsupported('a chunk whose message indexes do not read')
    return found


_SUBSTEP_NAMES = [name for name, _ in SUBSTEP_COLUMNS]


def _point_cloud(data: bytes) -> tuple[int, np.ndarray]:
    """
    Return (stamp [ns], the (n, 8) float64 table) of a ``/plant/substeps`` PointCloud2.

    Its CDR read field by field (~100 x faster than the generic decoder) and checked as
    :func:`afm_ros.messages.substeps_rows` checks the message: the float64 columns of
    SUBSTEP_COLUMNS, in order, and their point step. ValueError or struct.error if not.
    """
    if data[:4] != cdr.ENCAPSULATION:
        raise ValueError('not little-endian CDR')
    u32 = struct.Struct('<I').unpack_from
    sec, nanosec = struct.unpack_from('<iI', data, 4)

    def align(pos: int, n: int) -> int:
        return pos + (-(pos - 4) % n)

    def string(pos: int) -> tuple[str, int]:
        pos = align(pos, 4)
        n = u32(data, pos)[0]
        if n < 1 or pos + 4 + n > len(data):
            raise ValueError('a string past the end')
        return data[pos + 4:pos + 3 + n].decode('utf-8'), pos + 4 + n

    _, pos = string(12)                               # header.frame_id
    pos = align(pos, 4) + 8                           # height, width
    n_fields = u32(data, pos)[0]
    pos += 4
    if n_fields != len(_SUBSTEP_NAMES):
        raise ValueError('not the substeps columns')
    names = []
    for _ in range(n_fields):
        name, pos = string(pos)
        pos = align(pos, 4) + 4 + 1                   # offset, datatype
        pos = align(pos, 4) + 4                       # count
        names.append(name)
    pos += 1                                          # is_bigendian
    point_step, _, n = struct.unpack_from('<III', data, align(pos, 4))
    pos = align(pos, 4) + 12                          # point_step, row_step, data length
    if names != _SUBSTEP_NAMES or point_step != 8 * len(_SUBSTEP_NAMES) \
            or pos + n > len(data):
        raise ValueError('not the substeps table')
    table = np.frombuffer(data, '<f8', n // 8, pos).reshape(-1, len(_SUBSTEP_NAMES))
    return sec * 1_000_000_000 + nanosec, table


class _Reader:
    """Batches of chunks into per-topic tables; assembled ticks into the record."""

    def __init__(self, path: str, rec: RunRecord, config: WorkcellConfig | None,
                 schemas: dict[str, Schema], ns: str, window: tuple[int, int]) -> None:
        self.path, self.rec, self.ns = path, rec, ns
        self.reorder_window, self.max_pending = window
        self.layouts = _Layouts(schemas, path)
        self.tables: dict[str, _Table] = {}
        self.read: dict[str, int] = {}      # messages read per topic
        self.newest: dict[str, int] = {}    # newest stamp read per topic
        self.done = -1                      # newest stamp assembled
        self.packed = (None if config is None
                       else dynamics.pack(config.plant, derive(config.plant)))
        self.stride = 1 if config is None else config.workcell.stream_stride
        self.prev: tuple[float, float, np.ndarray | None] | None = None  # last tick's commands
        #: Ticks waiting for their window's sample: blocks of per-tick arrays, and steps.
        self.held: list[tuple[dict[str, np.ndarray], list[np.ndarray | None]]] = []
        self.n_ticks = 0
        # The batch's chunks (records) and, per channel, its message records: their
        # offsets in the batch's bytes, the end of their chunk there, and the log order
        # (file, log time (read with the record), chunk offset, offset in the chunk).
        self.batch: list[bytes] = []
        self.batch_bytes = 0
        self.batch_records: dict[int, list[tuple[np.ndarray, np.ndarray, np.ndarray]]] = {}

    def add_chunk(self, file_index: int, mcap: _McapFile, index: ChunkIndex,
                  wanted: dict[int, tuple[str, str]]) -> None:
        """Read one chunk's records; its wanted messages are taken at the batch's end."""
        data = _chunk_bytes(mcap, index)
        ids = set(wanted)
        found = _indexed(mcap, index, ids)
        if found is None:
            found = {c: np.array(o, dtype=np.int64) for c, o in _scan(data, ids).items()}
        base = self.batch_bytes
        self.batch.append(data)
        self.batch_bytes += len(data)
        for channel, offsets in found.items():
            n = len(offsets)
            self.batch_records.setdefault(channel, []).append(
                (offsets + base, np.full(n, base + len(data)),
                 np.column_stack([np.full(n, file_index), np.zeros(n, np.int64),
                                  np.full(n, index.chunk_start_offset), offsets])))

    def _batch(self, wanted: dict[int, tuple[str, str]]) -> None:
        """Take the batch's messages into the topics' tables, a topic and length at once."""
        if not self.batch:
            return
        data = b''.join(self.batch)
        buf = np.frombuffer(data, dtype=np.uint8)
        records, self.batch, self.batch_records, self.batch_bytes = \
            self.batch_records, [], {}, 0
        for channel, parts in records.items():
            at = np.concatenate([p[0] for p in parts])
            ends = np.concatenate([p[1] for p in parts])
            order = np.concatenate([p[2] for p in parts])
            if (at < 0).any() or (at + _DATA_AT > ends).any():
                raise Unsupported('a message record outside its chunk')
            head = buf[at[:, None] + np.arange(_DATA_AT)]
            length = np.ascontiguousarray(head[:, 1:9]).view('<u8')[:, 0].astype(np.int64)
            ids = np.ascontiguousarray(head[:, 9:11]).view('<u2')[:, 0]
            if (head[:, 0] != _MESSAGE).any() or (ids != channel).any() or \
                    (at + 9 + length > ends).any():
                raise Unsupported('a message index pointing at no message of its channel')
            order[:, 1] = np.ascontiguousarray(head[:, 15:23]).view('<u8')[:, 0]
            lens = length - (_DATA_AT - 9)
            offs = at + _DATA_AT
            bag_topic, type_name = wanted[channel]
            topic = contract_name(bag_topic, self.ns)
            self.read[topic] = self.read.get(topic, 0) + len(at)
            table = self.tables.setdefault(topic, _Table())
            if topic == _SUBSTEPS:
                self._add_substeps(table, data, type_name, offs, lens, order)
                continue
            for size in np.unique(lens):
                mine = lens == size
                if size < 12:
                    raise Unsupported(f'{topic}: a {size}-byte message')
                first = int(offs[mine][0])
                layout, columns = self.layouts.get(topic, type_name,
                                                   data[first:first + int(size)])
                rows = buf[offs[mine][:, None] + np.arange(size)]
                stamps, raw, ok = layout.read_rows(rows)
                if not ok.all():
                    raise Unsupported(f'{topic}: messages of one length in several shapes')
                table.add(stamps, order[mine], _values(raw, columns))
                self._stamps_read(topic, stamps)

    def _add_substeps(self, table: _Table, data: bytes, type_name: str, offs: np.ndarray,
                      lens: np.ndarray, order: np.ndarray) -> None:
        if type_name != 'sensor_msgs/msg/PointCloud2':
            raise Unsupported(f'{_SUBSTEPS} of type {type_name}')
        stamps, tables = [], []
        for o, n in zip(offs.tolist(), lens.tolist()):
            try:
                t_ns, rows = _point_cloud(data[o:o + n])
            except (struct.error, ValueError, UnicodeDecodeError):
                raise Unsupported(f'{_SUBSTEPS}: a message does not read') from None
            stamps.append(t_ns)
            tables.append(rows if len(rows) else None)
        got = np.array(stamps, dtype=np.int64)
        table.add(got, order, None, tables)
        self._stamps_read(_SUBSTEPS, got)

    def _stamps_read(self, topic: str, stamps: np.ndarray) -> None:
        if len(stamps):
            if stamps.min() <= self.done:
                raise Unsupported(f'{topic}: a message older than the ticks assembled')
            self.newest[topic] = max(self.newest.get(topic, -1), int(stamps.max()))

    def assemble(self, wanted: dict[int, tuple[str, str]], counts: dict[str, int] | None,
                 final: bool) -> None:
        """Assemble the ticks every topic with messages still to come has moved past."""
        self._batch(wanted)
        pending = [s for s in (t.stamps() for t in self.tables.values()) if len(s)]
        if not pending:
            if final:
                self._flush(final)
            return
        stamps = np.unique(np.concatenate(pending))
        if final:
            n = len(stamps)
        else:
            live = (list(self.newest) if counts is None
                    else [t for t, c in counts.items() if c > self.read.get(t, 0)])
            bound = min((self.newest.get(t, -1) for t in live), default=None)
            passed = len(stamps) if bound is None else int(np.searchsorted(stamps, bound))
            # As the message reader: the newest REORDER_WINDOW stamps held, and beyond
            # MAX_PENDING the oldest assembled whether or not every topic moved past them
            # (a topic whose messages come in windows, e.g. /plant/substeps).
            n = max(min(passed, len(stamps) - self.reorder_window),
                    len(stamps) - self.max_pending, 0)
        if n:
            self._ticks(int(stamps[n - 1]))
        self._flush(final)

    def _ticks(self, last: int) -> None:
        """Assemble every pending stamp up to ``last``."""
        self.done = last
        taken = {topic: table.take(last) for topic, table in self.tables.items()}
        tip = taken.get('/tip_state')
        if tip is None or not len(tip[0]):
            return
        ticks, tip_v = tip[0], tip[1]
        assert tip_v is not None
        m = len(ticks)

        def at(topic: str) -> tuple[np.ndarray, np.ndarray]:
            """Row of each tick's message of ``topic`` and whether there is one."""
            got = taken.get(topic)
            if got is None or not len(got[0]):
                return np.zeros(m, np.intp), np.zeros(m, bool)
            i = np.minimum(np.searchsorted(got[0], ticks), len(got[0]) - 1)
            return i, got[0][i] == ticks

        i_p, has_p = at('/particle_state')
        if not has_p.all():
            raise Unsupported('a tick without /particle_state')
        part = taken['/particle_state'][1]
        assert part is not None
        part = part[i_p]
        if not (np.isfinite(tip_v).all() and np.isfinite(part).all()):
            raise Unsupported('a non-finite state')
        x = np.empty((m, dynamics.N_STATES))
        x[:, dynamics.THETA], x[:, dynamics.Z] = tip_v[:, 0], tip_v[:, 1]
        x[:, dynamics.THETA_DOT], x[:, dynamics.Z_DOT] = tip_v[:, 3], tip_v[:, 4]
        x[:, dynamics.YP], x[:, dynamics.BP] = part[:, 0], part[:, 1]
        x[:, dynamics.YP_DOT] = part[:, 2]
        stage = tip_v[:, 2].copy()

        def column(topic: str) -> np.ndarray:
            i, has = at(topic)
            values = taken[topic][1] if has.any() else None
            out = np.full(m, np.nan)
            if values is not None:
                out[has] = values[i[has], 0]
            return out

        n_out = len(dynamics.OUTPUT_NAMES)
        i_i, has_i = at('/interaction')
        outputs = np.empty((m, n_out))
        extremes = np.full((m, len(EXTREME_KEYS)), np.nan)
        has_ext = np.zeros(m, bool)
        if has_i.any():
            inter = taken['/interaction'][1]
            assert inter is not None
            rows = inter[i_i[has_i]]
            outputs[has_i] = rows[:, :n_out]
            extremes[has_i] = rows[:, n_out:n_out + len(EXTREME_KEYS)]
            has_ext[has_i] = rows[:, -1] == 1.0
        for i in np.flatnonzero(~has_i).tolist():
            outputs[i] = (np.full(n_out, np.nan) if self.packed is None
                          else dynamics.interaction(x[i], float(stage[i]), self.packed))
        force, vel = column('/piezo_force'), column('/stage_velocity')
        set_height = column('/height_setpoint')
        i_d, has_d = at(_DIAGNOSTICS)
        width = len(self.layouts.names.get(_DIAGNOSTICS, ()))
        diag = np.full((m, width), np.nan)
        if has_d.any():
            got = taken[_DIAGNOSTICS][1]
            assert got is not None
            diag[has_d] = got[i_d[has_d]]
        i_s, has_s = at(_SUBSTEPS)
        tables = taken[_SUBSTEPS][2] if has_s.any() else []
        steps = [tables[i] if h else None for i, h in zip(i_s.tolist(), has_s.tolist())]
        # Period k-1 of the run ends at tick k: the previous tick's commands (the last
        # batch's last tick for the first), this tick's steps; the first tick has none.
        f0, v0, d0 = self.prev if self.prev is not None else (np.nan, np.nan, None)
        has_d0 = d0 is not None
        if d0 is None or len(d0) != width:
            d0 = np.full(width, np.nan)
        block = {
            't': ticks, 'x': x, 'stage': stage, 'outputs': outputs, 'sp': set_height,
            'inter': has_i, 'ext': extremes, 'has_ext': has_ext,
            'period': np.r_[self.prev is not None, np.ones(m - 1, bool)],
            'force': np.r_[f0, force[:-1]], 'vel': np.r_[v0, vel[:-1]],
            'diag': np.vstack([d0[None, :], diag[:-1]]),
            'has_diag': np.r_[has_d0, has_d[:-1]]}
        self.prev = (float(force[-1]), float(vel[-1]), diag[-1] if has_d[-1] else None)
        self.held.append((block, steps))
        self.n_ticks += m

    def _flush(self, final: bool) -> None:
        """Append the held ticks whose window's extremes are known (all when ``final``)."""
        if not self.held:
            if final and self.n_ticks:
                self.rec.end()
            return
        width = max(b['diag'].shape[1] for b, _ in self.held)
        for b, _ in self.held:  # diagnostics seen first in a later block: none before
            if b['diag'].shape[1] != width:
                b['diag'] = np.full((len(b['t']), width), np.nan)
        held = {key: np.concatenate([b[key] for b, _ in self.held]) for key in self.held[0][0]}
        steps = [t for _, block_steps in self.held for t in block_steps]
        s, m = self.stride, len(held['t'])
        idx = np.flatnonzero(held['inter'])
        j = np.arange(m)
        nxt = np.full(m, m)
        if len(idx):
            pos = np.searchsorted(idx, j)
            ok = pos < len(idx)
            nxt[ok] = idx[pos[ok]]
        # As the message reader's window: tick j takes the extremes of the first sample
        # among ticks j..j+s, and none when those s + 1 ticks have none.
        sampled = (nxt < m) & (nxt - j <= s)
        known = sampled | (j + s < m) | final
        n = m if known.all() else int(np.argmin(known))
        self.held = [] if n == m else [({key: v[n:] for key, v in held.items()}, steps[n:])]
        if n:
            src = np.minimum(nxt[:n], m - 1)
            use = sampled[:n] & held['has_ext'][src]
            extremes = np.full((n, len(EXTREME_KEYS)), np.nan)
            extremes[use] = held['ext'][src[use]]
            self._append({key: v[:n] for key, v in held.items()}, extremes, steps[:n])
        if final and self.n_ticks:
            self.rec.end()

    def _append(self, ticks: dict[str, np.ndarray], extremes: np.ndarray,
                steps: list[np.ndarray | None]) -> None:
        """Append ticks and their periods to the record, in bulk."""
        rec = self.rec
        rec.extend_ticks(ticks['t'] * 1e-9, ticks['x'], ticks['stage'], ticks['outputs'],
                         ticks['sp'])
        period = ticks['period']
        if not period.any():
            return
        has_diag = ticks['has_diag'][period]
        keys = self.layouts.names.get(_DIAGNOSTICS, ())
        rec.extend_periods(
            ticks['force'][period], ticks['vel'][period], extremes[period],
            (keys, ticks['diag'][period][has_diag]) if has_diag.any() else None,
            [(None, None) if t is None else (t[:, 0], t[:, 1:])
             for t, p in zip(steps, period.tolist()) if p])


def read_columns(path: str, present: tuple[str, ...], counts: dict[str, int] | None,
                 rec: RunRecord, config: WorkcellConfig | None, ns: str,
                 window: tuple[int, int]) -> None:
    """
    Fill ``rec`` from the bag's ``present`` contract topics (namespace ``ns``).

    ``counts``: the summary's messages per contract topic of ``present`` (None: not
    counted), as :func:`afm_ros.bag.record.record_from_bag` has them; ``window``: the
    message reader's (REORDER_WINDOW, MAX_PENDING), the stamps held at least and at most.

    Raises :class:`Unsupported` where the message reader must read the bag instead (the
    record is then partly filled: start again with a new one); BagError as
    :func:`afm_ros.bag.reader.open_bag` checks the files, before any message is read.
    """
    opened, _, _ = open_bag(path)
    try:
        schemas: dict[str, Schema] = {}
        for mcap in opened:
            for schema in mcap.summary.schemas.values():
                schemas.setdefault(schema.name, schema)
        reader = _Reader(path, rec, config, schemas, ns, window)
        bag_topics = {to_bag(t, ns) for t in present}
        for file_index, mcap in enumerate(opened):
            summary = mcap.summary
            if not summary.chunk_indexes:
                raise Unsupported('an unchunked MCAP file')
            wanted = {i: (ch.topic, summary.schemas[ch.schema_id].name
                          if ch.schema_id in summary.schemas else '')
                      for i, ch in summary.channels.items() if ch.topic in bag_topics}
            chunks = sorted((c for c in summary.chunk_indexes if not c.message_index_offsets
                             or wanted.keys() & c.message_index_offsets.keys()),
                            key=lambda c: (c.message_start_time, c.chunk_start_offset))
            for n, index in enumerate(chunks):
                reader.add_chunk(file_index, mcap, index, wanted)
                if (n + 1) % BATCH_CHUNKS == 0:
                    reader.assemble(wanted, counts, final=False)
            reader.assemble(wanted, counts, final=len(opened) == file_index + 1)
        if counts is not None and any(reader.read.get(t, 0) != c for t, c in counts.items()):
            raise Unsupported('the chunks hold other counts than the summary')
    except Unsupported:
        raise
    except Exception as exc:  # a damaged chunk or message, in many layers: the message
        raise Unsupported(f'{type(exc).__name__}: {exc}') from None  # reader names it
    finally:
        for mcap in opened:
            mcap.close()

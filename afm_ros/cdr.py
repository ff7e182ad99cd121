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
The fixed CDR layout of a ROS 2 message: a stamp and float64 values in one ``struct`` call.

Many messages have a fixed shape within a run: their frame, joint names and sequence
lengths never change, only the stamp and the float64 values do. :class:`Layout` compiles
that shape, once, from a template message into one :class:`struct.Struct`: the fixed parts
(the encapsulation header, strings, sequence lengths) as literal bytes, the alignment
padding as pad bytes, and one slot per float64 and for the stamp. Packing is then one
``struct.pack`` (~1 us); reading is one ``unpack_from`` and a comparison of the literal
parts with the template's (a message of another shape is not in the layout: the caller
reads it with a generic decoder); :meth:`Layout.read_rows` reads many messages of
the layout at once with numpy (a bag's per-tick topics, :mod:`afm_ros.bag.columnar`).

A template is anything with rosidl's ``get_fields_and_field_types()`` (an rclpy message:
the nodes, :mod:`afm_ros.nodes.wire`) and its field values as attributes; a recorded
message and its ``ros2msg`` schema make one without rclpy (:func:`schema_template`, for
:mod:`afm_ros.bag.decode`). Pure Python and numpy: no ROS import.

The encoding is classic little-endian CDR (XCDR1, encapsulation ``00 01 00 00``), as
rmw_fastrtps writes ROS 2 messages: primitives aligned to their size counted from the end of
the 4-byte encapsulation header, strings and sequences as a uint32 length followed by the
elements (strings with their NUL); an empty float64 sequence is its length alone (no
alignment after it). Padding is written as zeros; reading ignores it (Fast CDR leaves it
uninitialized). Only the field types the per-tick messages use are laid out: float64,
string, float64[] and string[] sequences, nested messages and one
``builtin_interfaces/Time`` (the stamp); anything else raises TypeError when compiling.
"""
from __future__ import annotations

import operator
import re
import struct
from types import SimpleNamespace
from typing import Any, Callable, Sequence

import numpy as np

#: Little-endian classic CDR (XCDR1) with no options: what rmw_fastrtps writes.
ENCAPSULATION = b'\x00\x01\x00\x00'
#: The message type of the stamp slot: exactly one field of this type per layout.
TIME_TYPE = 'builtin_interfaces/Time'
#: Nanoseconds per second (the stamp slot holds ``sec``, ``nanosec``).
_NS = 1_000_000_000


class _Builder:
    """
    Walks a template message and writes the struct format of its CDR layout.

    ``fmt``: the format's parts; ``args``: per struct argument, the literal bytes of a fixed
    part, or None for a slot (a float64, or the stamp's sec and nanosec), in field order;
    ``padding``: the pad bytes' indices; ``stamp_at``: the stamp's place among the slots.
    :meth:`message` returns how :meth:`Layout.view` rebuilds the message from the values.
    """

    def __init__(self) -> None:
        self.fmt: list[str] = []
        self.args: list[bytes | None] = []
        self.offset = 0  # counted from the end of the encapsulation header
        self.stamp_at: int | None = None
        self.padding: list[int] = []  # byte indices (in the message) of the pad bytes

    def pad(self, align: int) -> None:
        n = -self.offset % align
        if n:
            self.fmt.append(f'{n}x')
            self.padding += range(len(ENCAPSULATION) + self.offset,
                                  len(ENCAPSULATION) + self.offset + n)
            self.offset += n

    def literal(self, data: bytes) -> None:
        self.fmt.append(f'{len(data)}s')
        self.args.append(data)
        self.offset += len(data)

    def slot(self, code: str, size: int) -> None:
        self.pad(size)
        self.fmt.append(code)
        self.args.append(None)
        self.offset += size

    def string(self, text: str) -> None:
        self.pad(4)
        data = text.encode('utf-8') + b'\x00'
        self.literal(struct.pack('<I', len(data)) + data)

    def message(self, msg: Any) -> Callable[[Any], Any]:
        """Lay out ``msg``'s fields; return the function that rebuilds it from values."""
        parts: list[tuple[str, Callable[[Any], Any]]] = []
        for name, kind in msg.get_fields_and_field_types().items():
            parts.append((name, self.field(kind, getattr(msg, name))))

        def build(values: Any) -> SimpleNamespace:
            return SimpleNamespace(**{name: part(values) for name, part in parts})
        return build

    def field(self, kind: str, value: Any) -> Callable[[Any], Any]:
        if kind == TIME_TYPE:
            if self.stamp_at is not None:
                raise TypeError('a CDR layout holds one builtin_interfaces/Time (the stamp)')
            self.stamp_at = len([a for a in self.args if a is None])
            self.slot('i', 4)
            self.slot('I', 4)
            return lambda values: SimpleNamespace(sec=next(values), nanosec=next(values))
        if kind == 'double':
            self.slot('d', 8)
            return lambda values: next(values)
        if kind == 'string':
            self.string(value)
            text = str(value)
            return lambda values: text
        if kind == 'sequence<string>':
            self.pad(4)
            self.literal(struct.pack('<I', len(value)))
            for text in value:
                self.string(text)
            names = tuple(str(text) for text in value)
            return lambda values: list(names)
        if kind == 'sequence<double>':
            n = len(value)
            self.pad(4)
            self.literal(struct.pack('<I', n))
            if n:  # Fast CDR aligns the elements, not an empty sequence's end
                self.pad(8)
            for _ in range(n):
                self.slot('d', 8)
            return lambda values: [next(values) for _ in range(n)]
        if '/' in kind and '<' not in kind and '[' not in kind:
            return self.message(value)
        raise TypeError(f'no CDR layout for a field of type {kind}')


class Layout:
    """
    The fixed CDR shape of one message: pack a stamp and float64 values, read them back.

    ``template``: a message (rclpy's, or :func:`schema_template`'s) whose strings and
    sequence lengths are those of every message in the layout; its float64 fields, in field
    order (depth first), are the values (:attr:`size` of them), and its one
    ``builtin_interfaces/Time`` field, which must come before them, the stamp.
    """

    def __init__(self, template: Any) -> None:
        b = _Builder()
        b.literal(ENCAPSULATION)
        b.offset = 0  # alignment counts from the end of the encapsulation header
        self._view = b.message(template)
        if b.stamp_at is None:
            raise TypeError(f'{type(template).__name__} has no builtin_interfaces/Time')
        self.type = type(template)
        self._struct = struct.Struct('<' + ''.join(b.fmt))
        self._args = b.args
        slots = [i for i, a in enumerate(b.args) if a is None]
        stamp = b.stamp_at
        self._stamp_slots = slots[stamp:stamp + 2]
        self._value_slots = slots[:stamp] + slots[stamp + 2:]
        if self._value_slots != slots[stamp + 2:]:
            raise TypeError('the stamp must come before every float64 of a CDR layout')
        self.size = len(self._value_slots)
        self.nbytes = self._struct.size
        #: Indices of the alignment bytes: zero when packed, ignored when read.
        self.padding = tuple(b.padding)
        lits = [i for i, a in enumerate(b.args) if a is not None]
        # itemgetter of one index returns the item, not a 1-tuple
        self._literals = (operator.itemgetter(*lits) if len(lits) > 1
                          else lambda fields, i=lits[0]: (fields[i],))
        self._expected = tuple(b.args[i] for i in lits)
        self._slots = self._stamp_slots + self._value_slots  # in the view's field order
        # Byte offsets of the struct's arguments (pad bytes have none), for read_rows.
        at, offset = [], 0
        for part in b.fmt:
            if not part.endswith('x'):
                at.append(offset)
            offset += struct.calcsize('<' + part)
        literals = [bytes(b.args[i] or b'') for i in lits]
        self._literal_at = np.array([at[i] + k for i, lit in zip(lits, literals)
                                     for k in range(len(lit))], dtype=np.intp)
        self._literal_bytes = np.frombuffer(b''.join(literals), dtype=np.uint8)
        self._stamp_at = (at[self._stamp_slots[0]], at[self._stamp_slots[1]])
        self._value_at = np.array([at[i] for i in self._value_slots], dtype=np.intp)

    def pack(self, t_ns: int, values: Sequence[float]) -> bytes:
        """Return the CDR bytes of the template with stamp ``t_ns`` and ``values``."""
        if len(values) != self.size:
            raise ValueError(f'{self.type.__name__} layout takes {self.size} values, '
                             f'got {len(values)}')
        args: list[bytes | int | float | None] = list(self._args)
        s0, s1 = self._stamp_slots
        args[s0], args[s1] = divmod(int(t_ns), _NS)
        for i, v in zip(self._value_slots, values):
            args[i] = float(v)
        return self._struct.pack(*args)

    def unpack(self, data: bytes) -> tuple[int, tuple[float, ...]] | None:
        """
        Return ``(t_ns, values)`` of bytes in this layout, or None if they are not in it.

        Not in it: shorter, or other literal parts (frame, names, lengths, encapsulation).
        Longer is in it: rclpy's serializer reports a buffer up to 4 bytes per empty
        sequence longer than what it wrote (the size estimate aligns an empty float64
        sequence, the writer does not), and a CDR reader stops at the message's end.
        """
        fields = self._read(data)
        if fields is None:
            return None
        s0, s1 = self._stamp_slots
        return (fields[s0] * _NS + fields[s1],
                tuple(fields[i] for i in self._value_slots))

    def view(self, data: bytes) -> SimpleNamespace | None:
        """
        Return the message of bytes in this layout as a read-only look-alike, or None.

        A :class:`types.SimpleNamespace` tree with the message's field names (``header.stamp
        .sec``, ``name``, ``position``...), as :mod:`afm_ros.messages` reads messages.
        """
        fields = self._read(data)
        if fields is None:
            return None
        return self._view(iter([fields[i] for i in self._slots]))

    def probe(self) -> SimpleNamespace:
        """
        Return the message as :meth:`view` builds it, each float64 holding its value index.

        ``probe().wrench.force.z`` is the column of ``force.z`` in :meth:`read_rows`'s
        values; a JointState's ``probe().position`` lists its positions' columns.
        """
        return self._view(iter([0, 0, *range(self.size)]))

    def read_rows(self, rows: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """
        Read many messages at once: ``rows`` (n, m) uint8, one message per row, m >= nbytes.

        Returns ``(t_ns, values, ok)``: int64 stamps (n,), float64 values (n, size) in the
        order of :meth:`unpack`, and whether each row's fixed parts are this layout's (a
        row that is not has meaningless values), the same decision as :meth:`unpack`'s.
        """
        if rows.ndim != 2 or rows.shape[1] < self.nbytes:
            raise ValueError(f'rows of at least {self.nbytes} bytes needed, got {rows.shape}')
        ok = (rows[:, self._literal_at] == self._literal_bytes).all(axis=1)
        s, ns = self._stamp_at
        sec = np.ascontiguousarray(rows[:, s:s + 4]).view('<i4')[:, 0].astype(np.int64)
        nsec = np.ascontiguousarray(rows[:, ns:ns + 4]).view('<u4')[:, 0].astype(np.int64)
        at = self._value_at[:, None] + np.arange(8)
        values = np.ascontiguousarray(rows[:, at]).view('<f8').reshape(len(rows), self.size)
        return sec * _NS + nsec, values, ok

    def _read(self, data: bytes) -> tuple[Any, ...] | None:
        """Return every struct field of ``data``, or None if its fixed parts are not ours."""
        if len(data) < self.nbytes:
            return None
        fields = self._struct.unpack_from(data)
        return fields if self._literals(fields) == self._expected else None


class LayoutCache:
    """
    Layouts of one message kind whose fixed parts depend on a key (e.g. joint names).

    ``template(key)`` builds the template message of ``key``; at most ``limit`` layouts are
    kept (a controller whose diagnostics change their names every tick recompiles, it does
    not grow memory).
    """

    def __init__(self, template: Callable[[Any], Any], limit: int = 8) -> None:
        self._template = template
        self._limit = limit
        self._layouts: dict[Any, Layout] = {}

    def __call__(self, key: Any) -> Layout:
        layout = self._layouts.get(key)
        if layout is None:
            if len(self._layouts) >= self._limit:
                self._layouts.clear()
            layout = self._layouts[key] = Layout(self._template(key))
        return layout


#: ros2msg field types -> rosidl's names, for the ones a layout takes; others pass through
#: (and :class:`Layout` refuses them).
_ROSIDL = {'float64': 'double', 'string': 'string', 'float64[]': 'sequence<double>',
           'string[]': 'sequence<string>', 'Header': 'std_msgs/Header',
           'time': TIME_TYPE}
_SEPARATOR = re.compile(r'^={3,}\s*$', re.MULTILINE)


def _short(name: str) -> str:
    package, _, rest = name.partition('/')
    return f'{package}/{rest.rpartition("/")[2]}'


def _definitions(schema_name: str, text: str) -> dict[str, dict[str, str]]:
    """Return the fields (name -> rosidl type) of every message a ``ros2msg`` schema defines."""
    found: dict[str, dict[str, str]] = {}
    current = _short(schema_name)
    for block in _SEPARATOR.split(text):
        lines = block.strip().splitlines()
        if lines and lines[0].startswith('MSG:'):
            current, lines = _short(lines[0][4:].strip()), lines[1:]
        package = current.partition('/')[0]
        fields: dict[str, str] = {}
        for line in lines:
            parts = line.partition('#')[0].split()
            if not parts:
                continue
            if len(parts) < 2:
                raise TypeError(f'{schema_name}: cannot read the schema line {line!r}')
            kind, name = parts[0], parts[1]
            if '=' in name or (len(parts) > 2 and parts[2].startswith('=')):
                continue  # a constant, not a field
            kind = _ROSIDL.get(kind, kind)
            if kind[0].isupper():  # a type of the same package
                kind = f'{package}/{kind}'
            fields[name] = kind
        found[current] = fields
    return found


class _SchemaTemplate:
    """A decoded message seen as a :class:`Layout` template, its types from the schema."""

    def __init__(self, definitions: dict[str, dict[str, str]], name: str, value: Any) -> None:
        if name not in definitions:
            raise TypeError(f'the schema does not define {name}')
        self._fields = definitions[name]
        self._definitions = definitions
        self._value = value

    def get_fields_and_field_types(self) -> dict[str, str]:
        return dict(self._fields)

    def __getattr__(self, field: str) -> Any:
        kind = self.__dict__['_fields'][field]
        value = getattr(self.__dict__['_value'], field)
        if '/' in kind and kind != TIME_TYPE:  # the stamp is slots: its value is not read
            return _SchemaTemplate(self.__dict__['_definitions'], kind, value)
        return value


def schema_template(schema_name: str, schema_text: str, message: Any) -> Any:
    """
    Return ``message`` (decoded, e.g. by mcap-ros2-support) as a :class:`Layout` template.

    ``schema_name``/``schema_text``: its type (``pkg/msg/Name``) and ``ros2msg``
    definition with the nested ones (what a bag stores); TypeError if it cannot be read.
    """
    return _SchemaTemplate(_definitions(schema_name, schema_text), _short(schema_name),
                           message)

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
The CDR bytes of the workcell's per-tick messages, packed and read with one ``struct`` call.

Every control period the workcell's nodes publish about nine messages and take five. Built
as rclpy message objects, one publish costs 25-29 us (a 15 us constructor with a type check
per field setter, then the conversion to C and the serialization) and one typed take ~40 us
more than a raw one (measured on the 2-vCPU machine, ``JointState`` of /tip_state:
build + publish 29.1 us, publishing ready CDR bytes 2.4 us; publish + take typed 89.5 us,
bytes + raw take 21.1 us). The generic CDR libraries are no faster per message
(``rclpy.serialization.deserialize_message`` 17 us, mcap-ros2-support 14-19 us, rosbags
11 us to build and serialize), since they walk the message definition field by field.

But these messages have a fixed shape: their frame, joint names and sequence lengths never
change within a run, only the stamp and the float64 values do. :class:`Layout` compiles that
shape, once, from a template message built by the ordinary typed builders
(:mod:`afm_ros.nodes.convert`), into one :class:`struct.Struct`: the fixed parts (the
encapsulation header, strings, sequence lengths) as literal bytes, the alignment padding as
pad bytes, and one slot per float64 and for the stamp. Packing a message is then one
``struct.pack`` (~1 us); reading one is one ``unpack_from`` and a comparison of the literal
parts with the template's. Publishers accept the bytes (``Publisher.publish(bytes)``) and
raw subscriptions deliver them (``raw=True``), so what goes on the wire is the standard CDR
any ROS 2 reader decodes: the tests check the bytes against rclpy's own serializer and
deserializer.

The encoding is classic little-endian CDR (XCDR1, encapsulation ``00 01 00 00``), as
rmw_fastrtps writes ROS 2 messages: primitives aligned to their size counted from the end of
the 4-byte encapsulation header, strings and sequences as a uint32 length followed by the
elements (strings with their NUL). Padding is written as zeros; reading ignores it (Fast
CDR leaves it uninitialized).

A received message whose fixed parts differ from the template (another frame, other joint
names, other sequence lengths, big-endian CDR: e.g. an outside node's) is not refused: it is
read by rclpy's generic deserializer (:meth:`Codec.decode`), and the node's own checks see
the same fields either way.
"""
from __future__ import annotations

import operator
import struct
from types import SimpleNamespace
from typing import Any, Callable, Sequence

from rclpy.serialization import deserialize_message

#: Little-endian classic CDR (XCDR1) with no options: what rmw_fastrtps writes.
ENCAPSULATION = b'\x00\x01\x00\x00'
#: The message type of the stamp slot: exactly one field of this type per layout.
TIME_TYPE = 'builtin_interfaces/Time'
#: Nanoseconds per second (the stamp slot holds ``sec``, ``nanosec``).
_NS = 1_000_000_000


class WireError(ValueError):
    """A message's bytes do not decode as its type."""


class _Builder:
    """
    Walks a template message and writes the struct format of its CDR layout.

    ``fmt`` parts, ``literals`` (struct argument index -> bytes), ``slots`` (struct argument
    index of every float64 and of the stamp's sec and nanosec, in field order) and the
    ``shape``: how :meth:`Layout.view` rebuilds the message from the values.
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
                raise TypeError('a wire layout holds one builtin_interfaces/Time (the stamp)')
            self.stamp_at = len([a for a in self.args if a is None])
            self.slot('i', 4)
            self.slot('I', 4)
            return lambda values: SimpleNamespace(sec=next(values), nanosec=next(values))
        if kind == 'double':
            self.slot('d', 8)
            return lambda values: next(values)
        if kind == 'string':
            self.string(value)
            return lambda values, text=str(value): text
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
        raise TypeError(f'no wire layout for a field of type {kind}')


class Layout:
    """
    The fixed CDR shape of one message: pack a stamp and float64 values, read them back.

    ``template``: an rclpy message whose strings and sequence lengths are those of every
    message packed with the layout; its float64 fields, in field order (depth first), are
    the values (:attr:`size` of them), and its one ``builtin_interfaces/Time`` field the
    stamp.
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
            raise TypeError('the stamp must come before every float64 of a wire layout')
        self.size = len(self._value_slots)
        self.nbytes = self._struct.size
        #: Indices of the alignment bytes: zero when packed, ignored when read.
        self.padding = tuple(b.padding)
        lits = [i for i, a in enumerate(b.args) if a is not None]
        self._literals = operator.itemgetter(*lits)
        self._expected = tuple(b.args[i] for i in lits)

    def pack(self, t_ns: int, values: Sequence[float]) -> bytes:
        """Return the CDR bytes of the template with stamp ``t_ns`` and ``values``."""
        if len(values) != self.size:
            raise ValueError(f'{self.type.__name__} layout takes {self.size} values, '
                             f'got {len(values)}')
        args = list(self._args)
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
        if len(data) < self.nbytes:
            return None
        fields = self._struct.unpack_from(data)
        if self._literals(fields) != self._expected:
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
        if len(data) < self.nbytes:
            return None
        fields = self._struct.unpack_from(data)
        if self._literals(fields) != self._expected:
            return None
        slots = self._stamp_slots + self._value_slots
        return self._view(iter([fields[i] for i in slots]))


class Codec:
    """
    Read a subscription's raw bytes: :class:`Layout` when they fit it, rclpy otherwise.

    ``layout``: the shape the workcell's own publishers write; rclpy's generic deserializer
    of the layout's message type reads anything else of the type.
    """

    def __init__(self, topic: str, layout: Layout) -> None:
        self.topic = topic
        self.layout = layout

    def decode(self, data: bytes) -> Any:
        """Return the message (a look-alike or an rclpy message); WireError if it is not."""
        view = self.layout.view(data)
        if view is not None:
            return view
        try:
            return deserialize_message(data, self.layout.type)
        except Exception as exc:  # rclpy raises several kinds for bad CDR
            raise WireError(f'{self.topic}: a message of {len(data)} bytes does not decode '
                            f'as {self.layout.type.__name__} ({exc})') from None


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

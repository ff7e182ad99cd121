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
Decode a bag's CDR messages in plain Python (no rclpy, no message package).

mcap-ros2-support builds one decoder per message type from the ``ros2msg`` schema the
writer stores with the full nested definitions (:mod:`afm_ros.bag.schema`). Decoded
messages have ROS's field names, so :mod:`afm_ros.messages` reads them as it reads rclpy
messages; floats come back bit for bit (CDR stores IEEE doubles).

A topic's messages mostly share one shape (the workcell's per-tick messages always do):
after the first, each is read through the :class:`afm_ros.cdr.Layout` of that shape, one
``struct`` call instead of the generic decoder's field-by-field walk (~6 us against ~14 us
for a /tip_state JointState, measured); a message of another shape, or of a type no layout
takes, goes through the generic decoder, which also gives the topic's new shape
(:class:`_Shapes`).
Both give the same fields and values (test/test_bag_roundtrip.py).
"""
from __future__ import annotations

from collections.abc import Iterable, Iterator
from pathlib import Path
import struct
from typing import Any, Callable

from mcap.records import Schema
from mcap_ros2.decoder import DecoderFactory

from afm_ros import cdr
from afm_ros.bag import BagError
from afm_ros.bag.names import bag_namespace, contract_name, to_bag
from afm_ros.bag.reader import read_messages, schemas

Decoder = Callable[[bytes], Any]
#: Shapes a topic may take before its messages are left to the generic decoder alone (a
#: topic whose shape changes every message would compile a layout per message).
MAX_SHAPES = 8


class _Shapes:
    """The layout of a topic's current message shape, learnt from decoded messages."""

    def __init__(self, schema: Schema | None) -> None:
        self.schema = schema
        self.layout: cdr.Layout | None = None
        self.learnt = 0

    def view(self, data: bytes) -> Any:
        return None if self.layout is None else self.layout.view(data)

    def learn(self, data: bytes, message: Any) -> None:
        """Take the shape of ``message`` (``data`` decoded generically), if it reads back."""
        if self.learnt >= MAX_SHAPES or self.schema is None:
            return
        self.learnt += 1
        self.layout = layout_of(self.schema, data, message)
        if self.layout is None:
            self.learnt = MAX_SHAPES  # a type no layout takes, or one it misreads


def layout_of(schema: Schema, data: bytes, message: Any) -> cdr.Layout | None:
    """
    Return the layout of ``message`` (``data`` decoded generically), None if there is none.

    None for a type no layout takes, and for a layout that does not read this very message
    back as the generic decoder did.
    """
    try:
        layout = cdr.Layout(cdr.schema_template(schema.name, schema.data.decode('utf-8'),
                                                message))
    except (TypeError, AttributeError, KeyError, ValueError, UnicodeDecodeError):
        return None
    view = layout.view(data)
    if view is None or any(repr(mine) != repr(theirs)
                           for mine, theirs in _leaves(view, message)):
        return None
    return layout


def _leaves(view: Any, message: Any) -> Iterator[tuple[Any, Any]]:
    """Yield (view's, message's) value of every leaf field of a layout's view."""
    for name, mine in vars(view).items():
        theirs = getattr(message, name)
        if hasattr(mine, '__dict__'):
            yield from _leaves(mine, theirs)
        elif isinstance(mine, list):
            yield mine, list(theirs)
        else:
            yield mine, theirs


def generic_decoder(msgtype: str, schema: Schema | None, path: str | Path) -> Decoder:
    """Return mcap-ros2-support's decoder of ``msgtype``; BagError naming what is wrong."""
    if schema is None or schema.encoding != 'ros2msg':
        raise BagError(f'{path}: no ros2msg schema for {msgtype}; cannot decode it')
    try:
        # One factory per type: a factory caches by schema id, which is per file.
        decoder = DecoderFactory().decoder_for('cdr', schema)
    except Exception as exc:  # the schema text fails to parse in many ways
        raise BagError(f'{path}: the schema of {msgtype} does not parse: {exc}') from None
    if decoder is None:
        raise BagError(f'{path}: no CDR decoder for {msgtype}')
    return decoder


def decode(path: str | Path,
           topics: Iterable[str] | None = None) -> Iterator[tuple[str, Any, int]]:
    """
    Yield ``(topic, message, log_time_ns)`` for the bag's messages, in log-time order.

    Contract topics are named and yielded by their contract names (``/tip_state``) in a
    namespaced bag too (:mod:`afm_ros.bag.names`: ``/cell1/tip_state`` is read as
    ``/tip_state``). Unknown ``topics`` raise :class:`~afm_ros.bag.BagError` before the first
    message, as :func:`afm_ros.bag.reader.read_messages` does; so does a message that does
    not decode.
    """
    known = schemas(path)
    ns = bag_namespace(path)
    wanted = None if topics is None else [to_bag(t, ns) for t in topics]
    decoders: dict[str, Decoder] = {}
    shapes: dict[str, _Shapes] = {}
    for msg in read_messages(path, wanted):
        shape = shapes.get(msg.topic)
        if shape is None:
            shape = shapes[msg.topic] = _Shapes(known.get(msg.type))
        value = shape.view(msg.data)
        if value is None:
            decoder = decoders.get(msg.type)
            if decoder is None:
                decoder = decoders[msg.type] = generic_decoder(msg.type, known.get(msg.type), path)
            try:
                value = decoder(msg.data)
            except Exception as exc:  # truncated or foreign CDR fails in many ways
                raise BagError(f'{path}: a {msg.type} message on {msg.topic} does not '
                               f'decode ({exc})') from None
            shape.learn(msg.data, value)
        yield contract_name(msg.topic, ns), value, msg.log_time_ns


def header_stamp_ns(data: bytes) -> int:
    """
    Return the ``header.stamp`` (ns) of a CDR message whose first field is a std_msgs/Header.

    The stamp (int32 sec, uint32 nanosec) follows the 4-byte encapsulation header, whose
    second byte says the byte order (1: little endian); no decoder is needed, so a raw
    subscription can read the tick an answer is for in a microsecond.
    """
    if len(data) < 12:
        raise BagError(f'a {len(data)}-byte CDR message has no header stamp')
    sec, nanosec = struct.unpack('<iI' if data[1] & 1 else '>iI', data[4:12])
    return sec * 1_000_000_000 + nanosec

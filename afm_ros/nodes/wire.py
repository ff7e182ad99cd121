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
(``rclpy.serialization.deserialize_message`` 17 us, mcap-ros2-support 14 us to decode and
19 us to encode, rosbags 11 us to build and serialize), since they walk the message
definition field by field.

But these messages have a fixed shape: their frame, joint names and sequence lengths never
change within a run, only the stamp and the float64 values do. :class:`afm_ros.cdr.Layout`
compiles that shape, once, from a template message built by the ordinary typed builders
(:mod:`afm_ros.nodes.convert`), into one :class:`struct.Struct` (~1 us to pack, one
``unpack_from`` to read). Publishers accept the bytes (``Publisher.publish(bytes)``) and
raw subscriptions deliver them (``raw=True``), so what goes on the wire is the standard CDR
any ROS 2 reader decodes: the tests check the bytes against rclpy's own serializer and
deserializer and mcap-ros2-support's decoder.

A received message whose fixed parts differ from the template (another frame, other joint
names, other sequence lengths, big-endian CDR: e.g. an outside node's) is not refused: it is
read by rclpy's generic deserializer (:meth:`Codec.decode`), and the node's own checks see
the same fields either way.
"""
from __future__ import annotations

from typing import Any

from rclpy.serialization import deserialize_message

from afm_ros.cdr import Layout


class WireError(ValueError):
    """A message's bytes do not decode as its type."""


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

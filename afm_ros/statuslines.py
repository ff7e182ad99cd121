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
statuslines: the one reader of the machine-read status lines in the nodes' logs.

The nodes log their status lines (the plant's ``ready memory ...``, ``progress T_NOW_NS
T_END_NS``, ``completed K of N periods``, ``exit memory ...``, ``published /clock=5 ...``;
the player's ``player ready`` and ``player done (...)``; every node's ``teardown: exit N``,
:func:`teardown_code`) through their rclpy loggers, so
they reach /rosout and the console in rcutils' format, by default :data:`CONSOLE_FORMAT`
(``[INFO] [1735000000.123456789] [plant_node]: published /clock=5 ...``). The launcher
pins that format for its children (:func:`afm_ros.launcher.run_environment`), so their
logs parse whatever the user's ``RCUTILS_CONSOLE_OUTPUT_FORMAT`` says.

:func:`parse` takes the rcutils prefix off a line: ``[SEVERITY] [TIME] [LOGGER]: `` (the
time may be missing, as in ``[{severity}] [{name}]: {message}``), and colour codes
(``RCUTILS_COLORIZED_OUTPUT=1``). A line without that prefix is a message as it is, so
the logs of the nodes that printed their status lines (before they logged them) still
parse. Pure Python: no ROS import.
"""
from __future__ import annotations

from dataclasses import dataclass
import re

__all__ = ['CONSOLE_FORMAT', 'LogLine', 'TEARDOWN', 'message', 'parse', 'status_lines',
           'teardown_code']

#: rcutils' default console format, which the launcher sets for its children.
CONSOLE_FORMAT = '[{severity}] [{time}] [{name}]: {message}'

#: The severities rcutils prints in ``{severity}``.
SEVERITIES = ('DEBUG', 'INFO', 'WARN', 'ERROR', 'FATAL')

#: The status line a node logs when its work is done and every reader acknowledged what it
#: published, just before it destroys its DDS entities: ``teardown: exit N``, N the exit
#: code it is about to return (:func:`afm_ros.nodes.runtime.run_node`).
TEARDOWN = 'teardown: exit '

_ANSI = re.compile(r'\x1b\[[0-9;]*m')
_PREFIX = re.compile(r'\[(?P<severity>' + '|'.join(SEVERITIES) + r')\] '
                     r'(?:\[(?P<time>[0-9.]+)\] )?\[(?P<name>[^\]\s]*)\]: ')


@dataclass(frozen=True)
class LogLine:
    """
    One console line: its message and, when it had the rcutils prefix, what that said.

    ``time`` is the log time in seconds (``{time}``; ``{time_as_nanoseconds}`` is
    converted); ``severity``, ``time`` and ``name`` (the logger: ``plant_node``,
    ``cell1.plant_node`` in a namespace) are None for a bare line.
    """

    message: str
    severity: str | None = None
    time: float | None = None
    name: str | None = None

    def is_from(self, logger: str) -> bool:
        """Whether the node ``logger`` (in any namespace) logged it; True for a bare line."""
        return self.name is None or self.name == logger or self.name.endswith('.' + logger)


def _seconds(text: str | None) -> float | None:
    if not text:
        return None
    if '.' in text:
        return float(text)
    return int(text) * 1e-9  # {time_as_nanoseconds}


def parse(line: str) -> LogLine:
    """Split ``line`` (one line, its newline optional) into the rcutils prefix and message."""
    line = _ANSI.sub('', line.rstrip('\r\n'))
    match = _PREFIX.match(line)
    if match is None:
        return LogLine(line)
    return LogLine(line[match.end():], match['severity'], _seconds(match['time']),
                   match['name'])


def message(line: str) -> str:
    """Return the message of ``line``: the line without its rcutils prefix, if it had one."""
    return parse(line).message


def status_lines(text: str, prefix: str, logger: str | None = None) -> list[str]:
    """
    Return the messages in the log ``text`` that start with ``prefix``, in their order.

    With ``logger`` only the lines of that node (in any namespace; and bare lines): a
    composed process's log also holds the controller's and the trajectory's.
    """
    found = []
    for line in text.splitlines():
        parsed = parse(line)
        if parsed.message.startswith(prefix) and (logger is None or parsed.is_from(logger)):
            found.append(parsed.message)
    return found


def teardown_code(line: str) -> int | None:
    """Return N of a ``teardown: exit N`` line (:data:`TEARDOWN`), None for any other line."""
    text = parse(line).message
    if not text.startswith(TEARDOWN):
        return None
    try:
        return int(text[len(TEARDOWN):].split()[0])
    except (IndexError, ValueError):
        return None

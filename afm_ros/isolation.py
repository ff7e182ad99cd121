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
A workcell run's isolation: its own ROS domain, discovery on this machine only (pure).

Without ``--domain-id`` the launcher picks a domain nobody on this machine uses
(:func:`pick_domain`: no DDS port of that domain bound, and a lease no other launcher
holds), whatever ``ROS_DOMAIN_ID`` the caller's shell has; the nodes' discovery is
``LOCALHOST`` and ``ROS_STATIC_PEERS`` is cleared unless the user widens it explicitly
(:func:`discovery_environment`).

Domain IDs (ROS 2 docs, "The ROS_DOMAIN_ID"): a participant of domain d uses UDP ports
7400 + 250 d + (0..249); on Linux 0-101 and 215-232 keep those ports out of the kernel's
ephemeral range (32768-60999); 102-214 work but may collide with an ephemeral port another
program holds (accepted with a warning); above 232 the ports exceed 65535 (rejected).
"""
from __future__ import annotations

import fcntl
from pathlib import Path
import tempfile
from typing import IO

#: The largest domain ID whose ports fit in 16 bits (7400 + 250 * 232 + 249 < 65536).
MAX_DOMAIN_ID = 232
#: Domain IDs whose ports stay outside Linux's ephemeral port range.
SAFE_DOMAINS = tuple(range(0, 102)) + tuple(range(215, MAX_DOMAIN_ID + 1))
#: The order the launcher tries: 215-232 first (a lone test suite run, test/rosutil.py,
#: takes them from 228 down, and only for its test ids 102-115), then 101 down to 1 (0 is
#: everybody's default).
PICK_ORDER = tuple(range(215, MAX_DOMAIN_ID + 1)) + tuple(range(101, 0, -1))
#: RTPS port mapping (DDS-RTPS 9.6.1.1, Fast DDS defaults): PB + DG * domain.
PORT_BASE, DOMAIN_GAIN = 7400, 250
#: Discovery ranges ``ROS_AUTOMATIC_DISCOVERY_RANGE`` accepts.
DISCOVERY_RANGES = ('localhost', 'subnet', 'system_default', 'off')


def check_domain_id(domain_id: int) -> str | None:
    """
    Validate ``domain_id``; return a warning for one outside the safe ranges, else None.

    Raises ValueError, with the valid ranges, for one no DDS participant can use.
    """
    if not 0 <= domain_id <= MAX_DOMAIN_ID:
        raise ValueError(f'--domain-id {domain_id} is out of range: ROS 2 domain IDs are '
                         f'0-{MAX_DOMAIN_ID} (0-101 and 215-232 on Linux; see ROS 2 docs, '
                         f'"The ROS_DOMAIN_ID")')
    if domain_id not in SAFE_DOMAINS:
        return (f'domain {domain_id} uses UDP ports {domain_ports(domain_id).start}-'
                f"{domain_ports(domain_id).stop - 1}, inside Linux's ephemeral range: "
                f'another program may hold one (0-101 and 215-232 are safe)')
    return None


def domain_ports(domain_id: int) -> range:
    """Return the UDP ports DDS participants of ``domain_id`` bind."""
    start = PORT_BASE + DOMAIN_GAIN * domain_id
    return range(start, start + DOMAIN_GAIN)


def bound_udp_ports(tables: tuple[str, ...] = ('/proc/net/udp', '/proc/net/udp6')) -> set[int]:
    """Return the local UDP ports bound on this machine (its network namespace)."""
    ports = set()
    for table in tables:
        try:
            lines = Path(table).read_text().splitlines()[1:]
        except OSError:
            continue
        for line in lines:
            fields = line.split()
            if len(fields) > 1 and ':' in fields[1]:
                ports.add(int(fields[1].rsplit(':', 1)[1], 16))
    return ports


def domain_in_use(domain_id: int, bound: set[int] | None = None) -> bool:
    """Whether a DDS participant of ``domain_id`` runs on this machine (a port of it bound)."""
    bound = bound_udp_ports() if bound is None else bound
    return any(port in bound for port in domain_ports(domain_id))


def _lease(domain_id: int, folder: Path) -> IO[str] | None:
    """Take the exclusive lease of ``domain_id`` (an flock the kernel drops at exit)."""
    handle = open(folder / f'afm_ros_domain.{domain_id}.lock', 'a')
    try:
        fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        handle.close()
        return None
    return handle


def pick_domain(folder: Path | None = None,
                candidates: tuple[int, ...] = PICK_ORDER) -> tuple[int, IO[str]]:
    """
    Pick a domain ID no participant on this machine uses; return it and its lease.

    A candidate must have none of its ports bound (:func:`domain_in_use`) and a lease
    (``afm_ros_domain.<id>.lock`` in the temporary folder) no other launcher holds; the
    caller keeps the returned handle open for the run (two launchers starting together
    cannot pick the same domain before either's nodes bind its ports). Raises
    RuntimeError when every candidate is taken.
    """
    folder = Path(tempfile.gettempdir()) if folder is None else folder
    bound = bound_udp_ports()
    for domain_id in candidates:
        if domain_in_use(domain_id, bound):
            continue
        handle = _lease(domain_id, folder)
        if handle is not None:
            return domain_id, handle
    raise RuntimeError('no free ROS domain ID on this machine (every candidate has a '
                       'participant or a lease); pass --domain-id')


def discovery_environment(env: dict[str, str], discovery: str = 'localhost',
                          static_peers: str | None = None) -> dict[str, str]:
    """
    Set the discovery variables of a run's environment ``env`` (in place); return it.

    ``ROS_AUTOMATIC_DISCOVERY_RANGE`` becomes ``discovery`` (upper case), whatever the
    caller's shell had; ``ROS_STATIC_PEERS`` becomes ``static_peers`` (removed when None)
    and the deprecated ``ROS_LOCALHOST_ONLY`` (which overrides the range) is removed.
    """
    if discovery not in DISCOVERY_RANGES:
        raise ValueError(f'discovery range {discovery!r}: one of {", ".join(DISCOVERY_RANGES)}')
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = discovery.upper()
    env.pop('ROS_LOCALHOST_ONLY', None)
    if static_peers:
        env['ROS_STATIC_PEERS'] = static_peers
    else:
        env.pop('ROS_STATIC_PEERS', None)
    return env

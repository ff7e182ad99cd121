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
The launcher's node processes: start, tee, stop, die with the launcher, clean up (pure).

Each node runs in its own process group, its output teed to a log file. A node gets
SIGTERM the moment the launcher dies, however it dies (``prctl(PR_SET_PDEATHSIG)``, set
between fork and exec), so that a SIGKILLed launcher leaves no node running (the recorder
finalizes its bag on SIGTERM). A node that was SIGKILLed leaves its Fast DDS shared-memory
files in /dev/shm; :func:`remove_stale_shm` removes the ones of the run that no live
process holds.
"""
from __future__ import annotations

import ctypes
import ctypes.util
import fcntl
import os
from pathlib import Path
import queue
import re
import signal
import subprocess
import threading

STOP_TIMEOUT = 10.0
#: linux/prctl.h.
PR_SET_PDEATHSIG = 1
SHM = Path('/dev/shm')
#: Fast DDS's shared-memory files (its ``fastdds shm clean`` names): a segment
#: ``fastdds_<16 hex>`` with its lock ``..._el``; a port ``fastdds_port<N>`` with its
#: lock ``..._el`` (or ``_sl``) and its mutex ``sem.fastdds_port<N>_mutex``. The owner
#: holds an flock on the lock file while it lives.
SHM_LOCK = re.compile(r'^(fastdds_[0-9a-f]{16}|fastdds_port\d{1,5})_(el|sl)$')


def _prctl():
    """Return libc's ``prctl`` (looked up in the launcher, not between fork and exec)."""
    try:
        libc = ctypes.CDLL(ctypes.util.find_library('c') or 'libc.so.6', use_errno=True)
        return libc.prctl
    except (OSError, AttributeError):
        return None


_PRCTL = _prctl()


def die_with_parent(parent: int, niceness: int = 0):
    """
    Return a ``preexec_fn`` for a child that gets SIGTERM when ``parent`` dies.

    A parent that died before the call (the child then already belongs to another
    process) makes the child exit at once. Without prctl (not Linux) the nodes' own
    parent check (nodes/runtime.py) still stops them, within a fraction of a second.
    """
    def setup() -> None:
        if _PRCTL is not None:
            _PRCTL(PR_SET_PDEATHSIG, int(signal.SIGTERM), 0, 0, 0)
        if os.getppid() != parent:
            os._exit(1)
        if niceness:
            os.nice(niceness)
    return setup


class Process:
    """One node process in its own process group, its output teed to a log file."""

    def __init__(self, name: str, cmd: list[str], env: dict[str, str], log_dir: Path,
                 lines: queue.Queue | None = None, niceness: int = 0) -> None:
        self.name = name
        self.log_path = log_dir / f'{name}.log'
        self._log = open(self.log_path, 'w')
        self.proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE,
                                     stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                     start_new_session=True, text=True, bufsize=1,
                                     preexec_fn=die_with_parent(os.getpid(), niceness))
        self._interrupted = False
        self._thread = threading.Thread(target=self._pump, args=(lines,), daemon=True)
        self._thread.start()

    def _pump(self, lines: queue.Queue | None) -> None:
        for line in self.proc.stdout:
            self._log.write(line)
            self._log.flush()
            if lines is not None:
                lines.put((self.name, line.rstrip('\n')))

    def poll(self) -> int | None:
        return self.proc.poll()

    def interrupt(self) -> None:
        """Send SIGINT to the group once (if it still runs); :meth:`stop` waits for it."""
        if self.proc.poll() is None and not self._interrupted:
            self._interrupted = True
            try:
                os.killpg(self.proc.pid, signal.SIGINT)
            except ProcessLookupError:
                pass

    @property
    def interrupted(self) -> bool:
        """Whether the launcher sent this process its stop signal."""
        return self._interrupted

    def stop(self, timeout: float = STOP_TIMEOUT) -> int:
        """SIGINT the group, then SIGKILL after ``timeout``; return the exit code."""
        if self.proc.poll() is None:
            try:
                self.interrupt()
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait()
            except ProcessLookupError:
                pass
        self._thread.join(timeout=2.0)
        self._log.close()
        return self.proc.returncode

    def tail(self, n: int = 5) -> str:
        try:
            return '\n'.join(self.log_path.read_text().splitlines()[-n:])
        except OSError:
            return ''


def shm_files(folder: Path = SHM) -> set[str]:
    """Return the names of the Fast DDS shared-memory files in ``folder``."""
    try:
        return {p.name for p in folder.iterdir() if p.name.startswith(('fastdds_',
                                                                       'sem.fastdds_'))}
    except OSError:
        return set()


def _held(path: Path) -> bool:
    """Whether a live process holds an flock on ``path`` (Fast DDS's owner lock)."""
    try:
        with open(path, 'ab') as handle:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        return True
    return False


def remove_stale_shm(before: set[str], folder: Path = SHM) -> list[str]:
    """
    Remove the Fast DDS files created since ``before`` whose owner is gone; return them.

    Only files not in ``before`` (the snapshot taken when the run started: created by the
    run's own nodes, or at least during it) and only those whose lock file no live process
    holds: what ``fastdds shm clean`` would remove, restricted to this run.
    """
    removed = []
    for name in sorted(shm_files(folder) - before):
        match = SHM_LOCK.match(name)
        if match is None or _held(folder / name):
            continue
        base = match.group(1)
        related = [name, base] + ([f'sem.{base}_mutex'] if base.startswith('fastdds_port')
                                  else [])
        for item in related:
            try:
                (folder / item).unlink()
                removed.append(item)
            except FileNotFoundError:
                pass
    return removed

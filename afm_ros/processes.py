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

The exit codes of the nodes (:data:`EXIT_MEANINGS`, :func:`signal_exit_code`; the nodes
take them from nodes/runtime.py) and of the launcher (:data:`RUN_CODES`), and how a run
ended (:func:`run_ending`): complete, stopped early by a signal (naming the node, the
signal and the plant's tick), a watchdog, or a node failure.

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
import time
from typing import Any, Callable

from afm_ros.statuslines import parse, status_lines, teardown_code

STOP_TIMEOUT = 10.0
#: Seconds between the SIGUSR1 (stack dump) and the SIGKILL of a node that did not stop.
STACK_DUMP_WAIT = 1.5
#: Exit codes of the nodes (the launcher names them in its summary).
EXIT_OK, EXIT_CONFIG, EXIT_WATCHDOG, EXIT_BAD_INPUT, EXIT_FAILURE = 0, 2, 3, 4, 5
#: A node stopped by signal N exits with EXIT_SIGNAL + N (130 for SIGINT, 143 for
#: SIGTERM), the shell's convention: distinct from every code above, so that a launcher
#: (or a user) tells "stopped early" from "done".
EXIT_SIGNAL = 128
#: What each exit code means, for usage texts and the launcher's summary.
EXIT_MEANINGS = {EXIT_OK: 'done', EXIT_CONFIG: 'configuration or command-line error',
                 EXIT_WATCHDOG: 'watchdog (a peer or reader missing)',
                 EXIT_BAD_INPUT: 'bad input message', EXIT_FAILURE: 'failure'}
#: The launcher's exit codes: how the run ended.
RUN_COMPLETE, RUN_FAILED, RUN_CONFIG, RUN_WATCHDOG, RUN_STOPPED = 0, 1, 2, 3, 4
RUN_CODES = {RUN_COMPLETE: 'complete (and the post-run checks passed)',
             RUN_FAILED: 'a node failed, or a post-run check did',
             RUN_CONFIG: 'rejected before anything started',
             RUN_WATCHDOG: 'a watchdog ended it (a peer stopped answering)',
             RUN_STOPPED: 'stopped early: a node got a signal'}
#: linux/prctl.h.
PR_SET_PDEATHSIG = 1
SHM = Path('/dev/shm')
#: Fast DDS's shared-memory files (its ``fastdds shm clean`` names): a segment
#: ``fastdds_<16 hex>`` with its lock ``..._el``; a port ``fastdds_port<N>`` with its
#: lock ``..._el`` (or ``_sl``) and its mutex ``sem.fastdds_port<N>_mutex``. The owner
#: holds an flock on the lock file while it lives.
SHM_LOCK = re.compile(r'^(fastdds_[0-9a-f]{16}|fastdds_port\d{1,5})_(el|sl)$')


def _prctl() -> Any:
    """Return libc's ``prctl`` (looked up in the launcher, not between fork and exec)."""
    try:
        libc = ctypes.CDLL(ctypes.util.find_library('c') or 'libc.so.6', use_errno=True)
        return libc.prctl
    except (OSError, AttributeError):
        return None


_PRCTL = _prctl()


def set_parent_death_signal(signum: int) -> bool:
    """Have this process get ``signum`` when its parent dies (Linux); True if set."""
    return _PRCTL is not None and _PRCTL(PR_SET_PDEATHSIG, int(signum), 0, 0, 0) == 0


def die_with_parent(parent: int, niceness: int = 0) -> Callable[[], None]:
    """
    Return a ``preexec_fn`` for a child that gets SIGTERM when ``parent`` dies.

    A parent that died before the call (the child then already belongs to another
    process) makes the child exit at once. The nodes also set it themselves
    (nodes/runtime.run_node, :func:`set_parent_death_signal`), for any parent.
    """
    def setup() -> None:
        # Default dispositions: a launcher started in the background by a shell script
        # inherits SIGINT ignored, and so did its nodes until their own handlers were
        # installed: a stop during their start-up (imports, seconds) was lost, the node
        # ran on, deaf, until the SIGKILL, with an empty log. With SIG_DFL, Python's
        # KeyboardInterrupt ends it at once.
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, signal.SIG_DFL)
        if _PRCTL is not None:
            _PRCTL(PR_SET_PDEATHSIG, int(signal.SIGTERM), 0, 0, 0)
        if os.getppid() != parent:
            os._exit(1)
        if niceness:
            os.nice(niceness)
    return setup


def signal_exit_code(signum: int) -> int:
    """Exit code of a node stopped by signal ``signum``: :data:`EXIT_SIGNAL` + ``signum``."""
    return EXIT_SIGNAL + int(signum)


def describe_exit(code: int | None) -> str:
    """Say what a node's exit status means (a negative one: killed by that signal)."""
    if code is None:
        return 'still running'
    if code < 0:
        return f'killed by {signal_name(-code)}'
    if code > EXIT_SIGNAL:
        return f'stopped by {signal_name(code - EXIT_SIGNAL)}'
    return EXIT_MEANINGS.get(code, 'error')


def signal_name(signum: int) -> str:
    """Return the name of signal ``signum`` (SIGTERM), or "signal N"."""
    try:
        return signal.Signals(signum).name
    except ValueError:
        return f'signal {signum}'


class Process:
    """One node process in its own process group, its output teed to a log file."""

    def __init__(self, name: str, cmd: list[str], env: dict[str, str], log_dir: Path,
                 lines: queue.Queue[tuple[str, str]] | None = None, niceness: int = 0) -> None:
        self.name = name
        self.log_path = log_dir / f'{name}.log'
        self._log = open(self.log_path, 'w')
        self.proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE,
                                     stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                     start_new_session=True, text=True, bufsize=1,
                                     preexec_fn=die_with_parent(os.getpid(), niceness))
        self._interrupted = False
        #: The code of the node's ``teardown: exit N`` line (work done, every reader
        #: acknowledged), and when it came (time.monotonic()); None before.
        self.reported_exit: int | None = None
        self.reported_at: float | None = None
        self._thread = threading.Thread(target=self._pump, args=(lines,), daemon=True)
        self._thread.start()

    def _pump(self, lines: queue.Queue[tuple[str, str]] | None) -> None:
        assert self.proc.stdout is not None  # Popen(stdout=PIPE)
        for line in self.proc.stdout:
            self._log.write(line)
            self._log.flush()
            code = teardown_code(line)
            if code is not None:
                self.reported_exit, self.reported_at = code, time.monotonic()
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

    def stop(self, timeout: float = STOP_TIMEOUT) -> int | None:
        """
        SIGINT the group, then SIGKILL after ``timeout``; return the exit code.

        Before the SIGKILL the node gets SIGUSR1 (:data:`STACK_DUMP_WAIT` ahead): a node
        run by nodes/runtime.run_node then writes every thread's stack to its log, from C
        (faulthandler), even when it hangs with the GIL held, so that its log says where.

        A node killed after its ``teardown: exit N`` line (its work done and every reader's
        acknowledgement in: the hang was in destroying its DDS entities) returns N
        (:attr:`exit_code`, :attr:`killed_in_teardown`); any other killed node -SIGKILL.
        """
        if self.proc.poll() is None:
            try:
                self.interrupt()
                try:
                    self.proc.wait(max(0.0, timeout - STACK_DUMP_WAIT))
                except subprocess.TimeoutExpired:
                    os.kill(self.proc.pid, signal.SIGUSR1)
                    self.proc.wait(STACK_DUMP_WAIT)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait()
            except ProcessLookupError:
                pass
        self._thread.join(timeout=2.0)
        self._log.close()
        return self.exit_code

    @property
    def killed_in_teardown(self) -> bool:
        """Whether the node was killed after it reported its exit (``teardown: exit N``)."""
        return self.proc.returncode == -signal.SIGKILL and self.reported_exit is not None

    @property
    def exit_code(self) -> int | None:
        """Return the exit code, or the reported one of a node killed in its teardown."""
        return self.reported_exit if self.killed_in_teardown else self.proc.returncode

    def tail(self, n: int = 5) -> str:
        try:
            return '\n'.join(self.log_path.read_text().splitlines()[-n:])
        except OSError:
            return ''


def stop_all(procs: dict[str, Process], peers: list[str], failed: list[str],
             interrupted: bool) -> None:
    """
    Stop every process; add to ``failed`` those that exit with an error.

    The nodes stop together (SIGINT to all, then each is waited for); the recorder after
    them, so that it gets what they sent until they stopped. A node the launcher stopped
    may exit 0 or with SIGINT's code (:func:`signal_exit_code`); after a signal to
    the launcher (``interrupted``) no exit code counts as a failure.
    """
    peers = [n for n in peers if n in procs]
    for group in (peers, ['recorder_node'] if 'recorder_node' in procs else []):
        for node in group:
            procs[node].interrupt()
        for node in group:
            rc = procs[node].stop()
            if rc not in (0, None, -signal.SIGINT, EXIT_SIGNAL + signal.SIGINT) and \
                    node not in failed and not interrupted:
                failed.append(node)


def monitor(procs: dict[str, Process], lines: queue.Queue[tuple[str, str]], quiet: bool,
            finisher: str = 'plant_node') -> list[str]:
    """Wait for ``finisher`` to finish; return the failed node (a node that exits first)."""
    shown = -1
    while True:
        try:
            name, line = lines.get(timeout=0.1)
            status = parse(line)  # the plant's progress, in a composed process's log too
            if name == 'plant_node' and not quiet and status.is_from('plant_node') and \
                    status.message.startswith('progress '):
                _, now, end = status.message.split()
                pct = int(100 * int(now) / max(int(end), 1))
                if pct // 10 > shown:
                    shown = pct // 10
                    print(f'  t = {int(now) * 1e-3:8.1f} us of {int(end) * 1e-3:.1f} us '
                          f'({pct:3d} %)', flush=True)
        except queue.Empty:
            pass
        done_rc = procs[finisher].poll()
        if done_rc is not None:
            return [] if done_rc == 0 else [finisher]
        done = procs[finisher]
        if done.reported_at is not None and time.monotonic() - done.reported_at > STOP_TIMEOUT:
            # Its work is done and acknowledged, but it hangs in its DDS teardown: stop_all
            # kills it and counts the reported code (Process.stop).
            return [] if done.reported_exit == 0 else [finisher]
        for node, proc in procs.items():
            if node != finisher and proc.poll() is not None:
                return [node]


def plant_progress(log: Path) -> str | None:
    """Return the plant's "K of N periods" from its log (None if it never said)."""
    try:
        found = status_lines(log.read_text(), 'completed ', 'plant_node')
    except OSError:
        return None
    matches = [m for m in (re.fullmatch(r'completed (\d+ of \d+) periods', f) for f in found)
               if m]
    return matches[-1].group(1) if matches else None


def run_ending(procs: dict[str, Process], failed: list[str], finisher: str,
               stopped_by: int | None) -> tuple[int, str]:
    """Return the launcher's exit code and a sentence saying how the run ended."""
    plant = procs.get('plant_node')
    progress = plant_progress(plant.log_path) if plant is not None else None
    done = f' after {progress} periods' if progress else ''
    if stopped_by is not None:
        return (EXIT_SIGNAL + stopped_by, f'stopped early: the launcher got '
                f'{signal.Signals(stopped_by).name}{done}; every node stopped')
    if not failed:
        if finisher not in procs:
            return RUN_FAILED, f'{finisher} never started'
        return RUN_COMPLETE, f'complete{f" ({progress} periods)" if progress else ""}'
    node = failed[0]
    rc = procs[node].exit_code
    what = describe_exit(rc)
    if rc is not None and rc > EXIT_SIGNAL:
        return RUN_STOPPED, f'stopped early: {node} got {what[len("stopped by "):]}{done} ' \
            f'(exit {rc}; not sent by the launcher)'
    if rc == EXIT_WATCHDOG:
        return RUN_WATCHDOG, f'watchdog: {node} ended the run{done} (exit {rc})'
    if rc == 0:
        return RUN_FAILED, f'node failure: {node} exited before the run was done{done}'
    if rc is not None and rc < 0:
        return RUN_FAILED, f'node failure: {node} {what}{done} (exit {rc})'
    return RUN_FAILED, f'node failure: {node} exited with {rc} ({what}){done}'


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

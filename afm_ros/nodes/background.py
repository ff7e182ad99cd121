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
Publish a node's off-critical-path topics from a worker thread, in order.

The plant's stream topics (``/clock``, ``/particle_pose``, ``/interaction``,
``/plant/substeps``) are not part of the lockstep handshake; building and publishing them
on the plant's critical path took about half a millisecond per tick (the lockstep thread's
publishing went from 0.45 to 0.23 s over 440 ticks). Handed to this worker, they go out
while the plant integrates the next period (its kernel releases the GIL).
The backlog is bounded, so a slow reader slows the plant instead of growing memory, and an
error in the worker is raised again in the caller's thread.

``threaded=False`` runs each job in the caller's thread at :meth:`BackgroundPublisher.submit`
instead, in the same order and with the same counts. That is the composed workcell's choice
(:mod:`afm_ros.nodes.workcell_composed`): there the plant, controller and trajectory share one
process and one GIL, so the worker mostly waits for the GIL, and while it holds it the
lockstep waits. Measured on 8000 recorded periods (3 ms approach, 5 ms pushed at 1 um/s,
composed, 3 alternated rounds on 2 vCPUs), the lockstep loop took 8.77, 9.71 and 10.16 s
with the worker and 7.01, 6.54 and 7.34 s inline. Process CPU went from 9.3-10.6 s to
7.3-8.1 s. The worker's wall time was 5.1-6.2 s for 1.5-1.7 s of building and publishing.
As separate processes the plant keeps the worker: the same runs gave 11.3, 14.3, 15.3 s
with it and 12.3, 12.9, 16.9 s inline, no clear difference.
"""
from __future__ import annotations

import queue
import threading
import time
from typing import Any, Callable, Iterable

#: The /proc/self/status fields :func:`memory_line` reports (kB): the peak resident set
#: (high-water mark) and the current one.
MEMORY_FIELDS = ('VmHWM', 'VmRSS')

#: A job returns the (topic, message) pairs to publish, built in the worker thread.
Job = Callable[[], Iterable[tuple[str, Any]]]


class BackgroundPublisher:
    """Run publish jobs on one worker thread, in submission order."""

    def __init__(self, publishers: dict[str, Any], backlog: int = 8,
                 name: str = 'background_publisher', threaded: bool = True) -> None:
        self._publishers = publishers
        #: Whether jobs run on the worker thread (False: in :meth:`submit`, inline).
        self.threaded = threaded
        self._jobs: queue.Queue[Job | None] = queue.Queue(maxsize=backlog)
        self._error: BaseException | None = None
        #: Messages published per topic (read after :meth:`close`).
        self.published = dict.fromkeys(publishers, 0)
        #: Seconds the worker spent building and publishing.
        self.busy = 0.0
        self._thread = threading.Thread(target=self._work, name=name, daemon=True)
        if threaded:
            self._thread.start()

    def submit(self, job: Job) -> None:
        """Queue ``job``; block while the backlog is full; raise the worker's error."""
        if not self.threaded:
            start = time.perf_counter()
            try:
                self._publish(job)
            except Exception as exc:  # as the worker's: a RuntimeError naming the cause
                raise RuntimeError(f'inline publishing failed: {exc!r}') from exc
            self.busy += time.perf_counter() - start
            return
        while True:
            self._raise_if_failed()
            try:
                self._jobs.put(job, timeout=0.1)
                return
            except queue.Full:
                continue

    def close(self, timeout: float) -> None:
        """Publish every queued job, stop the worker; raise its error or TimeoutError."""
        if not self.threaded:
            return
        deadline = time.monotonic() + timeout
        while self._thread.is_alive():
            try:
                self._jobs.put(None, timeout=0.1)
                break
            except queue.Full:
                if time.monotonic() > deadline:
                    break
        self._thread.join(max(0.0, deadline - time.monotonic()))
        self._raise_if_failed()
        if self._thread.is_alive():
            raise TimeoutError(f'background publishing did not finish within {timeout} s')

    def _raise_if_failed(self) -> None:
        if self._error is not None:
            raise RuntimeError(f'background publishing failed: {self._error!r}') \
                from self._error

    def _work(self) -> None:
        while True:
            job = self._jobs.get()
            if job is None:
                return
            start = time.perf_counter()
            try:
                self._publish(job)
            except BaseException as exc:  # handed to the caller by submit/close
                self._error = exc
                return
            self.busy += time.perf_counter() - start

    def _publish(self, job: Job) -> None:
        for topic, msg in job():
            self._publishers[topic].publish(msg)
            self.published[topic] += 1


def reset_peak_memory(clear_refs: str = '/proc/self/clear_refs') -> bool:
    """
    Reset this process's VmHWM to its current resident set (Linux >= 4.0); return success.

    The nodes call it when ready, so that the VmHWM they print at exit is the run's own
    peak, not that of start-up (a numba compile after a kernel change costs ~120 MB).
    """
    try:
        with open(clear_refs, 'w', encoding='ascii') as fh:
            fh.write('5')
    except OSError:
        return False
    return True


def memory_line(status: str = '/proc/self/status') -> str:
    """
    Return ``memory VmHWM=<kB> VmRSS=<kB>`` for this process (Linux), for the node logs.

    The nodes print it when ready (just after :func:`reset_peak_memory`) and at exit, so
    that a test or a user can see that their memory does not grow with the run's length;
    ``unavailable`` where /proc is missing.
    """
    try:
        with open(status, encoding='ascii') as fh:
            fields = dict(line.split(':', 1) for line in fh if ':' in line)
    except OSError:
        return 'memory unavailable'
    values = [f'{name}={fields[name].split()[0]}' for name in MEMORY_FIELDS if name in fields]
    return 'memory ' + ' '.join(values) if values else 'memory unavailable'

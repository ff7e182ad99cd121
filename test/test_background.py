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

"""The plant's background publisher: order, completeness, backpressure and errors."""
import threading
import time

import pytest

from afm_ros.nodes.background import BackgroundPublisher


class Recorder:
    """A publisher stand-in that records what it is given (optionally slowly, or failing)."""

    def __init__(self, delay: float = 0.0, fail_at: int | None = None) -> None:
        self.got: list = []
        self.delay = delay
        self.fail_at = fail_at
        self.threads: set[str] = set()

    def publish(self, msg) -> None:
        if self.fail_at is not None and len(self.got) == self.fail_at:
            raise ValueError(f'cannot publish {msg}')
        time.sleep(self.delay)
        self.threads.add(threading.current_thread().name)
        self.got.append(msg)


def test_every_job_is_published_in_order_from_the_worker_thread():
    pubs = {'/a': Recorder(), '/b': Recorder()}
    bg = BackgroundPublisher(pubs, name='worker')
    for i in range(200):
        bg.submit(lambda i=i: [('/a', i), ('/b', -i)])
    bg.close(timeout=10)
    assert pubs['/a'].got == list(range(200))
    assert pubs['/b'].got == [-i for i in range(200)]
    assert bg.published == {'/a': 200, '/b': 200}
    assert pubs['/a'].threads == {'worker'}
    assert bg.busy > 0


def test_inline_jobs_run_in_the_callers_thread_in_order_and_fail_alike():
    pubs = {'/a': Recorder(), '/b': Recorder()}
    bg = BackgroundPublisher(pubs, name='worker', threaded=False)
    for i in range(50):
        bg.submit(lambda i=i: [('/a', i), ('/b', -i)])
        # Published before submit returns: nothing is queued.
        assert pubs['/a'].got[-1] == i and pubs['/b'].got[-1] == -i
    bg.close(timeout=1)
    assert bg.published == {'/a': 50, '/b': 50}
    assert pubs['/a'].threads == pubs['/b'].threads == {threading.current_thread().name}
    assert bg.busy > 0
    failing = BackgroundPublisher({'/a': Recorder(fail_at=3)}, threaded=False)
    for i in range(3):
        failing.submit(lambda i=i: [('/a', i)])
    with pytest.raises(RuntimeError, match='cannot publish 3') as info:
        failing.submit(lambda: [('/a', 3)])
    assert isinstance(info.value.__cause__, ValueError)


def test_full_backlog_blocks_the_caller():
    slow = Recorder(delay=0.05)
    bg = BackgroundPublisher({'/a': slow}, backlog=2)
    start = time.perf_counter()
    for i in range(6):
        bg.submit(lambda i=i: [('/a', i)])
    # At most backlog + 1 (the one being published) were queued without waiting.
    assert time.perf_counter() - start >= 0.05 * (6 - 3) * 0.9
    bg.close(timeout=10)
    assert slow.got == list(range(6))


def test_worker_error_is_raised_in_the_caller_with_its_cause():
    bg = BackgroundPublisher({'/a': Recorder(fail_at=3)})
    with pytest.raises(RuntimeError, match='cannot publish 3') as info:
        for i in range(1000):
            bg.submit(lambda i=i: [('/a', i)])
            time.sleep(0.001)
    assert isinstance(info.value.__cause__, ValueError)
    with pytest.raises(RuntimeError, match='cannot publish 3'):
        bg.close(timeout=1)


def test_close_times_out_naming_the_bound():
    bg = BackgroundPublisher({'/a': Recorder(delay=2.0)})
    bg.submit(lambda: [('/a', 0)])
    time.sleep(0.05)
    with pytest.raises(TimeoutError, match='0.2 s'):
        bg.close(timeout=0.2)

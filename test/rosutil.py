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
Helpers for tests that start real ROS 2 processes.

Every ROS test runs its processes with :func:`ros_test_env` (its own ``ROS_DOMAIN_ID``,
discovery limited to localhost, this checkout on the paths) and starts them with
:func:`running`, which stops the whole process group on exit, also when the test fails:

    env = ros_test_env(42)
    with running([str(executable('plant_node'))], env, stdout=log) as proc:
        ...

Pure standard library: importable without rclpy.
"""

from collections.abc import Callable, Iterator, Mapping, Sequence
import contextlib
import os
from pathlib import Path
import signal
import subprocess
import sys
import time
from typing import Any

REPO_ROOT = Path(__file__).resolve().parents[1]


def _install_prefix() -> Path:
    """
    Return the install prefix of afm_ros that the tests run.

    ``AFM_ROS_INSTALL_PREFIX`` if set; else the quick start's ``install/afm_ros`` in this
    checkout (scripts/setup.sh builds it there); else, in an ordinary colcon workspace
    (``ws/src/afm_ros``, built to ``ws/install/afm_ros``, tests run by ``colcon test``
    with that install's environment), the first ``AMENT_PREFIX_PATH`` entry whose ament
    index holds afm_ros, as ``ros2 run`` finds it. Falls back to the quick-start path, so a
    missing build is reported there.
    """
    override = os.environ.get('AFM_ROS_INSTALL_PREFIX')
    if override:
        return Path(override).resolve()
    quick_start = REPO_ROOT / 'install' / 'afm_ros'
    if quick_start.is_dir():
        return quick_start
    marker = Path('share', 'ament_index', 'resource_index', 'packages', 'afm_ros')
    for entry in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep):
        if entry and (Path(entry) / marker).is_file():
            return Path(entry).resolve()
    return quick_start


INSTALL_PREFIX = _install_prefix()
EXECUTABLE_DIR = INSTALL_PREFIX / 'lib' / 'afm_ros'
# The ROS 2 wheels install share/ament_index/... into the environment's prefix.
VENV_PREFIX = Path(sys.prefix)
# DDS domain ids that map to valid ports on Linux (REP 2003 / ROS 2 domain id docs).
MAX_DOMAIN_ID = 232
#: Tests name their domain ids in [0, DOMAIN_BLOCK); each test run leases one block of
#: the real ids (block i: DOMAIN_BLOCKS[i][id]), so two runs of the suite on one machine
#: (localhost discovery still lets processes of one machine see each other) never share
#: a domain.
DOMAIN_BLOCK = 116
_LEASE: list = []


def _domain_offset() -> int:
    """
    Return this process's block offset, leasing a free block on first use.

    The lease is an exclusive ``flock`` on a file per block in the temporary folder, held
    until the process exits (the kernel drops it even on SIGKILL); a run that finds every
    block taken waits for one.
    """
    if _LEASE:
        return _LEASE[0][0]
    import fcntl
    import tempfile
    import time
    folder = Path(tempfile.gettempdir())
    n_blocks = (MAX_DOMAIN_ID + 1) // DOMAIN_BLOCK
    while True:
        for block in range(n_blocks):
            handle = open(folder / f'afm_ros_test_domains.{block}.lock', 'a')
            try:
                fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                handle.close()
                continue
            _LEASE.append((block * DOMAIN_BLOCK, handle))
            return _LEASE[0][0]
        time.sleep(0.5)


#: The real domain ids of each block, in the order of the tests' ids. Block 0 (the one a
#: lone run leases) has only the ids whose UDP ports lie outside Linux's ephemeral range
#: (``afm_ros.isolation.SAFE_DOMAINS``: 0-101, then 215-228): a domain inside it, e.g. 110,
#: shares its ports with the ephemeral ports every process's sockets take, and the
#: two-workcell test (ten participants) failed there twice in one session, once with a
#: recorder reader that never matched its writer. Its ids 102-115 take 228 down to 215:
#: the launcher picks a free domain from 215 up (``afm_ros.isolation.PICK_ORDER``), so a
#: test and a workcell started beside the suite meet only past a dozen launchers. Block 1,
#: for a second concurrent run, has the rest but 232 (102-214, 229-231), which the
#: launcher warns about but which work.
DOMAIN_BLOCKS = (tuple(range(0, 102)) + tuple(range(228, 214, -1)),
                 tuple(range(102, 215)) + tuple(range(229, 232)))
assert all(len(b) == DOMAIN_BLOCK for b in DOMAIN_BLOCKS)
assert sorted(DOMAIN_BLOCKS[0] + DOMAIN_BLOCKS[1]) == list(range(2 * DOMAIN_BLOCK))


def run_domain(domain_id: int) -> int:
    """Return the real ROS_DOMAIN_ID of a test's domain ``domain_id`` in this run."""
    if isinstance(domain_id, bool) or not isinstance(domain_id, int):
        raise TypeError(f'domain_id must be an int, got {domain_id!r}')
    if not 0 <= domain_id < DOMAIN_BLOCK:
        raise ValueError(f'domain_id must be in [0, {DOMAIN_BLOCK}), got {domain_id}')
    return DOMAIN_BLOCKS[_domain_offset() // DOMAIN_BLOCK][domain_id]


def _prepend(value: str | None, *entries: Path) -> str:
    """Return ``value`` (a path list) with ``entries`` first, each once."""
    first = [str(entry) for entry in entries]
    rest = [item for item in (value or '').split(os.pathsep) if item and item not in first]
    return os.pathsep.join(first + rest)


def ament_prefix_path(current: str | None = None) -> str:
    """Return an AMENT_PREFIX_PATH with this package's install prefix and the venv first."""
    return _prepend(current, INSTALL_PREFIX, VENV_PREFIX)


def python_path(current: str | None = None) -> str:
    """
    Return a PYTHONPATH that imports ``afm_ros`` from this checkout.

    The repo root comes first; colcon's symlink-install build directory (which holds the
    package's egg-info, needed by the installed entry scripts) and install site-packages
    follow when they exist, as ``source install/setup.bash`` would add them.
    """
    py = f'python{sys.version_info[0]}.{sys.version_info[1]}'
    colcon = [REPO_ROOT / 'build' / 'afm_ros', INSTALL_PREFIX / 'lib' / py / 'site-packages',
              INSTALL_PREFIX.parent.parent / 'build' / 'afm_ros']
    return _prepend(current, REPO_ROOT, *[path for path in colcon if path.is_dir()])


def ros_test_env(domain_id: int, base: Mapping[str, str] | None = None) -> dict[str, str]:
    """
    Return an environment for the ROS processes of one test.

    A copy of ``base`` (default ``os.environ``) with ``ROS_DOMAIN_ID`` set to this run's
    real id for ``domain_id`` (:func:`run_domain`),
    ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST`` (so parallel test runs and other processes
    on the machine never see each other's topics), ``AMENT_PREFIX_PATH``
    and ``PYTHONPATH`` pointing at this checkout and the venv, the Fast DDS RMW, and
    unbuffered Python output (so logs of a killed process are complete).
    """
    env = dict(os.environ if base is None else base)
    env['ROS_DOMAIN_ID'] = str(run_domain(domain_id))
    env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    # The deprecated switch would override the range above (and warns) if a shell left it.
    env.pop('ROS_LOCALHOST_ONLY', None)
    env.pop('ROS_STATIC_PEERS', None)
    env['AMENT_PREFIX_PATH'] = ament_prefix_path(env.get('AMENT_PREFIX_PATH'))
    env['PYTHONPATH'] = python_path(env.get('PYTHONPATH'))
    env['RMW_IMPLEMENTATION'] = 'rmw_fastrtps_cpp'
    env['PYTHONUNBUFFERED'] = '1'
    env['RCUTILS_COLORIZED_OUTPUT'] = '0'
    return env


def executable(name: str) -> Path:
    """Return the colcon-installed executable ``name``; AssertionError if it is missing."""
    path = EXECUTABLE_DIR / name
    assert os.access(path, os.X_OK), (
        f'{path} is missing or not executable; run `bash scripts/setup.sh` (or `colcon build` in '
        'your workspace)')
    return path


def _group_alive(pgid: int) -> bool:
    try:
        os.killpg(pgid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # the id now belongs to another user's group: not ours
        return False
    return True


def _signal_group(pgid: int, sig: int) -> None:
    with contextlib.suppress(ProcessLookupError, PermissionError):
        os.killpg(pgid, sig)


def stop_process_group(proc: subprocess.Popen, timeout: float = 10.0) -> int | None:
    """
    Stop ``proc`` and every process in its group; return its exit code.

    SIGINT first (rclpy turns it into KeyboardInterrupt and shuts down cleanly; SIGTERM
    does not), then SIGKILL for whatever is still alive after ``timeout`` seconds. The
    group is signalled even if the leader already exited, so that children it left
    behind are stopped too. ``proc`` must have been started with ``start_new_session``.
    """
    pgid = proc.pid
    deadline = time.monotonic() + timeout
    _signal_group(pgid, signal.SIGINT)
    with contextlib.suppress(subprocess.TimeoutExpired):
        proc.wait(timeout=max(0.0, deadline - time.monotonic()))
    while _group_alive(pgid) and time.monotonic() < deadline:
        time.sleep(0.05)
    if proc.poll() is None or _group_alive(pgid):
        _signal_group(pgid, signal.SIGKILL)
    # After SIGKILL the leader dies at once; the wait only reaps it.
    proc.wait(timeout=30.0)
    return proc.returncode


@contextlib.contextmanager
def running(cmd: Sequence[str | os.PathLike], env: Mapping[str, str], *,
            stop_timeout: float = 10.0, **popen_kwargs: Any) -> Iterator[subprocess.Popen]:
    """
    Run ``cmd`` for the duration of a ``with`` block, in its own process group.

    On leaving the block, normally or by an exception, the group gets SIGINT, then SIGKILL
    after ``stop_timeout`` seconds (:func:`stop_process_group`); ``proc.returncode`` then
    tells how it ended. Extra keyword arguments go to :class:`subprocess.Popen`. Send the
    output of a chatty process to a file, not to ``subprocess.PIPE``, which nobody drains
    while the block runs.
    """
    if 'start_new_session' in popen_kwargs or 'process_group' in popen_kwargs:
        raise TypeError('running() always starts the process in a new session')
    popen_kwargs.setdefault('stdin', subprocess.DEVNULL)
    proc = subprocess.Popen([os.fspath(part) for part in cmd], env=dict(env),
                            start_new_session=True, **popen_kwargs)
    try:
        yield proc
    finally:
        stop_process_group(proc, stop_timeout)


def run_plant_against(outside: Sequence[str | os.PathLike], env: Mapping[str, str],
                      ros_args: Sequence[str], log_path: Path,
                      timeout: float = 120.0) -> tuple[int, str]:
    """
    Run a plant and a trajectory node with an outside process; return the plant's code, log.

    ``outside`` (a controller of the test's own, a stranger on the lockstep topics) and the
    trajectory node run with their output discarded; the plant's goes to ``log_path``.
    Waits up to ``timeout`` seconds for the plant to exit (TimeoutExpired after that);
    every process is stopped before this returns.
    """
    with open(log_path, 'w+') as log, \
            running([executable('trajectory_node'), *ros_args], env,
                    stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL), \
            running(outside, env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL), \
            running([executable('plant_node'), *ros_args], env, stdout=log,
                    stderr=subprocess.STDOUT) as plant:
        code = plant.wait(timeout=timeout)
    return code, Path(log_path).read_text()


def wait_until(predicate: Callable[[], bool], timeout: float, interval: float = 0.05,
               what: str = 'condition') -> None:
    """Poll ``predicate`` until it is true; AssertionError naming ``what`` after ``timeout``."""
    deadline = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError(f'timed out after {timeout:g} s waiting for {what}')
        time.sleep(interval)

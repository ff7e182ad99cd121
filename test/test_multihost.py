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
The workcell on two "hosts": two network namespaces joined by a veth pair (issue 12 item 4).

Host A runs ``workcell --nodes plant,recorder``, host B ``workcell --nodes
controller,trajectory``; DDS goes over real UDP between them (Fast DDS shared memory off:
``FASTDDS_BUILTIN_TRANSPORTS=UDPv4``; both namespaces see the same /dev/shm, which real
hosts do not), discovery by static peers (``--static-peers``, the other side's address).
The default scenario's bag must equal the embedded run (which the single-host run equals,
test_workcell). Then ``tc netem`` adds 0.1 ms and 1 ms one-way delay on each veth end and
the test prints the wall time per period (no timing assertion: the README quotes it).
A second test drops 2 % of the datagrams each way (``netem loss``) and checks that the bag
still holds the whole run (skipped where netem is missing).
Skipped where ``ip netns add`` fails (not root, no iproute2).
"""
from __future__ import annotations

import os
from pathlib import Path
import re
import shutil
import subprocess
from typing import Any, Iterator

import numpy as np
import pytest
from rosutil import executable, REPO_ROOT, ros_test_env, run_domain, running

from afm_ros.bag.reader import bag_info
from afm_ros.bag.record import record_from_bag
from afm_ros.config import (
    default_config_path,
    from_parameters,
    load_config,
    parameters_document,
    read_parameters_file,
)
from afm_ros.embedded import run_embedded
from afm_ros.topics import TOPICS

pytestmark = [pytest.mark.ros, pytest.mark.slow, pytest.mark.netns, pytest.mark.timeout(900)]

DOMAIN = 112
#: One-way delays (netem on each veth end) whose cost per period the test prints.
DELAYS = ('0.1ms', '1ms')
#: Periods of the timed runs (the default scenario's push, made longer).
TIMING_PERIODS = 600
#: Datagrams netem drops on each veth end (each direction) in the lossy-link test.
LOSS = '2%'


def _ip(*args: str, check: bool = True) -> subprocess.CompletedProcess:
    return subprocess.run(['ip', *args], capture_output=True, text=True, check=check)


class Hosts:
    """Two network namespaces ``a`` and ``b`` joined by a veth pair, 10.200.N.1 and .2."""

    def __init__(self) -> None:
        tag = os.getpid() % 10000
        self.subnet = 200 + tag % 50  # 10.200.x: x unlikely to clash between two runs
        self.ns = {'a': f'afm_ha_{tag}', 'b': f'afm_hb_{tag}'}
        self.dev = {'a': f'afm_va{tag}', 'b': f'afm_vb{tag}'}
        self.addr = {'a': f'10.200.{self.subnet}.1', 'b': f'10.200.{self.subnet}.2'}

    def create(self) -> None:
        for side in 'ab':
            _ip('netns', 'add', self.ns[side])
        _ip('link', 'add', self.dev['a'], 'type', 'veth', 'peer', 'name', self.dev['b'])
        for side in 'ab':
            ns, dev = self.ns[side], self.dev[side]
            _ip('link', 'set', dev, 'netns', ns)
            _ip('-n', ns, 'addr', 'add', f'{self.addr[side]}/24', 'dev', dev)
            _ip('-n', ns, 'link', 'set', dev, 'up')
            _ip('-n', ns, 'link', 'set', 'lo', 'up')

    def delay(self, value: str | None) -> str | None:
        """
        Set (``'1ms'``) or clear (None) netem delay on both ends: each direction gets it.

        Return tc's error when netem cannot be set (a kernel without sch_netem), else None.
        """
        return self.netem(None if value is None else ['delay', value])

    def netem(self, spec: list[str] | None) -> str | None:
        """Set (``['loss', '2%']``) or clear (None) a netem qdisc on both ends; as delay."""
        for side in 'ab':
            base = ['tc', 'qdisc', 'del' if spec is None else 'replace', 'dev',
                    self.dev[side], 'root']
            cmd = ['ip', 'netns', 'exec', self.ns[side]] + base + \
                ([] if spec is None else ['netem', *spec])
            done = subprocess.run(cmd, capture_output=True, text=True)
            if spec is not None and done.returncode != 0:
                return done.stderr.strip() or f'exit {done.returncode}'
        return None

    def remove(self) -> None:
        for side in 'ab':  # deleting a namespace deletes the veth end inside it
            _ip('netns', 'del', self.ns[side], check=False)
        _ip('link', 'del', self.dev['a'], check=False)

    def command(self, side: str, cmd: list[str]) -> list[str]:
        return ['ip', 'netns', 'exec', self.ns[side], *cmd]


@pytest.fixture
def hosts() -> Iterator[Hosts]:
    if shutil.which('ip') is None:
        pytest.skip('no iproute2 (ip)')
    pair = Hosts()
    probe = _ip('netns', 'add', pair.ns['a'], check=False)
    if probe.returncode != 0:
        pytest.skip(f'cannot make network namespaces: {probe.stderr.strip()}')
    _ip('netns', 'del', pair.ns['a'], check=False)
    try:
        pair.create()
        yield pair
    finally:
        pair.remove()


def _env() -> dict[str, str]:
    env = ros_test_env(DOMAIN)
    env['FASTDDS_BUILTIN_TRANSPORTS'] = 'UDPv4'  # no shared memory between the "hosts"
    return env


def _run(hosts: Hosts, out: Path, name: str,
         params: list[str]) -> tuple[subprocess.CompletedProcess, str]:
    """Run a scenario split over the two hosts; return A's result and B's log."""
    domain = str(run_domain(DOMAIN))
    workcell = [str(executable('workcell')), '--bag-dir', str(out), '--quiet', '--no-report',
                '--domain-id', domain, *params]
    b_log = out / f'{name}_b.out'
    with open(b_log, 'w') as log, running(
            hosts.command('b', workcell + ['--name', f'{name}_b', '--nodes',
                                           'controller,trajectory', '--static-peers',
                                           hosts.addr['a']]),
            _env(), cwd=REPO_ROOT, stdout=log, stderr=subprocess.STDOUT, stop_timeout=20):
        a = subprocess.run(
            hosts.command('a', workcell + ['--name', name, '--nodes', 'plant,recorder',
                                           '--static-peers', hosts.addr['b']]),
            env=_env(), cwd=REPO_ROOT, capture_output=True, text=True, timeout=600)
    return a, b_log.read_text()


def _per_period(out: Path, name: str, n: int) -> str:
    """Return the plant's lockstep loop time per period, and its waiting, as a line."""
    log = (out / f'{name}.logs' / 'plant_node.log').read_text()
    match = re.search(r'lockstep loop done: waiting ([\d.]+) s, physics ([\d.]+) s, '
                      r'publishing ([\d.]+) s', log)
    assert match, log[-2000:]
    waiting, physics, publishing = (float(v) for v in match.groups())
    loop = waiting + physics + publishing
    return (f'{loop / n * 1e3:.2f} ms per period (waiting {waiting / n * 1e3:.2f}, physics '
            f'{physics / n * 1e3:.2f}, publishing {publishing / n * 1e3:.2f}; {n} periods)')


def _assert_equal(got: np.ndarray, want: np.ndarray, context: str) -> None:
    """Assert bit-identical states; say the shapes, the first differing tick and the logs."""
    assert got.shape == want.shape, (got.shape, want.shape, context)
    rows = np.flatnonzero((got != want).any(axis=1))
    assert rows.size == 0, (f'{rows.size} ticks differ, first {rows[0]}: {got[rows[0]]} vs '
                            f'{want[rows[0]]}\n{context}')


def _timing_params(folder: Path) -> tuple[list[str], Any]:
    """
    Write the default parameters with a push of :data:`TIMING_PERIODS` periods in all.

    The default scenario's 60 periods are too few to time (one slow wake-up is 1 ms per
    period); return the launcher's ``--params`` and the configuration.
    """
    raw = read_parameters_file(default_config_path())
    durations = raw['scenario']['segment_durations']
    period = raw['scenario']['control_period']
    durations[-1] = TIMING_PERIODS * period - sum(durations[:-1])
    path = folder / 'timing_params.yaml'
    path.write_text(parameters_document(raw))
    return ['--params', str(path)], from_parameters(raw)


def test_two_hosts_over_udp_equal_the_single_host_run(hosts, tmp_path, capsys):
    timing, timing_config = _timing_params(tmp_path)
    configs = {(): load_config(), tuple(timing): timing_config}
    embedded = {key: np.asarray(run_embedded(c).state) for key, c in configs.items()}
    lines = []
    # The default scenario (the check), then the timed push without and with delays.
    runs = [('default', [], None)] + [
        ('plain' if d is None else f'delay_{d.replace(".", "_")}', timing, d)
        for d in (None,) + DELAYS]
    for name, params, delay in runs:
        n = configs[tuple(params)].scenario.n_ticks
        problem = hosts.delay(delay)
        if problem is not None:  # printed, not failed: the delays only measure
            lines.append(f'two hosts, one-way delay {delay}: not measured, tc netem: {problem}')
            continue
        a, b_out = _run(hosts, tmp_path, name, params)
        assert a.returncode == 0, a.stdout + a.stderr + '\nhost B:\n' + b_out
        bag = tmp_path / name
        counts = {t: i.message_count for t, i in bag_info(bag).topics.items()}
        assert set(counts) == {t.name for t in TOPICS}, counts
        # The answers came from host B: its nodes, over the veth.
        assert counts['/piezo_force'] >= n and counts['/stage_velocity'] >= n, counts
        record, _ = record_from_bag(bag)
        _assert_equal(np.asarray(record.state), embedded[tuple(params)], a.stdout + b_out)
        if params:
            lines.append(f'two hosts, one-way delay {delay or "none"}: '
                         f'{_per_period(tmp_path, name, n)}')
    hosts.delay(None)
    # The same run on one "host" (every node in namespace a, UDP too): the baseline.
    single = subprocess.run(
        hosts.command('a', [str(executable('workcell')), '--bag-dir', str(tmp_path), '--quiet',
                            '--no-report', '--domain-id', str(run_domain(DOMAIN)),
                            '--name', 'single', *timing]),
        env=_env(), cwd=REPO_ROOT, capture_output=True, text=True, timeout=600)
    assert single.returncode == 0, single.stdout + single.stderr
    _assert_equal(np.asarray(record_from_bag(tmp_path / 'single')[0].state),
                  embedded[tuple(timing)], single.stdout)
    lines.insert(0, f'one host (UDPv4): '
                    f'{_per_period(tmp_path, "single", timing_config.scenario.n_ticks)}')
    with capsys.disabled():
        print('\n' + '\n'.join(lines))


def test_a_lossy_link_loses_no_message_of_the_run(hosts, tmp_path):
    """
    Over a link that drops 2 % of the datagrams each way, the bag is still the whole run.

    Reliable writers repair what the link drops (the readers ask again after a heartbeat,
    config/fastdds.xml): the lockstep waits for a lost tick and goes on, so the bag holds
    every message and its states equal the embedded run's. Checks that the profile's NACK
    suppression (10 ms) leaves lost samples repaired.
    """
    problem = hosts.netem(['loss', LOSS])
    if problem is not None:
        pytest.skip(f'tc netem cannot drop packets here: {problem}')
    config = load_config()
    a, b_out = _run(hosts, tmp_path, 'lossy', [])
    assert a.returncode == 0, a.stdout + a.stderr + '\nhost B:\n' + b_out
    bag = tmp_path / 'lossy'
    counts = {t: i.message_count for t, i in bag_info(bag).topics.items()}
    n = config.scenario.n_ticks
    assert counts['/piezo_force'] >= n and counts['/stage_velocity'] >= n, counts
    record, _ = record_from_bag(bag)
    _assert_equal(np.asarray(record.state), np.asarray(run_embedded(config).state),
                  a.stdout + b_out)

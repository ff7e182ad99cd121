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
Benchmark: the multi-process workcell against the embedded run of the same scenario.

Runs one scenario with at least 20 nm of pushing (20 us approach + 420 us push at
5e-5 m/s) embedded and through the launcher (recording, as the main job does), in the same
run, and prints wall times, their ratio and the start-up time separately. Start-up is
launch until the plant logs "plant ready" (numba cache load, rclpy, discovery); the run
time is "plant ready" until "lockstep loop done", from the plant's own log timestamps; the
final wait for every reader's acknowledgement (bounded by a DDS heartbeat period) is shown
on its own line.

    .venv/bin/python benchmarks/workcell_speed.py [--push-us 420] [--repeats 3]

The machine's load moves single runs by +-0.3x, so it runs ``--repeats`` rounds, each
workcell run between two embedded runs (its baseline is their mean), and prints every run
and the median ratio of each mode. Between runs, each round also measures what the machine
itself costs: the lockstep's round trip alone (``transport_floor.py``: the same messages
between two bare processes, no physics) and how much of a busy second the host takes away
(gaps over 1 ms). The last line turns the transport floor into the ratio the workcell
would have if it added nothing else.
"""
import argparse
import importlib
from pathlib import Path
import re
import statistics
import subprocess
import sys
import tempfile
import time

import yaml

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))
# Imported before numpy: the embedded run gets the nodes' BLAS setting (one thread), so
# both sides run the same numerics configuration.
importlib.import_module('afm_ros.nodes')
# The floor probe next to this script (benchmarks/ is on sys.path as the script's folder).
transport_floor = importlib.import_module('transport_floor')

from afm_ros.config import from_parameters, read_parameters_file  # noqa: E402
from afm_ros.embedded import run_embedded  # noqa: E402

STAMP = re.compile(r'^\[\w+\] \[(\d+\.\d+)\] \[plant_node\]: (.*)$')


def scenario(push_us: float) -> dict:
    raw = read_parameters_file(REPO / 'config' / 'default.yaml')
    raw['scenario']['segment_durations'] = [20.0e-6, push_us * 1e-6]
    return raw


def plant_times(log: Path) -> dict[str, float]:
    times = {}
    for line in log.read_text().splitlines():
        match = STAMP.match(line)
        if match:
            times[match.group(2).split(':')[0]] = float(match.group(1))
    return times


def run_workcell(raw: dict, tmp: str, env: dict, name: str, extra: list[str]) -> dict:
    """Run the launcher once; return its timings from the plant's log and its own clock."""
    params = Path(tmp) / f'{name}.yaml'
    params.write_text(yaml.safe_dump({'/**': {'ros__parameters': raw}}))
    launcher = REPO / 'install' / 'afm_ros' / 'lib' / 'afm_ros' / 'workcell'
    cmd = [str(launcher)] if launcher.exists() else [sys.executable, '-m', 'afm_ros.launcher']
    start = time.time()
    proc = subprocess.run(cmd + ['--params', str(params), '--bag-dir', tmp, '--name', name,
                                 '--quiet', '--no-report', *extra], env=env,
                          capture_output=True, text=True)
    total = time.time() - start
    if proc.returncode != 0:
        sys.exit(f'workcell failed:\n{proc.stdout}\n{proc.stderr}')
    log = Path(tmp) / f'{name}.logs' / 'plant_node.log'
    times = plant_times(log)
    loop = [ln for ln in log.read_text().splitlines() if 'lockstep loop done' in ln][0]
    return {'run': times['lockstep loop done'] - times['plant ready'],
            'startup': times['plant ready'] - start,
            'flush': times['scenario complete'] - times['lockstep loop done'],
            'total': total, 'breakdown': loop.split('lockstep loop done: ')[1]}


def workcell_environment(domain: int) -> dict[str, str]:
    """Return the environment of ``source scripts/env.sh`` (no sourcing needed first)."""
    out = subprocess.run(['bash', '-c', f'source "{REPO}/scripts/env.sh" && env -0'],
                         capture_output=True, check=True)
    env = dict(item.split('=', 1) for item in out.stdout.decode().split('\0') if '=' in item)
    env.update(ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    return env


MODES = {'recording (main job)': [], 'not recording': ['--no-record']}


def host_gaps(seconds: float = 1.0, threshold: float = 0.001) -> tuple[float, float]:
    """
    Busy-loop ``seconds``; return the share lost in gaps over ``threshold``, longest gap.

    On an otherwise idle machine a gap is this process off its CPU: on a virtual machine,
    the host running something else on that virtual CPU (not always counted as steal).
    """
    lost, longest = 0.0, 0.0
    last = start = time.perf_counter()
    while last - start < seconds:
        now = time.perf_counter()
        if now - last > threshold:
            lost += now - last
            longest = max(longest, now - last)
        last = now
    return lost / (last - start), longest


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--push-us', type=float, default=420.0)
    parser.add_argument('--domain-id', type=int, default=97)
    parser.add_argument('--repeats', type=int, default=3,
                        help='rounds of (recording, not recording), each workcell run '
                        'between two embedded runs (default 3)')
    opts = parser.parse_args()
    raw = scenario(opts.push_us)
    config = from_parameters(raw)
    env = workcell_environment(opts.domain_id)
    run_embedded(config, n_ticks=2)  # warm numba's cache, as the nodes find it warm
    ratios: dict[str, list[float]] = {label: [] for label in MODES}
    floors: list[float] = []
    print(f'{"round":6s}{"workcell":22s}{"embedded":>9s}{"run [s]":>9s}{"ratio":>8s}'
          f'{"start-up":>10s}{"final ack":>11s}{"total":>8s}  plant node: waiting / physics / '
          f'publishing', flush=True)
    embedded = run_embedded(config)
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(opts.repeats):
            for label, extra in MODES.items():
                r = run_workcell(raw, tmp, env, f'{label.split()[0]}{i}', extra)
                after = run_embedded(config)
                # The machine's load drifts: the baseline is the embedded runs just before
                # and just after this workcell run.
                baseline = (embedded.wall_time + after.wall_time) / 2
                embedded = after
                ratio = r['run'] / baseline
                ratios[label].append(ratio)
                print(f'{i + 1:<6d}{label:22s}{baseline:9.3f}{r["run"]:9.3f}'
                      f'{ratio:8.3f}{r["startup"]:10.3f}{r["flush"]:11.3f}{r["total"]:8.3f}  '
                      f'{r["breakdown"]}', flush=True)
            # This machine's own costs, measured between the runs (not during them).
            floor = transport_floor.measure(300, embedded.wall_time / config.scenario.n_ticks,
                                            env)
            floors.append(floor['mean'])
            lost, longest = host_gaps()
            print(f'{i + 1:<6d}transport floor        {transport_floor.describe(floor)}; '
                  f'host: a busy loop lost {lost:.1%} of 1 s in gaps over 1 ms (longest '
                  f'{longest * 1e3:.0f} ms)', flush=True)
    travel = embedded.state[-1][1] - min(s[1] for s in embedded.state)
    print(f'scenario: {config.scenario.n_ticks} periods, particle pushed {travel * 1e9:.2f} nm')
    for label, values in ratios.items():
        print(f'{label:22s} ratio median {statistics.median(values):.3f} '
              f'(min {min(values):.3f}, max {max(values):.3f}, {len(values)} rounds)')
    print('ratio = workcell run (start-up and final acknowledgement excluded) / mean of the '
          'embedded runs before and after it; target <= 1.5')
    floor = statistics.median(floors)
    bound = 1 + config.scenario.n_ticks * floor / embedded.wall_time
    print(f"transport floor: a round trip of the lockstep's messages alone (transport_floor.py) "
          f"takes {floor * 1e6:.0f} us per tick (median of the rounds' means): with nothing "
          f'else added, the ratio would be {bound:.2f}')


if __name__ == '__main__':
    main()

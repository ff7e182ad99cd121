"""
Benchmark: the multi-process workcell against the embedded run of the same scenario.

Runs one scenario with at least 20 nm of pushing (20 us approach + 420 us push at
5e-5 m/s) embedded and through the launcher (recording, as the main job does), in the same
run, and prints wall times, their ratio and the start-up time separately. Start-up is
launch until the plant logs "plant ready" (numba cache load, rclpy, discovery); the run
time is "plant ready" until "lockstep loop done", from the plant's own log timestamps; the
final wait for every reader's acknowledgement (bounded by a DDS heartbeat period) is shown
on its own line.

    .venv/bin/python benchmarks/workcell_speed.py [--push-us 400]
"""
import argparse
import os
from pathlib import Path
import re
import subprocess
import sys
import tempfile
import time

import yaml

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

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


def run_workcell(raw: dict, tmp: str, domain: int, name: str, extra: list[str]) -> dict:
    """Run the launcher once; return its timings from the plant's log and its own clock."""
    params = Path(tmp) / f'{name}.yaml'
    params.write_text(yaml.safe_dump({'/**': {'ros__parameters': raw}}))
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('--push-us', type=float, default=420.0)
    parser.add_argument('--domain-id', type=int, default=97)
    opts = parser.parse_args()
    raw = scenario(opts.push_us)
    config = from_parameters(raw)
    run_embedded(config, n_ticks=2)  # warm numba's cache, as the nodes find it warm
    embedded = run_embedded(config)
    travel = embedded.state[-1][1] - min(s[1] for s in embedded.state)
    with tempfile.TemporaryDirectory() as tmp:
        runs = {'recording (main job)': run_workcell(raw, tmp, opts.domain_id, 'rec', []),
                'not recording': run_workcell(raw, tmp, opts.domain_id, 'norec',
                                              ['--no-record'])}
    print(f'scenario: {config.scenario.n_ticks} periods, particle pushed {travel * 1e9:.2f} nm')
    print(f'embedded: {embedded.wall_time:.3f} s')
    print(f'{"workcell":22s}{"run [s]":>9s}{"ratio":>8s}{"start-up":>10s}{"final ack":>11s}'
          f'{"total":>8s}  plant node: waiting / physics / publishing')
    for label, r in runs.items():
        print(f'{label:22s}{r["run"]:9.3f}{r["run"] / embedded.wall_time:8.3f}'
              f'{r["startup"]:10.3f}{r["flush"]:11.3f}{r["total"]:8.3f}  {r["breakdown"]}')
    print('ratio = workcell run (start-up and final acknowledgement excluded) / embedded; '
          'target <= 1.5')


if __name__ == '__main__':
    main()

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
Benchmark: the workcell (separate processes, or composed) against the embedded run.

Runs one scenario (default: at least 20 nm of pushing, 20 us approach + 420 us push at
5e-5 m/s; ``--scenario NAME`` a shipped overlay instead) embedded and through the launcher,
in the same run, and prints wall times, their ratio and the start-up time separately.
Start-up is launch until the plant logs "plant ready" (numba cache load, rclpy,
discovery); the run time is "plant ready" until "lockstep loop done", from the plant's own
log timestamps; the final wait for every reader's acknowledgement (bounded by a DDS
heartbeat period) is shown on its own line.

    .venv/bin/python benchmarks/workcell_speed.py [--push-us 420 | --scenario NAME]
        [--compose] [--repeats 3] [--long push_100nm_1um_s] [--stream-stride 1 10]
        [--record-only] [--substeps windows]

The modes are the separate processes (``workcell``) recording and not, and with
``--compose`` also ``workcell --compose`` recording and not. The machine's load moves single
runs by +-0.3x, so it runs ``--repeats`` rounds, each workcell run between two embedded
runs (its baseline is their mean). Per run it prints the overhead per control period over
the embedded run, (run - baseline) / periods, next to the matching floor measured in the
same round: the lockstep's round trip alone (``transport_floor.py``: the same messages
between two bare processes, or between two nodes of one process on one executor for the
composed modes, with the embedded period's time as a busy gap), and how much of a busy
second the host takes away (gaps over 1 ms). The summary gives per mode the medians and
spreads of the ratio to the embedded run, of the overhead per period and of overhead /
floor (targets: <= 1.5 for both).

``--stream-stride N [N ...]`` (default 1) runs every mode at each ``workcell.stream_stride``
(/particle_pose and /interaction every N-th tick), interleaved in each round, so the
strides are compared on the same scenario under the same load; ``--record-only`` skips the
modes that do not record; ``--substeps POLICY`` sets ``workcell.substeps`` (``windows``: a
long run's /plant/substeps, kept only in the windows, on a short scenario).

``--long NAME`` (default ``push_100nm_1um_s``; ``--long none`` skips it) then runs that
shipped scenario once through the composed workcell, recording, between two embedded runs
of it, and prints its wall time (launch to exit, and the lockstep alone) and the ratio to
the embedded run (target for the 100 nm push: <= 30 s).
"""
import argparse
import copy
import importlib
import math
from pathlib import Path
import re
import resource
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

from afm_ros.config import from_parameters, load_config, read_parameters_file  # noqa: E402
from afm_ros.embedded import run_embedded  # noqa: E402
from afm_ros.statuslines import parse  # noqa: E402

#: The plant process's CPU seconds over its lockstep loop, in its "lockstep loop done" line.
PLANT_CPU = re.compile(r'process CPU ([\d.]+) s')


def scenario(push_us: float, name: str | None = None) -> dict:
    """Return the parameters: the shipped scenario ``name``, else the default with a push."""
    path = REPO / 'config' / 'default.yaml'
    if name is not None:
        # Merged as the launcher merges a --scenario overlay.
        return copy.deepcopy(dict(load_config(path, name).raw))
    raw = read_parameters_file(path)
    raw['scenario']['segment_durations'] = [20.0e-6, push_us * 1e-6]
    return raw


def plant_times(log: Path) -> dict[str, float]:
    times = {}
    for line in log.read_text().splitlines():
        entry = parse(line)
        if entry.name == 'plant_node' and entry.time is not None:
            times[entry.message.split(':')[0]] = entry.time
    return times


def with_stride(raw: dict, stride: int) -> dict:
    """Return a copy of the parameters ``raw`` with ``workcell.stream_stride`` = ``stride``."""
    out = copy.deepcopy(raw)
    out['workcell']['stream_stride'] = stride
    return out


def run_workcell(raw: dict, tmp: str, env: dict, name: str, extra: list[str],
                 check: bool = True) -> dict:
    """
    Run the launcher once; return its timings from the plant's log and its own clock.

    A failed run ends the benchmark, unless ``check`` is False and the plant completed its
    loop: then ``error`` holds the launcher's error lines (a bag that lacks messages).
    """
    params = Path(tmp) / f'{name}.yaml'
    params.write_text(yaml.safe_dump({'/**': {'ros__parameters': raw}}))
    launcher = REPO / 'install' / 'afm_ros' / 'lib' / 'afm_ros' / 'workcell'
    cmd = [str(launcher)] if launcher.exists() else [sys.executable, '-m', 'afm_ros.launcher']
    start = time.time()
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    proc = subprocess.run(cmd + ['--params', str(params), '--bag-dir', tmp, '--name', name,
                                 '--quiet', '--no-report', *extra], env=env,
                          capture_output=True, text=True)
    total = time.time() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    # Every process of the run, start-up and the launcher's summary included.
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    log = Path(tmp) / f'{name}.logs' / 'plant_node.log'
    times = plant_times(log) if log.is_file() else {}
    if proc.returncode != 0 and (check or 'lockstep loop done' not in times):
        sys.exit(f'workcell failed:\n{proc.stdout}\n{proc.stderr}')
    error = ' '.join(ln for ln in proc.stderr.splitlines() if ln.startswith('error:'))
    loop = [ln for ln in log.read_text().splitlines() if 'lockstep loop done' in ln][0]
    cpu_match = PLANT_CPU.search(loop)
    return {'run': times['lockstep loop done'] - times['plant ready'],
            'startup': times['plant ready'] - start,
            'flush': times['scenario complete'] - times['lockstep loop done'],
            'total': total, 'breakdown': loop.split('lockstep loop done: ')[1],
            'plant_cpu': float(cpu_match.group(1)) if cpu_match else math.nan, 'cpu': cpu,
            'error': error if proc.returncode != 0 else ''}


def workcell_environment(domain: int) -> dict[str, str]:
    """Return the environment of ``source scripts/env.sh`` (no sourcing needed first)."""
    out = subprocess.run(['bash', '-c', f'source "{REPO}/scripts/env.sh" && env -0'],
                         capture_output=True, check=True)
    env = dict(item.split('=', 1) for item in out.stdout.decode().split('\0') if '=' in item)
    env.update(ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    return env


#: Launcher options of each mode, and which floor it is held against.
MODES = {'processes, recording': [], 'processes, no record': ['--no-record']}
COMPOSED = {'composed, recording': ['--compose'],
            'composed, no record': ['--compose', '--no-record']}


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


def _spread(values: list[float], scale: float = 1.0, fmt: str = '.3f') -> str:
    """Median (min-max) of ``values`` times ``scale``."""
    v = [x * scale for x in values]
    return f'{statistics.median(v):{fmt}} ({min(v):{fmt}}-{max(v):{fmt}})'


def rounds(opts: argparse.Namespace, raw: dict, env: dict, tmp: str) -> None:
    """Run the rounds; print each run and the summary per mode."""
    config = from_parameters(raw)
    n = config.scenario.n_ticks
    base = MODES | (COMPOSED if opts.compose else {})
    if opts.record_only:
        base = {label: extra for label, extra in base.items() if '--no-record' not in extra}
    strides = opts.stream_stride
    # (label, launcher options, stride): every stride of a mode next to each other.
    modes = {(f'{label}, stride {s}' if strides != [1] else label): (extra, s)
             for label, extra in base.items() for s in strides}
    width = max(22, *(len(label) + 1 for label in modes))
    results: dict[str, dict[str, list[float]]] = {
        label: {'ratio': [], 'overhead': [], 'floor': [], 'plant_cpu': [], 'cpu': []}
        for label in modes}
    print(f'{"round":6s}{"workcell":{width}s}{"embedded":>9s}{"run [s]":>9s}{"ratio":>8s}'
          f'{"over/period":>12s}{"floor":>8s}{"o/f":>6s}{"start-up":>10s}{"final ack":>11s}'
          f'{"total":>8s}{"plant CPU":>11s}{"CPU [s]":>8s}  plant node: waiting / physics / '
          'publishing', flush=True)
    embedded = run_embedded(config)
    for i in range(opts.repeats):
        runs = []
        for label, (extra, stride) in modes.items():
            r = run_workcell(with_stride(raw, stride), tmp, env,
                             f'{label.split(",")[0]}{len(extra)}_s{stride}_{i}', extra)
            after = run_embedded(config)
            # The machine's load drifts: the baseline is the embedded runs just before
            # and just after this workcell run.
            baseline = (embedded.wall_time + after.wall_time) / 2
            embedded = after
            runs.append((label, r, baseline))
        # This machine's own costs, measured between the runs (not during them).
        gap = embedded.wall_time / n
        floors = {'processes': transport_floor.measure(300, gap, env)}
        if opts.compose:
            floors['composed'] = transport_floor.measure(300, gap, env, one_process=True)
        for label, r, baseline in runs:
            floor = floors[label.split(',')[0]]['mean']
            overhead = (r['run'] - baseline) / n
            res = results[label]
            res['ratio'].append(r['run'] / baseline)
            res['overhead'].append(overhead)
            res['floor'].append(overhead / floor)
            res['plant_cpu'].append(r['plant_cpu'] / n)
            res['cpu'].append(r['cpu'])
            print(f'{i + 1:<6d}{label:{width}s}{baseline:9.3f}{r["run"]:9.3f}'
                  f'{r["run"] / baseline:8.3f}{overhead * 1e6:10.0f}us{floor * 1e6:6.0f}us'
                  f'{overhead / floor:6.2f}{r["startup"]:10.3f}{r["flush"]:11.3f}'
                  f'{r["total"]:8.3f}{r["plant_cpu"] / n * 1e6:9.0f}us{r["cpu"]:8.2f}  '
                  f'{r["breakdown"]}', flush=True)
        lost, longest = host_gaps()
        for kind, floor in floors.items():
            print(f'{i + 1:<6d}floor, {kind:15s} {transport_floor.describe(floor)}', flush=True)
        print(f'{i + 1:<6d}host: a busy loop lost {lost:.1%} of 1 s in gaps over 1 ms '
              f'(longest {longest * 1e3:.0f} ms)', flush=True)
    travel = embedded.state[-1][1] - min(s[1] for s in embedded.state)
    print(f'scenario: {n} periods, particle pushed {travel * 1e9:.2f} nm; median (min-max) '
          f'of {opts.repeats} rounds')
    for label, res in results.items():
        print(f'{label:{width}s} ratio {_spread(res["ratio"])}, overhead per period '
              f'{_spread(res["overhead"], 1e6, ".0f")} us, overhead / floor '
              f'{_spread(res["floor"], 1.0, ".2f")}; plant process CPU per period '
              f'{_spread(res["plant_cpu"], 1e6, ".0f")} us, CPU of all processes '
              f'{_spread(res["cpu"], 1.0, ".2f")} s')
    print('ratio = workcell run (start-up and final acknowledgement excluded) / mean of the '
          'embedded runs before and after it; overhead = (run - that mean) / periods; floor '
          '= mean round trip of transport_floor.py in the same round (two processes for the '
          'processes modes, one process for the composed ones); targets: overhead / floor '
          '<= 1.5; plant process CPU = CPU seconds of the process running the plant over its '
          'lockstep loop (all threads; composed: the three nodes) / periods; CPU of all '
          'processes = user + system seconds of the launcher and every node, start-up and the '
          'summary of the launcher included (the summary of a strided bag skips the metrics)')


def long_run(name: str, env: dict, tmp: str, stride: int = 1) -> None:
    """Run shipped scenario ``name`` composed, recording, between two embedded runs."""
    raw = with_stride(scenario(0.0, name), stride)
    config = from_parameters(raw)
    spool = Path(tmp) / 'spool'
    spool.mkdir(exist_ok=True)
    before = run_embedded(config, spool_dir=spool).wall_time
    r = run_workcell(raw, tmp, env, f'long_{name}_s{stride}', ['--compose'], check=False)
    after = run_embedded(config, spool_dir=spool).wall_time
    baseline = (before + after) / 2
    n = config.scenario.n_ticks
    print(f'{name}: {n} periods, stream stride {stride}, composed, recording: '
          f'{r["total"]:.1f} s launch to exit '
          f'(start-up {r["startup"]:.1f} s, lockstep {r["run"]:.1f} s, final ack '
          f'{r["flush"]:.1f} s); embedded {before:.1f} s and {after:.1f} s: ratio '
          f'{r["total"] / baseline:.2f} (lockstep alone {r["run"] / baseline:.2f}), overhead '
          f'{(r["run"] - baseline) / n * 1e6:.0f} us per period; {r["breakdown"]}',
          flush=True)
    if r['error']:
        print(f'{name}: the run FAILED the launcher\'s checks: {r["error"]}', flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--push-us', type=float, default=420.0)
    parser.add_argument('--scenario', default=None, metavar='NAME',
                        help='a shipped scenario (config/scenarios/NAME.yaml) instead of the '
                        'default with --push-us')
    parser.add_argument('--compose', action='store_true',
                        help='also run workcell --compose (recording and not), against the '
                        'one-process floor')
    parser.add_argument('--stream-stride', type=int, nargs='+', default=[1], metavar='N',
                        help='workcell.stream_stride values, each mode run at each in every '
                        'round (default 1)')
    parser.add_argument('--substeps', default=None, metavar='POLICY',
                        help='workcell.substeps for the rounds (default: as the scenario sets it)')
    parser.add_argument('--record-only', action='store_true',
                        help='skip the modes that do not record')
    parser.add_argument('--domain-id', type=int, default=97)
    parser.add_argument('--repeats', type=int, default=3,
                        help='rounds of the modes, each workcell run between two embedded '
                        'runs (default 3; 0: only --long)')
    parser.add_argument('--long', default='push_100nm_1um_s', metavar='NAME',
                        help='shipped scenario run once composed and recording after the '
                        'rounds (default push_100nm_1um_s; none: skip)')
    opts = parser.parse_args()
    raw = scenario(opts.push_us, opts.scenario)
    if opts.substeps is not None:
        raw['workcell']['substeps'] = opts.substeps
    for stride in opts.stream_stride:
        from_parameters(with_stride(raw, stride))  # a bad stride fails before any run
    env = workcell_environment(opts.domain_id)
    run_embedded(from_parameters(raw), n_ticks=2)  # warm numba's cache, as the nodes find it
    with tempfile.TemporaryDirectory() as tmp:
        if opts.repeats > 0:
            rounds(opts, raw, env, tmp)
        if opts.long != 'none':
            for stride in opts.stream_stride:
                long_run(opts.long, env, tmp, stride)


if __name__ == '__main__':
    main()

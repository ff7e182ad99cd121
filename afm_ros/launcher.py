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
workcell: start the nodes as separate processes, run one scenario, stop, summarize.

A Python launcher (ROS launch files need ``launch``, which users may lack): validates the
configuration (a parameters file, optionally a shipped scenario overlay on it:
``--scenario NAME``) before anything starts, gives every node the files ROS merges in order
(``--params-file`` base, overlay, then the launcher's own settings), isolates the run
(``--domain-id``, discovery on localhost), starts the recorder first and the nodes each in
its own process group, shows progress in simulated time, stops every node with SIGINT
(escalating to SIGKILL), exits non-zero naming the node that failed, and prints a summary
read back from the bag.
"""
from __future__ import annotations

import argparse
import copy
import datetime
import os
from pathlib import Path
import queue
import signal
import subprocess
import sys
import threading
import time
from typing import Any

import yaml

import afm_ros
from afm_ros import runsummary
from afm_ros.bag import BagError
from afm_ros.bag.reader import read_config
from afm_ros.bag.record import stored_parameters
from afm_ros.config import (
    available_scenarios,
    default_config_path,
    from_parameters,
    load_config,
    read_parameters_file,
    scenario_path,
)
from afm_ros.control.registry import available, check_names
from afm_ros.params import ParameterError

NODES = ('trajectory_node', 'controller_node', 'plant_node')
#: What a replay feeds the controller, and what it records of the controller.
REPLAYED = ('/tip_state', '/particle_state', '/height_setpoint')
REPLAY_OUTPUTS = ('/piezo_force', '/controller/diagnostics')
REPLAY_GRACE = 1.0
#: The recorder's priority. It must keep up within the lockstep writers' history
#: (afm_ros.topics.QOS): at nice 5, on 2 cores loaded by other work (load average ~4), with
#: that history then 100 samples (~0.3 s of ticks), it lost 38 of 6001 and 198 of 3001
#: /tip_state samples in 2 of 9 runs; a lower priority than the nodes it records is not safe.
RECORDER_NICENESS = 0
#: The Fast DDS profile next to the shipped parameters file.
FASTDDS_PROFILE = 'fastdds.xml'
STOP_TIMEOUT = 10.0


def executable(name: str) -> list[str]:
    """Command of node ``name``: the installed ``lib/afm_ros/<name>``, else ``-m``."""
    here = Path(sys.argv[0]).resolve().parent
    for folder in (here, Path(sys.prefix) / 'lib' / 'afm_ros'):
        candidate = folder / name
        if candidate.is_file() and os.access(candidate, os.X_OK) and folder.name == 'afm_ros':
            return [str(candidate)]
    return [sys.executable, '-m', f'afm_ros.nodes.{name}']


def run_environment(domain_id: int | None) -> dict[str, str]:
    """Environment of the nodes: own domain, localhost discovery, ament index set."""
    env = dict(os.environ)
    if domain_id is not None:
        env['ROS_DOMAIN_ID'] = str(domain_id)
    env.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    prefixes = [p for p in env.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]
    if sys.prefix not in prefixes:
        prefixes.append(sys.prefix)
    env['AMENT_PREFIX_PATH'] = os.pathsep.join(prefixes)
    source_root = str(Path(afm_ros.__file__).resolve().parent.parent)
    env['PYTHONPATH'] = os.pathsep.join(
        [source_root] + [p for p in env.get('PYTHONPATH', '').split(os.pathsep) if p])
    env['PYTHONUNBUFFERED'] = '1'
    # Fast DDS settings ROS QoS cannot express (config/fastdds.xml); the user's file wins.
    try:
        profile = default_config_path().parent / FASTDDS_PROFILE
    except FileNotFoundError:
        profile = None
    if profile is not None and profile.is_file():
        env.setdefault('FASTDDS_DEFAULT_PROFILES_FILE', str(profile))
    return env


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
                                     preexec_fn=(lambda: os.nice(niceness)) if niceness
                                     else None)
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


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        prog='workcell', description='Run one afm_ros scenario through the workcell.')
    parser.add_argument('--params', type=Path, default=None,
                        help='ROS parameters file (default: the shipped config/default.yaml)')
    parser.add_argument('--scenario', default=None, metavar='NAME',
                        help='shipped scenario overlay on the parameters file (config/'
                        f'scenarios/NAME.yaml); one of {", ".join(available_scenarios())}')
    parser.add_argument('--controller', default=None,
                        help=f'controller by name (default: controller.name); one of '
                        f'{", ".join(available())}')
    parser.add_argument('--domain-id', type=int, default=None,
                        help="ROS_DOMAIN_ID of the run (default: the environment's)")
    parser.add_argument('--bag-dir', type=Path, default=Path('bags'),
                        help="folder receiving the run's bag (default: bags/)")
    parser.add_argument('--name', default=None, help='run name (default: run_<time>)')
    parser.add_argument('--no-record', action='store_true', help='do not record a bag')
    parser.add_argument('--compression', choices=('none', 'zstd'), default='none')
    parser.add_argument('--quiet', action='store_true', help='no progress lines')
    parser.add_argument('--no-report', action='store_true',
                        help='do not write the figures and metrics next to the bag')
    parser.add_argument('--replay', type=Path, default=None, metavar='BAG',
                        help='drive the controller (--controller, default: the recorded '
                        'one) with the states recorded in BAG and record its commands: '
                        'what would this controller have commanded on that run')
    parser.add_argument('--from-bag', type=Path, default=None, metavar='BAG',
                        help='re-simulate the configuration stored in BAG and check that '
                        'the new run equals the recorded one')
    return parser.parse_args(argv)


def prepare(opts: argparse.Namespace) -> tuple[dict[str, Any], Path, list[Path],
                                               dict[str, Any]]:
    """
    Validate the configuration with the launcher's overrides.

    Return the effective (merged) parameters, their source, the parameters files the nodes
    get in order (base, scenario overlay; empty for a configuration stored in a bag), and
    the launcher's own settings that follow them.
    """
    source_bag = opts.from_bag or opts.replay
    if opts.from_bag is not None and opts.replay is not None:
        raise ParameterError('--from-bag and --replay exclude each other')
    if source_bag is not None and opts.scenario is not None:
        raise ParameterError('--scenario applies to a parameters file; --from-bag and '
                             '--replay run the configuration stored in the bag')
    files: list[Path] = []
    if source_bag is not None:
        try:
            raw = stored_parameters(read_config(source_bag))
        except BagError as exc:
            raise ParameterError(f'{source_bag}: no afm_ros run configuration stored '
                                 f'({exc})') from None
        path = source_bag
    else:
        path = opts.params or default_config_path()
        files = [Path(path)]
        if opts.scenario is None:
            raw = read_parameters_file(path)
        else:
            files.append(scenario_path(opts.scenario))  # names the choices if unknown
            # Merged as ROS merges the files: key by key, the overlay's value wins.
            raw = copy.deepcopy(dict(load_config(path, opts.scenario).raw))
    overrides: dict[str, Any] = {'workcell': {'record': not opts.no_record}}
    if opts.controller is not None:
        check_names([opts.controller])
        overrides['controller'] = {'name': opts.controller}
    for group, values in overrides.items():
        raw.setdefault(group, {}).update(values)
    from_parameters(raw)
    return raw, path, files, overrides


def _params_document(params: dict[str, Any]) -> str:
    return yaml.safe_dump({'/**': {'ros__parameters': params}}, sort_keys=False)


def parameters_args(log_dir: Path, raw: dict[str, Any], files: list[Path],
                    overrides: dict[str, Any]) -> list[str]:
    """
    Write the run's parameters files into ``log_dir``; return the nodes' ``--ros-args``.

    ``params.yaml`` holds the effective (merged) parameters, for the user. The nodes get
    ``files`` in order, as ``ros2 run ... --params-file A --params-file B`` would pass them
    (ROS merges them key by key, the later file's value winning, as :func:`prepare` did),
    then ``launcher_params.yaml`` with the launcher's own settings; a configuration stored
    in a bag (no ``files``) reaches them as ``params.yaml``.
    """
    params_file = log_dir / 'params.yaml'
    params_file.write_text(_params_document(raw))
    if files:
        launcher_file = log_dir / 'launcher_params.yaml'
        launcher_file.write_text(_params_document(overrides))
        files = files + [launcher_file]
    else:
        files = [params_file]
    return ['--ros-args'] + [arg for f in files for arg in ('--params-file', str(f))]


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``ros2 run afm_ros workcell``; returns the exit code."""
    opts = parse_args(argv)
    try:
        raw, source, files, overrides = prepare(opts)
    except (ParameterError, FileNotFoundError) as exc:
        print(f'error: {exc}', file=sys.stderr)
        return 2
    name = opts.name or datetime.datetime.now().strftime('run_%Y%m%d_%H%M%S')
    bag = opts.bag_dir / name
    if bag.exists():
        print(f'error: {bag} exists; choose another --name', file=sys.stderr)
        return 2
    opts.bag_dir.mkdir(parents=True, exist_ok=True)
    log_dir = opts.bag_dir / f'{name}.logs'
    log_dir.mkdir(exist_ok=True)
    ros_args = parameters_args(log_dir, raw, files, overrides)
    env = run_environment(opts.domain_id)
    lines: queue.Queue = queue.Queue()
    procs: dict[str, Process] = {}
    start = started = time.monotonic()
    code = 0
    failed: list[str] = []
    interrupted = False
    try:
        if not opts.no_record:
            command = ['workcell'] + (argv if argv is not None else sys.argv[1:])
            procs['recorder_node'] = Process(
                'recorder_node', _recorder_command(opts, raw, source, command, bag, log_dir)
                + ros_args, env, log_dir, lines, niceness=RECORDER_NICENESS)
        # The nodes start at once, the recorder's start-up overlapping theirs: none of
        # them publishes before the recorder's subscriptions matched (``workcell.record``;
        # nodes/runtime.wait_for_subscribers), and a recorder that exits early fails the run.
        started = time.monotonic()
        for node, cmd in _graph(opts, ros_args):
            procs[node] = Process(node, cmd, env, log_dir, lines)
        code, failed = _monitor(procs, lines, opts.quiet,
                                'player_node' if opts.replay else 'plant_node')
        if opts.replay and code == 0:
            # The player is done; give the controller time to answer the last ticks it
            # received (the command count is checked against the source bag below).
            time.sleep(REPLAY_GRACE)
    except KeyboardInterrupt:
        interrupted = True
        code = 130
    except RuntimeError as exc:
        print(f'error: {exc}', file=sys.stderr)
        code = 1
    finally:
        if _stop_all(procs, failed, interrupted):
            code = code or 1
    wall = time.monotonic() - start
    for node in failed:
        proc = procs[node]
        print(f'error: {node} failed (exit code {proc.proc.returncode}); last lines of '
              f'{proc.log_path}:\n{proc.tail()}', file=sys.stderr)
    runsummary.print_summary(
        bag if not opts.no_record else None, log_dir, wall,
        time.monotonic() - started if procs else 0.0, metrics=opts.replay is None,
        report=not opts.no_report)
    if code == 0 and opts.replay is None and not opts.no_record:
        code = runsummary.check_recorded(bag, procs['plant_node'].log_path)
    if code == 0 and opts.from_bag is not None and not opts.no_record:
        code = runsummary.compare_runs(opts.from_bag, bag)
    if code == 0 and opts.replay is not None and not opts.no_record:
        code = runsummary.compare_commands(opts.replay, bag)
    return code


def _recorder_command(opts: argparse.Namespace, raw: dict[str, Any], source: Path,
                      command: list[str], bag: Path, log_dir: Path) -> list[str]:
    """Write ``run_config.yaml`` (stored in the bag); return the recorder's command."""
    run_config = {'afm_ros_version': afm_ros.__version__,
                  'controller': raw['controller']['name'],
                  'source_parameters_file': str(source),
                  'scenario': opts.scenario,
                  'command': command,
                  'parameters': {'/**': {'ros__parameters': raw}}}
    config_file = log_dir / 'run_config.yaml'
    config_file.write_text(yaml.safe_dump(run_config, sort_keys=False))
    topics = ['--topics'] + list(REPLAYED + REPLAY_OUTPUTS) if opts.replay else []
    return executable('recorder_node') + ['--output', str(bag), '--config', str(config_file),
                                          '--compression', opts.compression] + topics


def _stop_all(procs: dict[str, Process], failed: list[str], interrupted: bool) -> bool:
    """
    Stop every process; add to ``failed`` those that exit with an error; True if any did.

    The nodes stop together (SIGINT to all, then each is waited for); the recorder after
    them, so that it gets what they sent until they stopped. After a Ctrl-C of the
    launcher (``interrupted``) no exit code counts as a failure.
    """
    new_failure = False
    peers = [n for n in ['player_node'] + list(NODES) if n in procs]
    for group in (peers, ['recorder_node'] if 'recorder_node' in procs else []):
        for node in group:
            procs[node].interrupt()
        for node in group:
            rc = procs[node].stop()
            if rc not in (0, None, -signal.SIGINT) and node not in failed and \
                    not interrupted:
                failed.append(node)
                new_failure = True
    return new_failure


def _graph(opts: argparse.Namespace, ros_args: list[str]) -> list[tuple[str, list[str]]]:
    """Return the nodes to start after the recorder, in order, with their commands."""
    if opts.replay is None:
        return [(node, executable(node) + ros_args) for node in NODES]
    subscribers = '1' if opts.no_record else '2'  # the controller (+ the recorder)
    return [('controller_node', executable('controller_node') + ros_args),
            ('player_node', executable('player_node') + [
                str(opts.replay), '--rate', '0', '--topics', *REPLAYED,
                '--wait-subscribers', subscribers, '--delay', '0.5'])]


def _monitor(procs: dict[str, Process], lines: queue.Queue, quiet: bool,
             finisher: str = 'plant_node') -> tuple[int, list[str]]:
    """Wait for ``finisher`` to finish; a node that exits first fails the run."""
    shown = -1
    while True:
        try:
            name, line = lines.get(timeout=0.1)
            if name == 'plant_node' and line.startswith('progress ') and not quiet:
                _, now, end = line.split()
                pct = int(100 * int(now) / max(int(end), 1))
                if pct // 10 > shown:
                    shown = pct // 10
                    print(f'  t = {int(now) * 1e-3:8.1f} us of {int(end) * 1e-3:.1f} us '
                          f'({pct:3d} %)', flush=True)
        except queue.Empty:
            pass
        done_rc = procs[finisher].poll()
        if done_rc is not None:
            return (0, []) if done_rc == 0 else (1, [finisher])
        for node, proc in procs.items():
            rc = proc.poll()
            if rc is not None and node != finisher:
                return 1, [node]


if __name__ == '__main__':
    sys.exit(main())

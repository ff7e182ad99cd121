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
``--scenario NAME``) and the command line before anything starts, gives every node the
files ROS merges in order (``--params-file`` base, overlay, then the launcher's own
settings), isolates the run (a domain ID of its own, picked unless ``--domain-id`` names
one; discovery on localhost unless ``--discovery`` widens it; afm_ros.isolation), starts
the recorder first and the nodes each in its own process group (they die with the
launcher: afm_ros.processes), shows progress in simulated time, stops every node with
SIGINT (escalating to SIGKILL), removes the stale shared memory of killed nodes, and says
how the run ended (:data:`RUN_CODES`), with a summary read back from the bag.
"""
from __future__ import annotations

import argparse
import copy
import datetime
import os
from pathlib import Path
import queue
import signal
import sys
import time
from typing import Any

import yaml

import afm_ros
from afm_ros import runsummary
from afm_ros.bag import BagError
from afm_ros.bag.reader import read_config, verify
from afm_ros.bag.record import stored_parameters
from afm_ros.config import (
    default_config_path,
    from_parameters,
    load_config,
    parameters_document,
    read_parameters_file,
    scenario_path,
)
from afm_ros.control.registry import check_names
from afm_ros.isolation import (
    discovery_environment,
    pick_domain,
)
from afm_ros.launch_options import LOCAL_CHOICES, parse_args  # noqa: F401 - re-exported
from afm_ros.params import ParameterError
from afm_ros.processes import (
    describe_exit,
    monitor,
    Process,
    remove_stale_shm,
    RUN_CODES,
    RUN_COMPLETE,
    RUN_CONFIG,
    run_ending,
    shm_files,
    stop_all,
    STOP_TIMEOUT,
)
from afm_ros.statuslines import CONSOLE_FORMAT
from afm_ros.topics import namespace_args, view_names

NODES = ('trajectory_node', 'controller_node', 'plant_node')
#: Stopped together first at the end of a run; the recorder after them.
PEERS = ['player_node'] + list(NODES)
#: Nodes that only watch the run (--viz, --live): stopped with the peers.
VIEWS = ['viz_node', 'live_node']
#: What a replay feeds the controller, and what it records of the controller.
REPLAYED = ('/tip_state', '/particle_state', '/height_setpoint')
REPLAY_OUTPUTS = ('/piezo_force', '/controller/diagnostics')
#: The recorder's priority. It must keep up within the lockstep writers' history
#: (afm_ros.topics.QOS): at nice 5, on 2 cores loaded by other work (load average ~4), with
#: that history then 100 samples (~0.3 s of ticks), it lost 38 of 6001 and 198 of 3001
#: /tip_state samples in 2 of 9 runs; a lower priority than the nodes it records is not safe.
RECORDER_NICENESS = 0
#: The Fast DDS profile next to the shipped parameters file.
FASTDDS_PROFILE = 'fastdds.xml'
__all__ = ['main', 'run_environment', 'STOP_TIMEOUT', 'RUN_CODES']


def executable(name: str) -> list[str]:
    """
    Command of node ``name``: the installed ``lib/afm_ros/<name>``, else ``python -m``.

    The fallback runs the node's module from this checkout (``python -m afm_ros.launcher``
    without an install): ``afm_ros.nodes.<name>`` (every node's module has its name).
    """
    here = Path(sys.argv[0]).resolve().parent
    for folder in (here, Path(sys.prefix) / 'lib' / 'afm_ros'):
        candidate = folder / name
        if candidate.is_file() and os.access(candidate, os.X_OK) and folder.name == 'afm_ros':
            return [str(candidate)]
    return [sys.executable, '-m', f'afm_ros.nodes.{name}']


def run_environment(domain_id: int | None, log_dir: Path | None = None,
                    discovery: str = 'localhost',
                    static_peers: str | None = None) -> dict[str, str]:
    """
    Environment of the nodes: own domain, localhost discovery, own log folder, ament index.

    ``ROS_AUTOMATIC_DISCOVERY_RANGE`` is ``discovery`` and ``ROS_STATIC_PEERS`` is
    ``static_peers`` (unset when None) whatever the caller's environment holds
    (:func:`afm_ros.isolation.discovery_environment`); ``ROS_LOG_DIR`` is ``log_dir``, so
    that the nodes' rcl log files stay with the run instead of ``~/.ros/log``.
    ``RCUTILS_CONSOLE_OUTPUT_FORMAT`` is rcutils' default whatever the caller's says: the
    launcher reads the nodes' status lines from their console output
    (:mod:`afm_ros.statuslines`), which another format (a ``{message}`` followed by
    ``{file_name}``, or none) would hide.
    """
    env = dict(os.environ)
    env['RCUTILS_CONSOLE_OUTPUT_FORMAT'] = CONSOLE_FORMAT
    if domain_id is not None:
        env['ROS_DOMAIN_ID'] = str(domain_id)
    discovery_environment(env, discovery, static_peers)
    if log_dir is not None:
        env['ROS_LOG_DIR'] = str(Path(log_dir).resolve())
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


def prepare(opts: argparse.Namespace) -> tuple[dict[str, Any], Path, list[Path],
                                               dict[str, Any]]:
    """
    Validate the configuration with the launcher's overrides.

    Return the effective (merged) parameters, their source, the parameters files the nodes
    get in order (base, scenario overlay; empty for a configuration stored in a bag), and
    the launcher's own settings that follow them.
    """
    source_bag = opts.from_bag or opts.replay
    if opts.compose and opts.replay is not None:
        raise ParameterError('--compose composes the plant, controller and trajectory; '
                             '--replay runs the controller alone (leave --compose out)')
    if getattr(opts, 'compose', False) and opts.nodes is not None \
            and not set(NODES) <= opts.nodes:
        raise ParameterError('--compose runs plant, controller and trajectory in one process; '
                             '--nodes must name all three (or leave --compose out)')
    if opts.nodes is not None and opts.domain_id is None:
        # A picked domain is this machine's choice: the other host would pick its own.
        raise ParameterError('--nodes needs --domain-id: every host of the run must use the '
                             'same domain')
    if opts.nodes is not None and opts.discovery == 'localhost' and not opts.static_peers:
        print('warning: --nodes with localhost discovery and no --static-peers: only nodes '
              'on this machine can join (--discovery subnet or --static-peers HOST reach '
              'another)', file=sys.stderr)
    if opts.from_bag is not None and opts.replay is not None:
        raise ParameterError('--from-bag and --replay exclude each other')
    if source_bag is not None and opts.scenario is not None:
        raise ParameterError('--scenario applies to a parameters file; --from-bag and '
                             '--replay run the configuration stored in the bag')
    files: list[Path] = []
    if source_bag is not None:
        try:
            # Every chunk and count checked first: a re-simulation or replay must not run
            # for minutes and then fail on a damaged source.
            verify(source_bag)
        except BagError as exc:
            raise ParameterError(f'{source_bag}: {exc}') from None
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
    params_file.write_text(parameters_document(raw))
    if files:
        launcher_file = log_dir / 'launcher_params.yaml'
        launcher_file.write_text(parameters_document(overrides))
        files = files + [launcher_file]
    else:
        files = [params_file]
    return ['--ros-args'] + [arg for f in files for arg in ('--params-file', str(f))]


class _LauncherSignal(Exception):
    """The launcher itself got SIGINT or SIGTERM: stop the run."""

    def __init__(self, signum: int) -> None:
        super().__init__(signal.Signals(signum).name)
        self.signum = signum


def _on_signal(signum: int, _frame: Any) -> None:
    # Once: a second signal while the nodes are being stopped must not abort the stop.
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, signal.SIG_IGN)
    raise _LauncherSignal(signum)


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``ros2 run afm_ros workcell``; returns the exit code (RUN_CODES)."""
    opts = parse_args(argv)
    try:
        raw, source, files, overrides = prepare(opts)
    except (ParameterError, FileNotFoundError) as exc:
        print(f'error: {exc}', file=sys.stderr)
        return RUN_CONFIG
    name = opts.name or datetime.datetime.now().strftime('run_%Y%m%d_%H%M%S')
    bag = opts.bag_dir / name
    if bag.exists():
        print(f'error: {bag} exists; choose another --name', file=sys.stderr)
        return RUN_CONFIG
    domain, lease = opts.domain_id, None
    if domain is None:
        try:
            domain, lease = pick_domain()
        except RuntimeError as exc:
            print(f'error: {exc}', file=sys.stderr)
            return RUN_CONFIG
    opts.bag_dir.mkdir(parents=True, exist_ok=True)
    log_dir = opts.bag_dir / f'{name}.logs'
    log_dir.mkdir(exist_ok=True)
    base_args = parameters_args(log_dir, raw, files, overrides)
    ros_args = base_args + namespace_args(opts.namespace)
    env = run_environment(domain, log_dir, opts.discovery, opts.static_peers)
    if not opts.quiet or lease is not None:
        how = 'picked: unused on this machine' if lease is not None else '--domain-id'
        print(f'domain: ROS_DOMAIN_ID={domain} ({how}), discovery '
              f'{env["ROS_AUTOMATIC_DISCOVERY_RANGE"]}', flush=True)
    lines: queue.Queue = queue.Queue()
    procs: dict[str, Process] = {}
    finisher = 'player_node' if opts.replay else 'plant_node'
    start = started = time.monotonic()
    failed: list[str] = []
    stopped_by: int | None = None
    shm_before = shm_files()
    handlers = {sig: signal.signal(sig, _on_signal) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        # The views first: they are not peers of the lockstep, and must be discovered
        # before tick 0 to see the whole run.
        for node, cmd in _views(opts, ros_args):
            procs[node] = Process(node, cmd, env, log_dir, lines)
        if not opts.no_record and _local(opts, 'recorder_node'):
            command = ['workcell'] + (argv if argv is not None else sys.argv[1:])
            procs['recorder_node'] = Process(
                'recorder_node', _recorder_command(opts, raw, source, command, bag, log_dir)
                + base_args, env, log_dir, lines, niceness=RECORDER_NICENESS)
        # The nodes start at once, the recorder's start-up overlapping theirs: none of
        # them publishes before the recorder's subscriptions matched (``workcell.record``;
        # nodes/runtime.wait_for_subscribers), and a recorder that exits early fails the run.
        started = time.monotonic()
        for node, cmd in _graph(opts, ros_args,
                                from_parameters(raw).workcell.startup_timeout):
            if _local(opts, node):
                procs[node] = Process(node, cmd, env, log_dir, lines)
        if finisher not in procs:
            # The plant runs on another host: serve until stopped (monitor returns on a
            # node's exit, or the launcher's signal).
            finisher = next((n for n in procs if n in PEERS), next(iter(procs), finisher))
        # The player (--answers) ends only once every tick is answered.
        failed = monitor(procs, lines, opts.quiet, finisher)
    except _LauncherSignal as exc:
        stopped_by = exc.signum
    finally:
        try:
            stop_all(procs, PEERS + VIEWS, failed, stopped_by is not None)
        except _LauncherSignal:  # a signal between the handlers' reset and the stop
            stopped_by = stopped_by or signal.SIGINT
            stop_all(procs, PEERS + VIEWS, failed, True)
        for sig, handler in handlers.items():
            signal.signal(sig, handler)
    for node, proc in procs.items():
        # The node's stop watcher ended it (nodes/runtime.STOP_DEADLINE): say where it hung.
        hung = [ln for ln in proc.tail(200).splitlines() if 'and the node is still' in ln]
        if hung:
            print(f'warning: {node} did not stop by itself: {hung[-1].removeprefix("error: ")} '
                  f'(stacks in {proc.log_path})', file=sys.stderr)
        if proc.killed_in_teardown:
            print(f'warning: {node} hung in destroying its DDS entities after its work was done '
                  f'and every reader had acknowledged it (exit {proc.exit_code} reported); '
                  f'killed after {STOP_TIMEOUT:g} s, nothing lost (stacks in {proc.log_path})',
                  file=sys.stderr)
    removed = remove_stale_shm(shm_before)
    if removed:
        print(f"removed {len(removed)} stale Fast DDS shared-memory files of the run's "
              f'killed nodes from /dev/shm', flush=True)
    wall = time.monotonic() - start
    for node in failed:
        proc = procs[node]
        print(f'error: {node} failed (exit code {proc.exit_code}: '
              f'{describe_exit(proc.exit_code)}); last lines of '
              f'{proc.log_path}:\n{proc.tail()}', file=sys.stderr)
    code, ending = run_ending(procs, failed, finisher, stopped_by)
    print(f'run: {ending}', flush=True)
    if code != RUN_COMPLETE:
        print(f'error: run not complete: {ending}', file=sys.stderr)
    runsummary.print_summary(
        bag if not opts.no_record and 'recorder_node' in procs else None, log_dir, wall,
        time.monotonic() - started if procs else 0.0, metrics=opts.replay is None,
        report=not opts.no_report, complete=code == RUN_COMPLETE)
    if code == 0 and opts.replay is None and not opts.no_record and 'plant_node' in procs \
            and 'recorder_node' in procs:
        code = runsummary.check_recorded(bag, procs['plant_node'].log_path)
    if code == 0 and opts.from_bag is not None and not opts.no_record:
        code = runsummary.compare_runs(opts.from_bag, bag)
    if code == 0 and opts.replay is not None and not opts.no_record:
        code = runsummary.compare_commands(opts.replay, bag)
    if lease is not None:
        lease.close()
    return code


def _local(opts: argparse.Namespace, node: str) -> bool:
    """Whether ``node`` runs here (``--nodes``; a node it cannot name, e.g. the player, does)."""
    return opts.nodes is None or node not in {f'{n}_node' for n in LOCAL_CHOICES} \
        or node in opts.nodes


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
    if opts.viz and not opts.replay:
        # The view's topics are recorded like the run's, from its first tick: the recorder
        # subscribes the contract's topics (which the nodes wait for) once they are matched.
        topics = ['--wait-for'] + view_names(opts.namespace)
    # In the root namespace (the plant awaits /recorder_node), recording the run's one.
    return executable('recorder_node') + ['--output', str(bag), '--config', str(config_file),
                                          '--compression', opts.compression,
                                          '--namespace', opts.namespace] + topics


def _views(opts: argparse.Namespace, ros_args: list[str]) -> list[tuple[str, list[str]]]:
    """Return the view nodes (--viz, --live) with their commands."""
    views = []
    if opts.viz:
        views.append(('viz_node', executable('viz_node') + ros_args))
    if opts.live is not None:
        views.append(('live_node', executable('live_node') + ['--port', str(opts.live)]
                      + ros_args))
    return views


def _graph(opts: argparse.Namespace, ros_args: list[str], startup_timeout: float
           ) -> list[tuple[str, list[str]]]:
    """
    Return the nodes to start after the recorder, in order, with their commands.

    A replay's player waits for the controller (and the recorder) as long as the plant
    would, ``workcell.startup_timeout``: the controller subscribes only once its kernels
    are warm, which with an empty numba cache takes tens of seconds.
    """
    if opts.replay is None and opts.compose:
        # One process, kept under the plant's name: its log holds the plant's progress,
        # loop summary and published counts, which the launcher reads (check_recorded).
        return [('plant_node', executable('workcell_composed') + ros_args)]
    if opts.replay is None:
        return [(node, executable(node) + ros_args) for node in NODES]
    subscribers = '1' if opts.no_record else '2'  # the controller (+ the recorder)
    return [('controller_node', executable('controller_node') + ros_args),
            # In lockstep with the controller's answers: a bag of any length replays whole.
            ('player_node', executable('player_node') + [
                str(opts.replay), '--rate', '0', '--topics', *REPLAYED,
                '--answers', '/piezo_force',
                '--wait-subscribers', subscribers, '--wait-timeout', f'{startup_timeout:g}',
                '--delay', '0.5']
             + (['--ros-args'] + namespace_args(opts.namespace) if opts.namespace != '/'
                else []))]


if __name__ == '__main__':
    sys.exit(main())

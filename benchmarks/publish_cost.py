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
What one publish costs the publishing thread, per Fast DDS profile.

One writer process publishes /tip_state ticks (the workcell's CDR bytes, the contract's
QoS: reliable, transient local, depth 1000) with a busy gap between them; ``--readers``
processes subscribe as the workcell's nodes do (raw, reliable). The writer times each
``publish`` call and counts the context switches of its Fast DDS event thread
(``dds.ev.*``, from ``/proc``). Each round runs the launcher's profile
(``config/fastdds.xml``) and the same profile without ``nack_supression_duration``
(Fast DDS's default, 0), alternated; it prints every run and the median per profile::

    shipped profile           13.2 us per publish (runs 12.1-15.3), 0.05 wakes per publish
    without nack suppression  33.0 us per publish (runs 29.7-40.2), 2.13 wakes per publish

(the wakes: the event thread's). The figures above are an example of the format.

Run::

    source scripts/env.sh && python benchmarks/publish_cost.py [--rounds 3] [--readers 1]
"""
import argparse
import os
from pathlib import Path
import statistics
import subprocess
import sys
import tempfile
import time
import xml.etree.ElementTree as ET

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
sys.path.insert(0, str(Path(__file__).resolve().parent))

from transport_floor import _busy, _subscribe, _tick, stop_peers  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
PROFILE = ROOT / 'config' / 'fastdds.xml'
#: Seconds a reader lives at most (the main process stops it once the writer is done).
LIFETIME = 120.0


def _event_thread_switches() -> int:
    """Return the voluntary context switches of this process's Fast DDS event threads."""
    total = 0
    for status in Path('/proc/self/task').glob('*/status'):
        fields = dict(line.split(':\t', 1) for line in status.read_text().splitlines()
                      if ':\t' in line)
        if fields.get('Name', '').strip().startswith('dds.ev'):
            total += int(fields['voluntary_ctxt_switches'])
    return total


def reader(node) -> int:
    """Subscribe to /tip_state as the nodes do; spin until stopped."""
    from sensor_msgs.msg import JointState

    from afm_ros.nodes.runtime import spin_once
    _subscribe(node, JointState, '/tip_state', lambda msg: None, False)
    deadline = time.monotonic() + LIFETIME
    while time.monotonic() < deadline:
        spin_once(node, timeout_sec=0.1)
    return 0


def writer(node, ticks: int, gap: float, readers: int) -> int:
    """Publish ``ticks`` ticks once ``readers`` matched; print mean us and wakes per publish."""
    from sensor_msgs.msg import JointState

    from afm_ros.nodes.qos import profile_for_topic
    from afm_ros.nodes.runtime import EXIT_WATCHDOG, NodeExit
    pub = node.create_publisher(JointState, '/tip_state', profile_for_topic('/tip_state'))
    deadline = time.monotonic() + 30.0
    while pub.get_subscription_count() < readers:
        if time.monotonic() > deadline:
            raise NodeExit(EXIT_WATCHDOG, f'{readers} readers did not appear')
        time.sleep(0.02)
    time.sleep(0.5)  # the readers' acknowledgements of the match settle
    messages = [_tick('/tip_state', k, False) for k in range(ticks)]
    wakes = _event_thread_switches()
    spent = 0.0
    for msg in messages:
        _busy(gap)
        start = time.perf_counter()
        pub.publish(msg)
        spent += time.perf_counter() - start
    wakes = _event_thread_switches() - wakes
    print(f'{spent / ticks * 1e6:.3f} {wakes / ticks:.4f}')
    return 0


def without_nack_suppression(folder: str) -> Path:
    """Write the shipped profile without ``nack_supression_duration``; return its path."""
    ET.register_namespace('', 'http://www.eprosima.com')
    tree = ET.parse(PROFILE)
    for parent in tree.iter():
        for child in list(parent):
            if child.tag.endswith('nack_supression_duration'):
                parent.remove(child)
    path = Path(folder) / 'fastdds_without_nack_suppression.xml'
    tree.write(path, xml_declaration=True, encoding='UTF-8')
    return path


def run_once(profile: Path, ticks: int, gap: float, readers: int,
             env: dict[str, str] | None = None) -> tuple[float, float]:
    """
    Run the readers and the writer with ``profile``; return (us, wakes) per publish.

    ``env``: the processes' environment (default this one's), the profile added to it.
    """
    env = dict(os.environ if env is None else env, FASTDDS_DEFAULT_PROFILES_FILE=str(profile))
    env.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    cmd = [sys.executable, __file__, '--ticks', str(ticks), '--gap', str(gap),
           '--readers', str(readers)]
    peers = [subprocess.Popen(cmd + ['--role', 'reader'], env=env, stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL) for _ in range(readers)]
    try:
        out = subprocess.run(cmd + ['--role', 'writer'], env=env, capture_output=True,
                             text=True, timeout=LIFETIME)
    finally:
        stop_peers(peers)
    if out.returncode != 0:
        sys.exit(f'publish_cost writer failed:\n{out.stdout}\n{out.stderr}')
    us, wakes = out.stdout.split()[-2:]
    return float(us), float(wakes)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--rounds', type=int, default=3)
    parser.add_argument('--ticks', type=int, default=4000)
    parser.add_argument('--gap', type=float, default=1e-4,
                        help='busy seconds between publishes (default 1e-4)')
    parser.add_argument('--readers', type=int, default=1,
                        help='reader processes (the composed workcell: 1, the recorder)')
    parser.add_argument('--role', choices=('reader', 'writer'))
    opts = parser.parse_args()
    if opts.role is not None:
        from types import SimpleNamespace

        from afm_ros.nodes.runtime import run_node
        body = reader if opts.role == 'reader' else (
            lambda node: writer(node, opts.ticks, opts.gap, opts.readers))
        sys.exit(run_node(f'publish_cost_{opts.role}',
                          lambda node: SimpleNamespace(run=lambda: body(node)), [sys.argv[0]]))
    with tempfile.TemporaryDirectory(prefix='afm_publish_cost_') as folder:
        profiles = {'shipped profile': PROFILE,
                    'without nack suppression': without_nack_suppression(folder)}
        got: dict[str, list[tuple[float, float]]] = {name: [] for name in profiles}
        for k in range(opts.rounds):
            for name, path in profiles.items():
                us, wakes = run_once(path, opts.ticks, opts.gap, opts.readers)
                got[name].append((us, wakes))
                print(f'round {k + 1} {name:25s} {us:6.1f} us per publish, '
                      f'event-thread wakes per publish {wakes:.2f}', flush=True)
    print(f'{opts.readers} reader process(es), {opts.ticks} publishes per run, '
          f'{opts.gap * 1e6:.0f} us busy between them:')
    for name, runs in got.items():
        costs = [us for us, _ in runs]
        print(f'{name:25s} {statistics.median(costs):.1f} us per publish (runs '
              f'{min(costs):.1f}-{max(costs):.1f}), '
              f'{statistics.median(w for _, w in runs):.2f} wakes per publish')


if __name__ == '__main__':
    main()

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
The launcher's command line: ``workcell --help``, each option checked as it is parsed.

A bad value (a domain ID outside 0-232, a run name that is not one path component, a
namespace rcl would refuse, an unknown ``--nodes`` entry) is argparse's exit 2 naming the
option and the reason, before anything is written or started. Pure Python (argparse).
"""
from __future__ import annotations

import argparse
from pathlib import Path
import sys

from afm_ros.config import available_scenarios
from afm_ros.control.registry import available
from afm_ros.isolation import check_domain_id, DISCOVERY_RANGES
from afm_ros.topics import namespace


def _domain_id(text: str) -> int:
    """Parse ``--domain-id`` (argparse type: a bad value is exit 2 with the reason)."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'{text!r} is not an integer') from None
    try:
        warning = check_domain_id(value)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc).removeprefix('--domain-id ')) from None
    if warning:
        print(f'warning: {warning}', file=sys.stderr)
    return value


def _run_name(text: str) -> str:
    """Parse ``--name``: one path component, so the bag and logs stay in --bag-dir."""
    if not text or text in ('.', '..') or '/' in text or '\\' in text or '\0' in text \
            or text.startswith('-'):
        raise argparse.ArgumentTypeError(
            f'{text!r} is not a run name: one path component (no "/", not "." or "..", not '
            f'starting with "-"); the bag goes to --bag-dir/NAME')
    return text


def _namespace(text: str) -> str:
    """Parse ``--namespace`` (``cell1`` or ``/cell1``) as rcl writes it: ``/cell1``."""
    try:
        return namespace(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


#: What ``--nodes`` may name: the lockstep nodes and the recorder.
LOCAL_CHOICES = ('plant', 'controller', 'trajectory', 'recorder')


def _node_list(text: str) -> set[str]:
    """Parse ``--nodes plant,recorder`` into node names (``plant_node``, ...)."""
    names = {n.strip().removesuffix('_node') for n in text.split(',') if n.strip()}
    unknown = sorted(names - set(LOCAL_CHOICES))
    if unknown or not names:
        raise argparse.ArgumentTypeError(
            f'{", ".join(unknown) or repr(text)}: --nodes takes {",".join(LOCAL_CHOICES)}')
    return {f'{n}_node' for n in names}


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    """Parse the launcher's arguments (``sys.argv[1:]`` for None); exit 2 on a bad one."""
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
    parser.add_argument('--domain-id', type=_domain_id, default=None,
                        help='ROS_DOMAIN_ID of the run, 0-232 (0-101 and 215-232 safe on '
                        'Linux; default: one nobody on this machine uses, picked and '
                        'printed; ROS_DOMAIN_ID of the environment is not used)')
    parser.add_argument('--discovery', choices=DISCOVERY_RANGES, default='localhost',
                        help='ROS_AUTOMATIC_DISCOVERY_RANGE of the nodes (default: '
                        'localhost, whatever the environment says; subnet lets other '
                        'machines see and publish to the run)')
    parser.add_argument('--static-peers', default=None, metavar='HOSTS',
                        help='ROS_STATIC_PEERS of the nodes (default: none, whatever the '
                        'environment says)')
    parser.add_argument('--namespace', type=_namespace, default='/', metavar='NS',
                        help='ROS namespace of every node (-r __ns:=/NS): the topics become '
                        '/NS/tip_state..., so workcells in different namespaces share a '
                        'domain without seeing each other (default: none)')
    parser.add_argument('--nodes', type=_node_list, default=None, metavar='LIST',
                        help='start only these of plant,controller,trajectory,recorder '
                        '(comma-separated; default: all); the others are awaited over the '
                        'network (another host: --discovery subnet or --static-peers). '
                        'Without the plant the launcher serves until stopped (Ctrl-C)')
    parser.add_argument('--bag-dir', type=Path, default=Path('bags'),
                        help="folder receiving the run's bag (default: bags/)")
    parser.add_argument('--name', default=None, type=_run_name,
                        help='run name: the bag folder and <name>.logs inside --bag-dir, '
                        'one path component (default: run_<time>)')
    parser.add_argument('--no-record', action='store_true', help='do not record a bag')
    parser.add_argument('--viz', action='store_true',
                        help='also run viz_node: /visualization/markers and /diagnostics '
                        '(/tf where tf2_msgs is installed); docs/VISUALIZATION.md')
    parser.add_argument('--live', nargs='?', type=int, const=8765, default=None,
                        metavar='PORT',
                        help='also serve the run to Foxglove on ws://127.0.0.1:PORT (default '
                        '8765); layout config/foxglove/afm_workcell.json')
    parser.add_argument('--compose', action='store_true',
                        help='run the plant, trajectory and controller nodes in one process '
                        'on one executor (workcell_composed; same node names and topics; '
                        'the recorder and the views stay processes of their own)')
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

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
``afm_bag``: inspect and recover bags.

``afm_bag info PATH`` prints files, size, duration, topics with types and counts, and the
stored run configuration, after a full checksum-validating pass. ``afm_bag recover IN OUT``
writes a finalized copy of an unfinished bag. Errors print ``error: ...`` to stderr and
exit with status 1 (2 for bad usage), never a traceback; inputs are never modified.
"""
from __future__ import annotations

import argparse
import sys

from afm_ros.bag import BagError
from afm_ros.bag.reader import bag_info, BagInfo, check_topics
from afm_ros.bag.recover import recover


def _size(num: int) -> str:
    value = float(num)
    for unit in ('B', 'KiB', 'MiB', 'GiB'):
        if value < 1024 or unit == 'GiB':
            return f'{value:.1f} {unit}' if unit != 'B' else f'{num} B'
        value /= 1024
    return f'{num} B'


def _seconds(ns: int) -> str:
    sign = '-' if ns < 0 else ''
    sec, nsec = divmod(abs(ns), 1_000_000_000)
    return f'{sign}{sec}.{nsec:09d} s'


def format_info(info: BagInfo, show_config: bool = True,
                topics: list[str] | None = None) -> str:
    """Return the ``info`` report of a bag as text (all topics, or only ``topics``)."""
    shown = sorted(info.topics) if topics is None else topics
    lines = [
        f'Files:             {", ".join(str(f) for f in info.files)}',
        f'Bag size:          {_size(info.size_bytes)}',
        'Storage id:        mcap',
        f'ROS distro:        {info.ros_distro or "unknown"}',
        f'Compression:       {info.compression}',
        f'Duration:          {_seconds(info.duration_ns)}',
        f'Start:             {_seconds(info.start_ns)} ({info.start_ns} ns)',
        f'End:               {_seconds(info.end_ns)} ({info.end_ns} ns)',
        f'Messages:          {info.message_count}',
        'Topic information:',
    ]
    width = max((len(t) for t in shown), default=0)
    type_width = max((len(info.topics[t].type) for t in shown), default=0)
    for name in shown:
        topic = info.topics[name]
        lines.append(f'  {name:<{width}}  {topic.type:<{type_width}}  '
                     f'count: {topic.message_count}')
    if show_config:
        if info.config_yaml is None:
            lines.append('Configuration:     none stored')
        else:
            lines.append('Configuration:')
            lines.extend('  ' + line for line in info.config_yaml.rstrip('\n').splitlines())
    return '\n'.join(lines)


def _info(args: argparse.Namespace) -> int:
    info = bag_info(args.path)
    check_topics(args.topics, info.topics, args.path)
    print(format_info(info, show_config=not args.no_config, topics=args.topics))
    return 0


def _recover(args: argparse.Namespace) -> int:
    report = recover(args.input, args.output, compression=args.compression)
    for problem in report.problems:
        print(f'note: {problem}', file=sys.stderr)
    counts = ', '.join(f'{t}: {n}' for t, n in sorted(report.counts.items())) or 'none'
    print(f'recovered {report.messages} messages from {report.chunks} chunks '
          f'({report.skipped_chunks} damaged chunks skipped, {report.bytes_read} of '
          f'{report.bytes_total} bytes read) into {report.output}')
    print(f'per topic: {counts}')
    print(f'configuration: {"copied" if report.config_found else "none found"}')
    return 0


def build_parser() -> argparse.ArgumentParser:
    """Return the argument parser of ``afm_bag``."""
    parser = argparse.ArgumentParser(prog='afm_bag', description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest='command', required=True)
    info = sub.add_parser('info', help='topics, types, counts, duration, stored config')
    info.add_argument('path', help='bag folder or .mcap file')
    info.add_argument('--topics', nargs='+', help='show only these topics')
    info.add_argument('--no-config', action='store_true', help='omit the configuration')
    info.set_defaults(func=_info)
    rec = sub.add_parser('recover', help='write a finalized copy of an unfinished bag')
    rec.add_argument('input', help='unfinished bag folder or .mcap file (left unchanged)')
    rec.add_argument('output', help='new bag folder to create')
    rec.add_argument('--compression', choices=('none', 'zstd'), default='none')
    rec.set_defaults(func=_recover)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run ``afm_bag``; return the exit status."""
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except BagError as exc:
        print(f'error: {exc}', file=sys.stderr)
        return 1
    except OSError as exc:
        print(f'error: {exc.strerror or exc}: {exc.filename or ""}', file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print('error: interrupted', file=sys.stderr)
        return 130


if __name__ == '__main__':
    sys.exit(main())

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
Integrity checks shared by every bag reader: files confined to the bag, counts, chunks.

:mod:`afm_ros.bag.reader` applies them, so ``afm_bag info``, the player, the
re-simulation, the replay, the report and recovery accept and reject the same bags: a
``metadata.yaml`` that names a file outside its folder, or counts other messages (per topic
or in total) than the data holds, is a :class:`~afm_ros.bag.BagError`; a damaged chunk is
named by its number, byte offset and log times.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any

from mcap.summary import Summary
import yaml

from afm_ros.bag import BagError


def problem(exc: Exception) -> str:
    """Return a one-line description of a parse error."""
    if isinstance(exc, yaml.MarkedYAMLError) and exc.problem_mark is not None:
        return f'{exc.problem} at line {exc.problem_mark.line + 1}'
    if isinstance(exc, KeyError):
        return f'no key {exc}'
    return ' '.join(str(exc).split())


def confined(folder: Path, name: object) -> Path:
    """
    Return ``folder / name`` for an entry of ``relative_file_paths``; BagError if outside.

    rosbag2 names the files of a bag relative to its folder; an absolute path, a ``..``
    component or a symbolic link that leads out of the folder would make every reader
    (info, player, re-simulation, replay, report) read a file that is not the bag's.
    """
    meta = folder / 'metadata.yaml'
    text = str(name)
    if not isinstance(name, str) or not text or Path(text).is_absolute() or \
            '..' in Path(text).parts:
        raise BagError(f'{meta} lists {text!r}: bag files must be paths inside the bag '
                       'folder (relative, no "..")')
    file = folder / text
    root = folder.resolve()
    if file.exists() and not file.resolve().is_relative_to(root):
        raise BagError(f'{meta} lists {text!r}, which leads outside the bag folder '
                       f'({file.resolve()})')
    return file


def summary_counts(summaries: list[Summary]) -> dict[str, int] | None:
    """Return the messages per topic the files' summary statistics give (None: absent)."""
    counts: dict[str, int] = {}
    for summary in summaries:
        stats = summary.statistics
        if stats is None:
            return None
        for channel in summary.channels.values():
            counts[channel.topic] = counts.get(channel.topic, 0) + \
                stats.channel_message_counts.get(channel.id, 0)
    return counts


def check_counts(meta: dict[str, Any], counts: dict[str, int], folder: Path,
                 source: str = 'the MCAP holds') -> None:
    """
    Raise BagError unless ``metadata.yaml`` counts what the data holds.

    Per topic (every topic of either side) and in total (``message_count``), so that no
    reader trusts a ``metadata.yaml`` that another reader would reject.
    """
    listed: dict[str, int] = {}
    try:
        for entry in meta.get('topics_with_message_count') or []:
            listed[str(entry['topic_metadata']['name'])] = int(entry['message_count'])
        total = int(meta.get('message_count', sum(listed.values())))
    except (KeyError, TypeError, ValueError) as exc:
        raise BagError(f'{folder / "metadata.yaml"} has a malformed topic entry '
                       f'({problem(exc)})') from None
    for name in sorted(set(listed) | set(counts)):
        if listed.get(name, 0) != counts.get(name, 0):
            raise BagError(f'{folder} is inconsistent: metadata.yaml says '
                           f'{listed.get(name, 0)} messages on {name}, {source} '
                           f'{counts.get(name, 0)}')
    if total != sum(counts.values()):
        raise BagError(f'{folder} is inconsistent: metadata.yaml says {total} messages in '
                       f'total (message_count), {source} {sum(counts.values())}')


def chunk_at(summary: Summary, position: int) -> str:
    """Name the chunk that ends at or after byte ``position`` (the one being read)."""
    indexes = sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset)
    for number, index in enumerate(indexes):
        if position <= index.chunk_start_offset + index.chunk_length:
            return (f' in chunk {number + 1} of {len(indexes)} (byte {index.chunk_start_offset},'
                    f' log times {index.message_start_time}..{index.message_end_time} ns)')
    return ''

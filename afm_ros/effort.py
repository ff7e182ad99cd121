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
Control effort metrics that measure amplitude, split by regime (issue 13, item 2).

The sign-change count of du (``chattering_per_ms`` of :mod:`afm_ros.metrics`) ignores
amplitude and rises with the sampling rate while the command gets smoother; these measure
how much the command moves:

- total variation of u per unit time, sum |u_k - u_k-1| / duration [N/ms];
- RMS of du, sqrt(mean (u_k - u_k-1)^2) [N].

Both per regime: the command u_k is held over [t_k, t_k+1), and du_k = u_k - u_k-1 belongs
to period k; periods with t_k < ``contact_time`` are the approach, the others the contact
(all periods are the approach when there is no contact: ``contact_time`` nan). The
duration of a regime is its number of periods times the control period. Pure numpy.
"""

from __future__ import annotations

import math
from typing import Iterable, Iterator, TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:  # annotations only (config imports the controllers)
    from afm_ros.config import WorkcellConfig
    from afm_ros.runrecord import RunRecord

#: Periods read at a time by :func:`record_effort` (bounded memory on spooled runs).
CHUNK = 16384

#: Keys of :func:`effort_metrics`, with their units.
EFFORT_METRICS = {
    'u_tv_per_ms': 'N/ms', 'du_rms': 'N',
    'u_tv_per_ms_approach': 'N/ms', 'du_rms_approach': 'N',
    'u_tv_per_ms_contact': 'N/ms', 'du_rms_contact': 'N',
}


def total_variation_per_ms(du: np.ndarray, period: float) -> float:
    """Return sum |du| / (len(du) period) in N/ms (0 for no periods)."""
    du = np.asarray(du, dtype=float)
    return float(np.sum(np.abs(du)) / (len(du) * period * 1e3)) if len(du) else 0.0


def command_steps(force: np.ndarray, previous: float | None = None) -> np.ndarray:
    """
    Return du_k = u_k - u_k-1 (n,) of commands u (n,).

    ``previous``: u_-1, the last command of the chunk before; None for the first chunk of
    a run, whose first du is 0 (u_-1 = u_0).
    """
    force = np.asarray(force, dtype=float)
    first = force[:1] if previous is None else np.array([previous])
    return np.diff(force, prepend=first)


def effort_from_chunks(chunks: Iterable[tuple[np.ndarray, np.ndarray]], period: float,
                       contact_time: float = math.nan) -> dict[str, float]:
    """
    Return :data:`EFFORT_METRICS` of a run read as consecutive chunks (bounded memory).

    Parameters
    ----------
    chunks : iterable of (t, force)
        Consecutive pieces of the run in order: tick times t_k [s] (m,) and commands u_k
        [N] (m,), held over [t_k, t_k + period).
    period : float
        Control period [s].
    contact_time : float
        First contact [s] (``summary_metrics``' ``contact_time``); nan: no contact.

    """
    # Per part: [number of du, sum |du|, sum du^2] (the count is exact as a float).
    sums: dict[str, list[float]] = {name: [0, 0.0, 0.0] for name in ('approach', 'contact')}
    previous = None
    for t, force in chunks:
        t = np.asarray(t, dtype=float)
        if len(t) != len(force):
            raise ValueError(f'{len(t)} tick times for {len(force)} commands')
        if not len(t):
            continue
        du = command_steps(force, previous)
        previous = float(force[-1])
        contact = (t >= contact_time) if not math.isnan(contact_time) else \
            np.zeros(len(t), bool)
        for name, mask in (('approach', ~contact), ('contact', contact)):
            part = du[mask]
            acc = sums[name]
            acc[0] += len(part)
            acc[1] += float(np.sum(np.abs(part)))
            acc[2] += float(np.sum(part ** 2))

    def figures(n: float, total: float, squares: float) -> tuple[float, float]:
        if not n:
            return 0.0, 0.0
        return total / (n * period * 1e3), math.sqrt(squares / n)

    out = {}
    both = [sum(sums[k][i] for k in sums) for i in range(3)]
    out['u_tv_per_ms'], out['du_rms'] = figures(*both)
    for name, acc in sums.items():
        out[f'u_tv_per_ms_{name}'], out[f'du_rms_{name}'] = figures(*acc)
    return out


def effort_metrics(t: np.ndarray, force: np.ndarray, period: float,
                   contact_time: float = math.nan) -> dict[str, float]:
    """
    Return :data:`EFFORT_METRICS` of one run held in memory (see :func:`effort_from_chunks`).

    ``t`` (n,) tick times [s], ``force`` (n,) commands [N], ``period`` [s],
    ``contact_time`` [s] (nan: no contact).
    """
    return effort_from_chunks([(t, np.asarray(force, dtype=float))], period, contact_time)


def record_effort(record: RunRecord, config: WorkcellConfig, contact_time: float = math.nan,
                  chunk: int = CHUNK) -> dict[str, float]:
    """Return the effort of a :class:`RunRecord`, read ``chunk`` periods at a time."""
    n = len(record.t) - 1    # the record holds a tick more than it has periods

    def chunks() -> Iterator[tuple[np.ndarray, np.ndarray]]:
        for a in range(0, n, chunk):
            z = min(a + chunk, n)
            yield np.asarray(record.t.read(a, z)), np.asarray(record.force.read(a, z))
    return effort_from_chunks(chunks(), config.scenario.control_period, contact_time)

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

import numpy as np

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


def du_rms(du: np.ndarray) -> float:
    """Return sqrt(mean du^2) [N] (0 for no periods)."""
    du = np.asarray(du, dtype=float)
    return float(np.sqrt(np.mean(du ** 2))) if len(du) else 0.0


def command_steps(force: np.ndarray) -> np.ndarray:
    """Return du_k = u_k - u_k-1 (n,) of commands u (n,), u_-1 = u_0 (the first is 0)."""
    force = np.asarray(force, dtype=float)
    return np.diff(force, prepend=force[:1])


def effort_metrics(t: np.ndarray, force: np.ndarray, period: float,
                   contact_time: float = math.nan) -> dict[str, float]:
    """
    Return :data:`EFFORT_METRICS` of one run.

    Parameters
    ----------
    t : ndarray, shape (n,)
        Tick times t_k [s] of the commands.
    force : ndarray, shape (n,)
        Commands u_k [N], held over [t_k, t_k + period).
    period : float
        Control period [s].
    contact_time : float
        First contact [s] (``summary_metrics``' ``contact_time``); nan: no contact.

    """
    t = np.asarray(t, dtype=float)
    du = command_steps(force)
    if len(t) != len(du):
        raise ValueError(f'{len(t)} tick times for {len(du)} commands')
    contact = t >= contact_time if not math.isnan(contact_time) else np.zeros(len(t), bool)
    out = {'u_tv_per_ms': total_variation_per_ms(du, period), 'du_rms': du_rms(du)}
    for name, mask in (('approach', ~contact), ('contact', contact)):
        out[f'u_tv_per_ms_{name}'] = total_variation_per_ms(du[mask], period)
        out[f'du_rms_{name}'] = du_rms(du[mask])
    return out


def record_effort(record, config, contact_time: float = math.nan) -> dict[str, float]:
    """Return :func:`effort_metrics` of a :class:`RunRecord` (commands of every period)."""
    n = len(record.t) - 1    # the record holds a tick more than it has periods
    return effort_metrics(np.asarray(record.t.read(0, n)), np.asarray(record.force.read(0, n)),
                          config.scenario.control_period, contact_time)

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
Controller speed: the per-tick and per-redesign cost of every controller, against the old way.

The observations of one default embedded run (SMC, 60 ticks, 6 redesigns) are recorded,
then replayed into fresh controllers of every registered kind, ``--repeats`` times; each
``Controller.update`` is timed on its own and counted as a redesign tick when the
controller's ``relinearizations`` counter moved. Interleaved with each replay, on the same
observations, the old approach is measured, kept here as a reference implementation:

- **old redesign**: the linearization by central differences (14 right-hand sides from
  Python), the regular form by numpy (fancy indexing, a matrix inverse), the eigenvalues
  for the Nyquist rule, the PBH test by numpy SVDs, ``scipy.linalg.solve_continuous_are``,
  its residual, P > 0 and closed-loop eigenvalue checks (the package's checked path,
  ``lq_gain(fast=False)``, is that code unchanged);
- **old SMC tick**: the base-class check on a new array (``np.append``/``np.isfinite``),
  ``linearize.reference``, ``Surface.value`` by list indexing (twice: the reaching check),
  drift and input vector, the diagnostics rebuilt by ``dict.update``.

The old redesign here is its numerics only (not the Python that built the surface and its
diagnostics), so its ratio understates the gain. Its K_LQ is compared with the new one at
every redesign (printed: the largest relative difference; the linearizations differ by the
Jacobian's truncation error). Deterministic figures are printed too: right-hand sides per
linearization and the Newton-Kleinman steps of each redesign of the SMC and the LQR.
Times are medians over repeats and ticks (the spread: the 10-90 % range, and the minimum,
the best estimate of the uncontended cost); the machine is shared, so the ratios, measured
in the same run, are what to read.

BLAS runs single-threaded here (``OPENBLAS_NUM_THREADS`` etc. default to 1 unless set):
these matrices are 3x3 to 7x7, and on the shared 2-core machine threaded BLAS made the old
path's median 10x its minimum (9.6 ms vs 0.8 ms per redesign, measured) without changing
the new one.

Usage::

    .venv/bin/python benchmarks/controller_speed.py [--repeats 20]
"""
import argparse
import copy
import math
import os
import sys
import time

import numpy as np

from afm_ros.config import load_config
from afm_ros.control import care
from afm_ros.control import linearize as lz
from afm_ros.control.base import ControllerError, Observation
from afm_ros.control.registry import available
from afm_ros.embedded import run_embedded
from afm_ros.model import dynamics
from afm_ros.model.plant import STATE_SCALE


def record_observations(config) -> tuple[list[Observation], list[float]]:
    """Return the observations and commands of a default SMC run."""
    ctrl = config.create_controller('smc')
    rec = run_embedded(config, ctrl)
    obs = [Observation(t=rec.t[k], state=np.asarray(rec.state[k]),
                       stage_position=rec.stage_position[k],
                       stage_velocity=0.0 if k == 0 else rec.stage_velocity[k - 1],
                       set_height=rec.set_height[k]) for k in range(len(rec.force) - 1)]
    return obs, list(rec.force[:-1])


# -- the old approach (reference implementation) ------------------------------------------
def old_linearize(packed, t, x0, u0, yc) -> lz.Linearization:
    """Central differences, steps 1e-4 STATE_SCALE: 14 rhs calls plus 2 for B."""
    f_zero, b = lz.drift_and_input(packed, x0, yc)
    a = np.empty((dynamics.N_STATES, dynamics.N_STATES))
    for j in range(dynamics.N_STATES):
        step = 1e-4 * STATE_SCALE[j]
        xp, xm = x0.copy(), x0.copy()
        xp[j] += step
        xm[j] -= step
        a[:, j] = (dynamics.rhs(0.0, xp, packed, u0, 0.0, yc, 0.0)
                   - dynamics.rhs(0.0, xm, packed, u0, 0.0, yc, 0.0)) / (2 * step)
    return lz.Linearization(t=t, x0=x0.copy(), u0=u0, stage_position=yc,
                            f0=f_zero + b * u0, a=a, b=b)


def old_design_model(lin, model, derived) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Return (T, A~, B~) of the reduced design by numpy, as the package did."""
    kept = list(lz.KEPT['reduced'])
    t0 = np.eye(4)
    t0[1, 0] = derived.tip_lever * math.sin(lin.x0[dynamics.THETA])
    b_t0 = t0 @ lin.b[kept]
    t1 = np.eye(4)
    t1[:-1, -1] = -b_t0[:-1] / b_t0[-1]
    transform = t1 @ t0
    a = transform @ lin.a[np.ix_(kept, kept)] @ np.linalg.inv(transform)
    b = transform @ lin.b[kept]
    sigma_all, omega = lz.scales(model, derived)
    sigma = sigma_all[kept]
    b[:-1] = 0.0
    return transform, a * sigma[None, :] / sigma[:, None] / omega, b / sigma / omega


def old_redesign(ctrl, obs: Observation, u0: float) -> np.ndarray:
    """Redesign the old way (SMC or LQR) at ``obs``; return the scaled gain."""
    lin = old_linearize(ctrl.packed, obs.t, obs.state, u0, obs.stage_position)
    _, a, b = old_design_model(lin, ctrl.model, ctrl.derived)
    if ctrl.name == 'smc':
        a11, a12 = a[:-1, :-1], a[:-1, -1:]
        np.abs(np.linalg.eigvals(a11))                    # the Nyquist rule
        k, _, problems = lz.lq_gain(a11, a12, np.diag(ctrl.gains.q1),
                                    np.array([[ctrl.gains.r1]]), lz.COORDINATES['reduced'][:-1],
                                    fast=False)
    else:
        k, _, problems = lz.lq_gain(a, b[:, None] * ctrl.force_scale, np.diag(ctrl.gains.q),
                                    np.array([[ctrl.gains.r]]), lz.COORDINATES['reduced'],
                                    fast=False)
    assert not problems, problems
    return np.asarray(k).ravel()


def old_smc_tick(ctrl, obs: Observation, prev_state: np.ndarray | None) -> float:
    """Run the old per-tick Python of Controller.update + OptimalSmcController._compute."""
    values = np.append(obs.state, [obs.t, obs.stage_position, obs.stage_velocity,
                                   obs.set_height])
    if obs.state.shape != (dynamics.N_STATES,) or not np.all(np.isfinite(values)):
        raise ControllerError('bad observation')
    g, sf, x = ctrl.gains, ctrl.surface, obs.state
    kept = list(sf.design.kept)
    ref = lz.reference(sf.lin, sf.design.kind, ctrl.derived, ctrl.model.geometry.set_height,
                       obs.set_height)
    s = float(sf.gradient[kept] @ (x[kept] - ref))
    f_zero, b_vec = lz.drift_and_input(ctrl.packed, x, obs.stage_position)
    b_s = float(sf.gradient @ b_vec)
    u_eq = -float(sf.gradient @ f_zero) / b_s
    sat = max(-1.0, min(1.0, s / g.boundary_layer))
    switching = -g.switching_gain * sat * math.copysign(1.0, b_s)
    if prev_state is not None:
        float(sf.gradient[kept] @ (prev_state[kept] - ref))
    x.copy()
    diag = {}
    diag.update(s=s, u_eq=u_eq, switching=switching, b_s=b_s, reaching_violations=0.0,
                reached=1.0, relinearizations=1.0, design_fallbacks=0.0)
    diag.update(ctrl._k_diagnostics)
    u = u_eq + switching
    diag['u'] = u
    return u


# -- measurement ----------------------------------------------------------------------------
def replay(config, name: str, obs: list[Observation]):
    """Return (controller, per-tick seconds, redesign flags) of one replay into a new one."""
    ctrl = config.create_controller(name)
    times, redesigned = [], []
    for o in obs:
        before = getattr(ctrl, 'relinearizations', 0)
        start = time.perf_counter()
        ctrl.update(o)
        times.append(time.perf_counter() - start)
        redesigned.append(getattr(ctrl, 'relinearizations', 0) != before)
    return ctrl, np.array(times), np.array(redesigned)


def spread(samples) -> str:
    """Median, 10-90 % range and minimum, in us."""
    us = np.asarray(samples) * 1e6
    q10, q50, q90 = np.percentile(us, [10, 50, 90])
    return f'{q50:8.1f} us ({q10:.1f}-{q90:.1f}, min {us.min():.1f})'


def main() -> None:
    """Measure and print the table (see the module docstring)."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    ap.add_argument('--repeats', type=int, default=20)
    args = ap.parse_args()
    threads = ('OPENBLAS_NUM_THREADS', 'OMP_NUM_THREADS', 'MKL_NUM_THREADS')
    if not any(v in os.environ for v in threads):   # BLAS reads them when it loads: re-run
        os.environ.update(dict.fromkeys(threads, '1'))
        os.execv(sys.executable, [sys.executable, *sys.argv])
    config = load_config()
    obs, forces = record_observations(config)
    steps = {'smc': [], 'lqr': []}
    solve, fused = care.solve, lz._reduced_design

    def counting(*a, **kw):   # the general path's CARE
        result = solve(*a, **kw)
        steps['smc' if a[0].shape[0] == 3 else 'lqr'].append(result.steps)
        return result

    def counting_fused(*a):   # the reduced design's one-kernel path
        result = fused(*a)
        if result[-2] == care.OK:   # else the general path solves it again, counted there
            steps['smc'].append(result[-1])
        return result
    care.solve, lz._reduced_design = counting, counting_fused
    for name in steps:
        replay(config, name, obs)
    care.solve, lz._reduced_design = solve, fused
    names = available()
    for name in names:                    # warm-up: compile / load every kernel
        replay(config, name, obs)
    tick, design = {n: [] for n in names}, {n: [] for n in names}
    old_tick, old_design = [], {'smc': [], 'lqr': []}
    k_diff = {'smc': 0.0, 'lqr': 0.0}
    for _ in range(args.repeats):
        for name in names:
            ctrl, times, flags = replay(config, name, obs)
            tick[name] += list(times[~flags])
            design[name] += list(times[flags])
            if name not in old_design:
                continue
            # The old redesign at the same ticks, on the same observations and u0.
            u_prev = [0.0] + forces[:-1]
            for k in np.flatnonzero(flags):
                start = time.perf_counter()
                k_old = old_redesign(ctrl, obs[k], u_prev[k])
                old_design[name].append(time.perf_counter() - start)
            k_new = (ctrl.surface.k_scaled if name == 'smc'
                     else ctrl.k * ctrl.dm.sigma / ctrl.force_scale)
            k_diff[name] = max(k_diff[name], float(np.max(np.abs(k_old - k_new))
                                                   / np.max(np.abs(k_new))))
            if name == 'smc':   # the old per-tick Python on the last surface's ticks
                fresh = copy.deepcopy(ctrl)
                prev = None
                for k in range(len(obs) - 9, len(obs)):
                    start = time.perf_counter()
                    old_smc_tick(fresh, obs[k], prev)
                    old_tick.append(time.perf_counter() - start)
                    prev = obs[k].state
    print(f'{len(obs)} observations of a default SMC run, {args.repeats} replays; '
          'median (10-90 %) of each call')
    print(f'{"controller":16s}{"per tick (no redesign)":>40s}{"per redesign":>40s}')
    for name in names:
        row = f'{name:16s}{spread(tick[name]):>40s}'
        row += f'{spread(design[name]):>40s}' if design[name] else f'{"-":>40s}'
        print(row)
    print('old approach (same observations, same run):')
    print(f'{"smc (old tick)":16s}{spread(old_tick):>40s}{spread(old_design["smc"]):>40s}')
    print(f'{"lqr (old)":16s}{"":>40s}{spread(old_design["lqr"]):>40s}')
    med = {k: float(np.median(v)) for k, v in
           (('tick', tick['smc']), ('old_tick', old_tick), ('smc', design['smc']),
            ('old_smc', old_design['smc']), ('lqr', design['lqr']),
            ('old_lqr', old_design['lqr']))}
    low = {k: float(np.min(v)) for k, v in
           (('tick', tick['smc']), ('old_tick', old_tick), ('smc', design['smc']),
            ('old_smc', old_design['smc']), ('lqr', design['lqr']),
            ('old_lqr', old_design['lqr']))}
    for label, m in (('medians', med), ('minima', low)):
        print(f'ratios old/new ({label}): SMC tick {m["old_tick"] / m["tick"]:.1f}x, '
              f'SMC redesign {m["old_smc"] / m["smc"]:.1f}x, '
              f'LQR redesign {m["old_lqr"] / m["lqr"]:.1f}x')
    print(f'K (scaled) old vs new, largest relative difference: SMC {k_diff["smc"]:.1e}, '
          f'LQR {k_diff["lqr"]:.1e}')
    print('right-hand sides per linearization: old 16 (14 central differences + 2 for B), '
          'new 2 (f(x, 0), f(x, 1)) + one call of the model Jacobian entry point')
    for name, counts in steps.items():
        print(f'Newton-Kleinman steps per {name} redesign (first: cold, Bass start): {counts}')


if __name__ == '__main__':
    main()

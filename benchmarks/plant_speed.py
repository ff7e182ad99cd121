"""
Plant speed: the compiled Radau IIA plant against scipy LSODA restarted every period.

Runs the default scenario (20 us approach, 40 us push, 1 us control period) with the PID
height hold, records the commands u_k and stage velocities V_k, and integrates the same
equations with the same commands three ways:

- the plant (``Plant.advance``, compiled Radau IIA, the configured tolerances);
- baseline (a): ``solve_ivp(method='LSODA')`` restarted at every period boundary, calling
  the pure-Python right-hand side (a subprocess with ``NUMBA_DISABLE_JIT=1``, so every
  model function is plain Python): the straightforward implementation;
- baseline (b): the same, calling the compiled right-hand side.

Replaying u_k and V_k isolates the integrator (the controller is not in the loop). Numba's
compile time is measured separately, in subprocesses with an empty and a filled cache
directory, and excluded from the timings (every timed run is preceded by a warm-up).

Usage::

    .venv/bin/python benchmarks/plant_speed.py [--repeats 3] [--rtol 1e-9]
        [--atol-factor 1e-2] [--config config/default.yaml]
"""
import argparse
import json
import os
from pathlib import Path
import subprocess
import sys
import tempfile
import time

import numpy as np

REPO = Path(__file__).resolve().parent.parent
if (REPO / 'afm_ros').is_dir() and str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from afm_ros.config import load_config  # noqa: E402  (needs the path above)
from afm_ros.control.registry import create  # noqa: E402
from afm_ros.embedded import run_embedded  # noqa: E402
from afm_ros.model import dynamics  # noqa: E402
from afm_ros.model.plant import Plant  # noqa: E402


def replay_plant(config, forces, velocities, period):
    """Integrate with the plant; return (wall [s], final state, rhs evaluations)."""
    plant = Plant(config.plant)
    n_rhs = 0
    start = time.perf_counter()
    for u, vel in zip(forces, velocities):
        n_rhs += plant.advance(period, u, vel).n_rhs
    return time.perf_counter() - start, plant.state.copy(), n_rhs


def replay_lsoda(config, forces, velocities, period, rtol, atol):
    """LSODA restarted every period on ``dynamics.rhs``; (wall, final state, n_rhs)."""
    from scipy.integrate import solve_ivp
    plant = Plant(config.plant)  # for the packed parameters only
    x, t, yc, n_rhs = np.zeros(dynamics.N_STATES), 0.0, 0.0, 0
    start = time.perf_counter()
    for u, vel in zip(forces, velocities):
        sol = solve_ivp(dynamics.rhs, (t, t + period), x, method='LSODA', rtol=rtol,
                        atol=atol, args=(plant.packed, float(u), float(vel), yc, t))
        if not sol.success:
            raise RuntimeError(f'LSODA failed at t={t!r} s: {sol.message}')
        n_rhs += sol.nfev
        x, t, yc = sol.y[:, -1], t + period, yc + vel * period
    return time.perf_counter() - start, x, n_rhs


def _worker(argv):
    """Subprocess entry: ``--worker compile`` or ``--worker lsoda INPUTS.npz``."""
    if argv[0] == 'compile':
        start = time.perf_counter()
        plant = Plant(load_config(argv[1] if len(argv) > 1 else None).plant)
        plant.advance(1e-6, 0.0, 5e-5)
        first = time.perf_counter() - start
        print(json.dumps({'first_call': first}))
        return
    data = np.load(argv[1])
    config = load_config(str(data['config']))
    wall, x, n_rhs = replay_lsoda(config, data['forces'], data['velocities'],
                                  float(data['period']), float(data['rtol']), data['atol'])
    print(json.dumps({'wall': wall, 'state': x.tolist(), 'n_rhs': int(n_rhs),
                      'jit_disabled': os.environ.get('NUMBA_DISABLE_JIT') == '1',
                      'rhs_type': type(dynamics.rhs).__name__}))


def _subprocess(args, env_extra):
    env = dict(os.environ, **env_extra)
    out = subprocess.run([sys.executable, str(Path(__file__).resolve()), '--worker', *args],
                         env=env, capture_output=True, text=True, check=False)
    if out.returncode != 0:
        raise RuntimeError(f'benchmark worker failed:\n{out.stderr}')
    return json.loads(out.stdout.strip().splitlines()[-1])


def compile_times(config_path):
    """First-call times in fresh processes: empty numba cache, then the filled one."""
    with tempfile.TemporaryDirectory() as cache:
        cold = _subprocess(['compile', config_path], {'NUMBA_CACHE_DIR': cache})
        warm = _subprocess(['compile', config_path], {'NUMBA_CACHE_DIR': cache})
    return cold['first_call'], warm['first_call']


def main(argv=None):
    """Run the benchmark and print the table."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--config', default=str(REPO / 'config' / 'default.yaml'))
    parser.add_argument('--repeats', type=int, default=3, help='timed runs (best is shown)')
    parser.add_argument('--rtol', type=float, default=1e-9, help='baseline rtol')
    parser.add_argument('--atol-factor', type=float, default=1e-2,
                        help="baseline atol = this times the plant's atol (per state)")
    args = parser.parse_args(argv)

    config = load_config(args.config)
    sc = config.scenario
    period = sc.control_period
    print('numba first call (compile, empty cache) ...', end='', flush=True)
    cold, cached = compile_times(args.config)
    print(f' {cold:.2f} s; from the filled cache: {cached:.2f} s (excluded below)')

    # Closed loop once, in-process (warm-up: loads the compiled functions), to get u_k, V_k.
    pid = create(config.controller, config.raw['plant'], period, name='pid')
    rec = run_embedded(config, controller=pid)
    forces = np.asarray(rec.force[:-1], dtype=float)
    velocities = np.asarray(rec.stage_velocity[:-1], dtype=float)
    sim_us = len(forces) * period * 1e6
    closed_loop = []
    for _ in range(args.repeats):
        pid = create(config.controller, config.raw['plant'], period, name='pid')
        closed_loop.append(run_embedded(config, controller=pid).wall_time)

    plant_atol = Plant(config.plant).atol
    # The baselines at the requested (tight) tolerances, and at the plant's own.
    tolerances = [(f'rtol {args.rtol:g}', args.rtol, plant_atol * args.atol_factor),
                  ("plant's tol.", config.plant.integrator.rtol, plant_atol)]
    replay_lsoda(config, forces[:1], velocities[:1], period, args.rtol, plant_atol)
    # Timed rounds interleave the plant and the in-process baselines, so that load from
    # other processes on a shared machine hits them alike; the best of each is shown.
    plant_runs, compiled = [], {label: [] for label, _, _ in tolerances}
    for _ in range(args.repeats):
        plant_runs.append(replay_plant(config, forces, velocities, period))
        for label, rtol, atol in tolerances:
            compiled[label].append(replay_lsoda(config, forces, velocities, period, rtol,
                                                atol))
    plant_wall = min(r[0] for r in plant_runs)
    plant_state, plant_rhs = plant_runs[0][1], plant_runs[0][2]
    if not np.array_equal(plant_state, rec.state[-1]):
        raise RuntimeError('replaying the commands did not reproduce the closed-loop run')
    rows = [('plant: compiled Radau IIA', plant_wall, plant_rhs, plant_state)]
    for label, rtol, atol in tolerances:
        with tempfile.TemporaryDirectory() as tmp:
            inputs = Path(tmp) / 'inputs.npz'
            np.savez(inputs, forces=forces, velocities=velocities, period=period,
                     rtol=rtol, atol=atol, config=args.config)
            python = _subprocess(['lsoda', str(inputs)], {'NUMBA_DISABLE_JIT': '1'})
        if not python['jit_disabled'] or python['rhs_type'] != 'function':
            raise RuntimeError('baseline (a) did not run the pure-Python right-hand side')
        rows.append((f'(a) LSODA, Python rhs, {label}', python['wall'], python['n_rhs'],
                     np.asarray(python['state'])))
        runs = compiled[label]
        rows.append((f'(b) LSODA, njit rhs, {label}', min(r[0] for r in runs), runs[0][2],
                     runs[0][1]))

    yp0 = plant_state[dynamics.YP]
    segments = ' + '.join(f'{d * 1e6:g} us {n}'
                          for n, d in zip(sc.segment_names, sc.segment_durations))
    print()
    print(f'Default scenario: {len(forces)} periods of {period * 1e6:g} us ({segments}), '
          'PID height hold, commands replayed.')
    print(f'Plant: rtol {config.plant.integrator.rtol:g}, atol {plant_atol[dynamics.YP]:g} m '
          'on lengths (other states: the same fraction of their scale).')
    print(f"Baselines: rtol {args.rtol:g} with {args.atol_factor:g} x the plant's atol "
          f"({tolerances[0][2][dynamics.YP]:g} m on lengths), and the plant's own "
          f'tolerances. Best of {args.repeats} timed runs ((a): one run each).')
    print()
    header = (f'{"integrator":<36} {"wall [s]":>8} {"ms/sim us":>9} {"rhs evals":>9} '
              f'{"final y_p [nm]":>14} {"- plant [pm]":>12} {"time/plant":>10}')
    print(header)
    print('-' * len(header))
    for name, wall, n_rhs, state in rows:
        yp = state[dynamics.YP]
        print(f'{name:<36} {wall:8.3f} {wall / sim_us * 1e3:9.2f} {n_rhs:9d} '
              f'{yp * 1e9:14.9f} {(yp - yp0) * 1e12:12.6f} {wall / plant_wall:9.1f}x')
    print()
    print(f'Closed loop (run_embedded with the PID, plant + controller): '
          f'{min(closed_loop):.3f} s = {min(closed_loop) / sim_us * 1e3:.2f} ms per '
          'simulated us.')
    worst = max(abs(r[3][dynamics.YP] - yp0) for r in rows[1:])
    print(f'Largest final-displacement difference: {worst * 1e12:.2e} pm '
          f'(target: within 1 pm) -> {"ok" if worst <= 1e-12 else "NOT MET"}')
    return 0


if __name__ == '__main__':
    if len(sys.argv) > 1 and sys.argv[1] == '--worker':
        _worker(sys.argv[2:])
    else:
        sys.exit(main())

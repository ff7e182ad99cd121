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
Plant speed: the compiled plant against the straightforward scipy script, and its cost model.

Three measurements, each against a baseline run in the same invocation:

1. **Default scenario** (20 us approach + 40 us push at 50 um/s, 1 us period): the PID
   height hold is run closed loop once to record the commands u_k and stage velocities
   V_k; the same commands are then replayed into
   - the plant (``Plant.advance``: the compiled Radau IIA at the configured tolerances);
   - baseline (a), what a user would write: ``solve_ivp(method='LSODA')`` restarted at
     every period boundary on the numpy right-hand side (a subprocess with
     ``NUMBA_DISABLE_JIT=1``, so ``dynamics.rhs`` and everything under it is plain
     Python/numpy), at the plant's tolerances and at a tight reference tolerance;
   - baseline (b): the same LSODA calling the compiled right-hand side.
   The final particle displacements must agree within 1 pm (printed). The plant and
   baseline (a) at the plant's tolerances run in alternation (plant, (a), plant, ...), and
   the ratio of each back-to-back pair is printed (median [range] over the rounds): on a
   shared machine the best times of separate batches can come from different loads.
2. **Slow-push slice** (1 um/s): the PID pushes at 1 um/s until ``--slice-start`` (past
   the snap-in), then ``--slice-periods`` periods of commands are recorded and replayed
   from that state into the plant and baseline (a), in alternation as above: quiet
   periods and slips at the ratio a realistic push has.
3. **Cost model**: the plant's wall time of every period of both replays, split by the
   number of slips in the period (counted at integrator resolution with
   :func:`afm_ros.report.stickslip.detect_slips`); a least-squares fit
   ``time = a + b * slips`` gives the cost per quiet period (a) and per slip (b).

Numba compile time is measured in fresh subprocesses (empty, then filled cache) and is
excluded from the timings (every timed run follows a warm-up). ``--end-to-end`` adds the
embedded closed-loop run of a shipped scenario (default ``push_100nm_1um_s``) with its
wall time and peak memory, next to a run of a tenth of its push, so that memory flatness
shows (each in a fresh subprocess; peak RSS from ``getrusage``).

``--against REV`` measures the plant of the git revision REV against this tree's, and
nothing else: both replay the same recorded commands (the default scenario and the slice,
recorded with this tree), in one process (REV's ``afm_ros`` is exported and imported under
another name, with REV's own default config), runs interleaved (REV, this tree, REV, ...)
``--repeats`` times after a warm-up. Per period the thread time of ``Plant.advance``; the
cost model is fitted per run, and the median and range over the runs are printed, with
the step counts and the final displacement of each.

Usage::

    .venv/bin/python benchmarks/plant_speed.py [--repeats 3] [--slice-periods 2000]
        [--end-to-end] [--scenario push_100nm_1um_s] [--against REV]
"""
import argparse
import json
import os
from pathlib import Path
import resource
import subprocess
import sys
import tempfile
import time

import numpy as np

REPO = Path(__file__).resolve().parent.parent
if (REPO / 'afm_ros').is_dir() and str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from afm_ros.config import from_parameters, read_parameters_file  # noqa: E402
from afm_ros.embedded import observation, run_embedded  # noqa: E402
from afm_ros.model import dynamics  # noqa: E402
from afm_ros.model.plant import Plant  # noqa: E402
from afm_ros.report.stickslip import detect_slips  # noqa: E402

#: A period counts the slips that start in it; threshold 20 x the stage speed (as the report).
SLIP_THRESHOLD_FACTOR = 20.0


def _config(path, velocity=None, durations=None):
    raw = read_parameters_file(path)
    sc = raw['scenario']
    if velocity is not None:
        sc['segment_velocities'] = [float(velocity)] * len(sc['segment_velocities'])
    if durations is not None:
        sc['segment_durations'] = [float(d) for d in durations]
    return from_parameters(raw)


def _plant_at(config, start):
    """Return a plant at ``start`` = (t, state, stage position, stage velocity) or at rest."""
    plant = Plant(config.plant)
    if start is not None:
        plant.t, plant.state = float(start[0]), np.asarray(start[1], dtype=float).copy()
        plant.stage_position, plant.stage_velocity = float(start[2]), float(start[3])
    return plant


def replay_plant(config, forces, velocities, period, start=None):
    """Integrate with the plant; return (wall, final state, rhs evals, per-period walls, logs)."""
    plant = _plant_at(config, start)
    n_rhs = 0
    walls = np.empty(len(forces))
    logs = []
    begin = time.perf_counter()
    for k, (u, vel) in enumerate(zip(forces, velocities)):
        t0 = time.perf_counter()
        result = plant.advance(period, u, vel)
        walls[k] = time.perf_counter() - t0
        n_rhs += result.n_rhs
        logs.append((result.log_t, result.log_x[:, dynamics.YP]))
    return time.perf_counter() - begin, plant.state.copy(), n_rhs, walls, logs


def replay_lsoda(config, forces, velocities, period, rtol, atol, start=None):
    """LSODA restarted every period on ``dynamics.rhs``; (wall, final state, n_rhs)."""
    from scipy.integrate import solve_ivp
    plant = _plant_at(config, start)  # packed parameters and the start state
    x, t, yc, n_rhs = plant.state.copy(), plant.t, plant.stage_position, 0
    last = plant.stage_velocity
    begin = time.perf_counter()
    for u, vel in zip(forces, velocities):
        if last is not None and vel != last:
            x = dynamics.stage_velocity_step(x, plant.packed, vel - last)
        sol = solve_ivp(dynamics.rhs, (t, t + period), x, method='LSODA', rtol=rtol,
                        atol=atol, args=(plant.packed, float(u), float(vel), yc, t))
        if not sol.success:
            raise RuntimeError(f'LSODA failed at t={t!r} s: {sol.message}')
        n_rhs += sol.nfev
        x, t, yc, last = sol.y[:, -1], t + period, yc + vel * period, vel
    return time.perf_counter() - begin, x, n_rhs


def closed_loop_commands(config, n_ticks=None, start_after=None):
    """
    Run the PID closed loop; return (forces, velocities, start) of the replayed stretch.

    With ``start_after`` periods, the plant's state after them is the replay's start and
    the next ``n_ticks`` commands are returned.
    """
    period = config.scenario.control_period
    pid = config.create_controller('pid')
    plant = Plant(config.plant)
    skip = start_after or 0
    total = skip + (config.scenario.n_ticks - skip if n_ticks is None else n_ticks)
    forces, velocities, start, last = [], [], None, 0.0
    for k in range(total):
        t_k = config.scenario.tick_time_ns(k) * 1e-9
        velocity, height, _ = config.scenario.command(k)
        if k == skip:
            start = (plant.t, plant.state.copy(), plant.stage_position, plant.stage_velocity)
        u = pid.update(observation(t_k, plant, height, last))
        if k >= skip:
            forces.append(u)
            velocities.append(velocity)
        plant.advance(period, u, velocity)
        last = velocity
    return np.asarray(forces), np.asarray(velocities), start


def slips_per_period(logs, threshold):
    """Count the slips starting in each period, from the concatenated integrator logs."""
    t = np.concatenate([lt for lt, _ in logs])
    y = np.concatenate([ly for _, ly in logs])
    keep = np.append(t[1:] != t[:-1], True)
    slips = detect_slips(t[keep], y[keep], threshold)
    edges = np.array([lt[0] for lt, _ in logs] + [logs[-1][0][-1]])
    counts = np.zeros(len(logs), dtype=int)
    for s in slips:
        k = int(np.searchsorted(edges, s.start, side='right')) - 1
        counts[min(max(k, 0), len(logs) - 1)] += 1
    return counts


def cost_model(walls, slips):
    """Least squares wall = a + b * slips; returns (a, b, quiet median, n_quiet)."""
    design = np.column_stack([np.ones(len(walls)), slips])
    (a, b), *_ = np.linalg.lstsq(design, walls, rcond=None)
    quiet = walls[slips == 0]
    return a, b, (float(np.median(quiet)) if len(quiet) else float('nan')), len(quiet)


def _import_revision(rev, folder):
    """Export ``afm_ros`` at git revision ``rev`` into ``folder`` as another package."""
    import importlib
    tag = 'afm_ros_' + ''.join(c if c.isalnum() else '_' for c in rev)
    archive = subprocess.run(['git', '-C', str(REPO), 'archive', rev, 'afm_ros'],
                             capture_output=True, check=True).stdout
    subprocess.run(['tar', '-x', '-C', str(folder)], input=archive, check=True)
    (Path(folder) / 'afm_ros').rename(Path(folder) / tag)
    for path in (Path(folder) / tag).rglob('*.py'):
        path.write_text(path.read_text().replace('afm_ros', tag))
    config_text = subprocess.run(['git', '-C', str(REPO), 'show', f'{rev}:config/default.yaml'],
                                 capture_output=True, check=True, text=True).stdout
    config_path = Path(folder) / 'default.yaml'
    config_path.write_text(config_text)
    sys.path.insert(0, str(folder))
    return (importlib.import_module(f'{tag}.config'),
            importlib.import_module(f'{tag}.model.plant'), str(config_path))


def against(rev, config_path, inputs, repeats):
    """Replay ``inputs`` [(name, velocity, durations, forces, velocities, start)] interleaved."""
    with tempfile.TemporaryDirectory() as folder:
        old_cfg, old_plant, old_path = _import_revision(rev, folder)
        plants = ((rev, old_cfg.read_parameters_file, old_cfg.from_parameters,
                   old_plant.Plant, old_path),
                  ('this tree', read_parameters_file, from_parameters, Plant, config_path))
        for name, velocity, durations, forces, velocities, start in inputs:
            walls = {label: np.empty((repeats, len(forces))) for label, *_ in plants}
            info = {}
            for rep in range(repeats + 1):  # run 0 warms up (loads or compiles)
                for label, read, build, plant_class, path in plants:
                    raw = read(path)
                    sc = raw['scenario']
                    if velocity is not None:
                        sc['segment_velocities'] = [float(velocity)] * len(
                            sc['segment_velocities'])
                    if durations is not None:
                        sc['segment_durations'] = [float(d) for d in durations]
                    config = build(raw)
                    plant = plant_class(config.plant)
                    if start is not None:
                        plant.t, plant.state = float(start[0]), np.array(start[1], dtype=float)
                        plant.stage_position = float(start[2])
                        plant.stage_velocity = float(start[3])
                    period = config.scenario.control_period
                    logs, n = [], np.zeros(3, dtype=int)
                    for k, (u, vel) in enumerate(zip(forces, velocities)):
                        t0 = time.thread_time()
                        result = plant.advance(period, u, vel)
                        if rep:
                            walls[label][rep - 1, k] = time.thread_time() - t0
                        else:
                            logs.append((result.log_t, result.log_x[:, dynamics.YP]))
                            n += (result.n_steps, result.n_rejected, result.n_rhs)
                    if not rep:
                        counts = slips_per_period(logs, SLIP_THRESHOLD_FACTOR * float(
                            np.max(np.abs(velocities))))
                        info[label] = (counts, n, plant.n_jacobians, plant.n_factorizations,
                                       plant.state[dynamics.YP])
            print(f'{name}: {len(forces)} periods, {repeats} interleaved runs each '
                  '(thread time; per-run fit, median [range])')
            for label, *_ in plants:
                counts, n, n_jac, n_lu, y_p = info[label]
                fits = [cost_model(w, counts) for w in walls[label]]
                per_slip = np.array([f[1] for f in fits]) * 1e3
                quiet = np.array([f[2] for f in fits]) * 1e6
                print(f'  {label:<12} per slip {np.median(per_slip):.3f} ms '
                      f'[{per_slip.min():.3f}-{per_slip.max():.3f}], quiet period '
                      f'{np.median(quiet):.1f} us [{quiet.min():.1f}-{quiet.max():.1f}]; '
                      f'{int(counts.sum())} slips, steps {n[0]} + {n[1]} rejected, rhs {n[2]}, '
                      f'J {n_jac}, LU pairs {n_lu}, final y_p {y_p * 1e9:.6f} nm')


def _worker(argv):
    """Subprocess entry: ``compile CONFIG``, ``lsoda INPUTS.npz`` or ``e2e SCENARIO F``."""
    if argv[0] == 'compile':
        begin = time.perf_counter()
        plant = Plant(_config(argv[1]).plant)
        plant.advance(1e-6, 0.0, 5e-5)
        print(json.dumps({'first_call': time.perf_counter() - begin}))
        return
    if argv[0] == 'e2e':
        from afm_ros.config import load_config
        from afm_ros.metrics import summary_metrics
        config = load_config(scenario=argv[1])
        fraction = float(argv[2])
        if fraction != 1.0:
            raw = json.loads(json.dumps(config.raw))
            sc = raw['scenario']
            sc['segment_durations'][-1] = float(round(
                sc['segment_durations'][-1] * fraction / sc['control_period'])
                * sc['control_period'])
            config = from_parameters(raw)
        Plant(config.plant).advance(1e-9, 0.0, 0.0)  # load the compiled kernels
        rss0 = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
        with tempfile.TemporaryDirectory() as spool:
            begin = time.perf_counter()
            try:
                rec = run_embedded(config, spool_dir=spool)
            except TypeError:   # a record without a spool option: in memory
                rec = run_embedded(config)
            wall = time.perf_counter() - begin
            metrics = summary_metrics(rec, config)
        rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
        print(json.dumps({'wall': wall, 'ticks': config.scenario.n_ticks,
                          'rss_before_kib': rss0, 'rss_peak_kib': rss,
                          'travel': metrics['particle_travel'],
                          'ratio': metrics['mean_velocity_ratio'],
                          'success': metrics['success']}))
        return
    data = np.load(argv[1], allow_pickle=False)
    velocity = float(data['velocity'])
    config = _config(str(data['config']), velocity=None if np.isnan(velocity) else velocity)
    start = None
    if data['start_t'].size:
        start = (float(data['start_t']), data['start_x'], float(data['start_yc']),
                 float(data['start_v']))
    wall, x, n_rhs = replay_lsoda(config, data['forces'], data['velocities'],
                                  float(data['period']), float(data['rtol']), data['atol'],
                                  start)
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


def python_lsoda(config_path, velocity, forces, velocities, period, rtol, atol, start):
    """Baseline (a) in a subprocess with the JIT disabled; returns its JSON answer."""
    with tempfile.TemporaryDirectory() as tmp:
        inputs = Path(tmp) / 'inputs.npz'
        empty = np.empty(0)
        np.savez(inputs, forces=forces, velocities=velocities, period=period, rtol=rtol,
                 atol=atol, config=config_path,
                 velocity=np.nan if velocity is None else velocity,
                 start_t=np.asarray(start[0]) if start else empty,
                 start_x=np.asarray(start[1]) if start else empty,
                 start_yc=np.asarray(start[2]) if start else empty,
                 start_v=np.asarray(start[3]) if start else empty)
        out = _subprocess(['lsoda', str(inputs)], {'NUMBA_DISABLE_JIT': '1'})
    if not out['jit_disabled'] or out['rhs_type'] != 'function':
        raise RuntimeError('baseline (a) did not run the pure-Python right-hand side')
    return out


def compile_times(config_path):
    """First-call times in fresh processes: empty numba cache, then the filled one."""
    with tempfile.TemporaryDirectory() as cache:
        cold = _subprocess(['compile', config_path], {'NUMBA_CACHE_DIR': cache})
        warm = _subprocess(['compile', config_path], {'NUMBA_CACHE_DIR': cache})
    return cold['first_call'], warm['first_call']


def _table(title, rows, ref_state, plant_wall, sim_us, check=True):
    print(title)
    header = (f'{"integrator":<40} {"wall [s]":>8} {"ms/sim us":>9} {"rhs evals":>9} '
              f'{"- plant y_p [pm]":>16} {"time/plant":>10}')
    print(header)
    print('-' * len(header))
    y0 = ref_state[dynamics.YP]
    for name, wall, n_rhs, state in rows:
        print(f'{name:<40} {wall:8.3f} {wall / sim_us * 1e3:9.3f} {n_rhs:9d} '
              f'{(state[dynamics.YP] - y0) * 1e12:16.6f} {wall / plant_wall:9.1f}x')
    if check:
        _check(rows)


def _check(rows):
    """Print the largest final-displacement difference from the plant (target 1 pm)."""
    y0 = rows[0][3][dynamics.YP]
    worst = max(abs(r[3][dynamics.YP] - y0) for r in rows[1:])
    print(f'largest final-displacement difference {worst * 1e12:.3g} pm (target within '
          f'1 pm: {"ok" if worst <= 1e-12 else "NOT MET"})')
    print()


def _rounds(a_runs, runs):
    """Print baseline (a) / plant per round of the alternation: median [range] (target 25x)."""
    ratios = np.array([a['wall'] / r[0] for a, r in zip(a_runs, runs)])
    print(f"(a) at the plant's tolerances / plant, per round ({len(ratios)} rounds, each "
          f'pair run back to back): median {np.median(ratios):.1f}x '
          f'[{ratios.min():.1f}-{ratios.max():.1f}] (target >= 25x)')


def main(argv=None):
    """Run the benchmark and print the tables."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--config', default=str(REPO / 'config' / 'default.yaml'))
    parser.add_argument('--repeats', type=int, default=3, help='timed plant runs (best shown)')
    parser.add_argument('--rtol', type=float, default=1e-9, help='reference baseline rtol')
    parser.add_argument('--atol-factor', type=float, default=1e-2,
                        help="reference baseline atol = this times the plant's atol")
    parser.add_argument('--slice-rtol', type=float, default=1e-10,
                        help="slice reference rtol (atol: 1e-3 x the plant's); at 1e-9 the "
                        'reference itself ended one slip off the 1e-10 one')
    parser.add_argument('--slice-velocity', type=float, default=1e-6, help='m/s')
    parser.add_argument('--slice-start', type=int, default=2500,
                        help='periods pushed at the slice velocity before the slice')
    parser.add_argument('--slice-periods', type=int, default=2000)
    parser.add_argument('--skip-slice', action='store_true')
    parser.add_argument('--end-to-end', action='store_true',
                        help='also run a shipped scenario embedded (wall, peak memory)')
    parser.add_argument('--scenario', default='push_100nm_1um_s')
    parser.add_argument('--against', metavar='REV',
                        help="only compare the plant of git revision REV with this tree's")
    args = parser.parse_args(argv)

    config = _config(args.config)
    period = config.scenario.control_period
    if args.against:
        forces, velocities, _ = closed_loop_commands(config)
        inputs = [('default scenario', None, None, forces, velocities, None)]
        if not args.skip_slice:
            n_total = args.slice_start + args.slice_periods
            durations = [20e-6, n_total * period - 20e-6]
            sconf = _config(args.config, velocity=args.slice_velocity, durations=durations)
            f2, v2, start = closed_loop_commands(sconf, n_ticks=args.slice_periods,
                                                 start_after=args.slice_start)
            inputs.append((f'slow-push slice at {args.slice_velocity * 1e6:g} um/s',
                           args.slice_velocity, durations, f2, v2, start))
        against(args.against, args.config, inputs, args.repeats)
        return 0
    print('numba first call (compile, empty cache) ...', end='', flush=True)
    cold, cached = compile_times(args.config)
    print(f' {cold:.2f} s; from the filled cache: {cached:.2f} s (excluded below)')
    plant_atol = Plant(config.plant).atol
    plant_rtol = config.plant.integrator.rtol
    all_walls, all_slips = [], []

    # 1. The default scenario.
    forces, velocities, _ = closed_loop_commands(config)
    sim_us = len(forces) * period * 1e6
    # The plant and baseline (a) at the plant's tolerances in alternation, so that each
    # round's ratio is taken at one machine load (their best times may come from different
    # loads on a shared machine): the rounds' ratios are printed below the table.
    runs, a_runs = [], []
    for _ in range(args.repeats):
        runs.append(replay_plant(config, forces, velocities, period))
        a_runs.append(python_lsoda(args.config, None, forces, velocities, period, plant_rtol,
                                   plant_atol, None))
    best = min(runs, key=lambda r: r[0])
    threshold = SLIP_THRESHOLD_FACTOR * float(np.max(np.abs(velocities)))
    counts = slips_per_period(best[4], threshold)
    all_walls.append(best[3])
    all_slips.append(counts)
    rows = [('plant', best[0], best[2], best[1])]
    for label, rtol, atol in (("plant's tolerances", plant_rtol, plant_atol),
                              (f'rtol {args.rtol:g}', args.rtol, plant_atol * args.atol_factor)):
        if label == "plant's tolerances":  # the alternated runs
            a = min(a_runs, key=lambda r: r['wall'])
        else:
            a = min((python_lsoda(args.config, None, forces, velocities, period, rtol, atol,
                                  None) for _ in range(args.repeats)), key=lambda r: r['wall'])
        rows.append((f'(a) LSODA, numpy rhs, {label}', a['wall'], a['n_rhs'],
                     np.asarray(a['state'])))
        b = min((replay_lsoda(config, forces, velocities, period, rtol, atol)
                 for _ in range(args.repeats)), key=lambda r: r[0])
        rows.append((f'(b) LSODA, njit rhs, {label}', b[0], b[2], b[1]))
    _table(f'Default scenario: {len(forces)} periods, {int(counts.sum())} slips, PID '
           f'commands replayed; best of {args.repeats} runs each',
           rows, best[1], best[0], sim_us, check=False)
    _rounds(a_runs, runs)
    _check(rows)

    # 2. The slow-push slice.
    if not args.skip_slice:
        n_total = args.slice_start + args.slice_periods
        sconf = _config(args.config, velocity=args.slice_velocity,
                        durations=[20e-6, n_total * period - 20e-6])
        f2, v2, start = closed_loop_commands(sconf, n_ticks=args.slice_periods,
                                             start_after=args.slice_start)
        runs, a_runs = [], []
        for _ in range(args.repeats):  # in alternation, as on the default scenario
            runs.append(replay_plant(sconf, f2, v2, period, start))
            a_runs.append(python_lsoda(args.config, args.slice_velocity, f2, v2, period,
                                       plant_rtol, plant_atol, start))
        best2 = min(runs, key=lambda r: r[0])
        counts2 = slips_per_period(best2[4], SLIP_THRESHOLD_FACTOR * args.slice_velocity)
        all_walls.append(best2[3])
        all_slips.append(counts2)
        a = min(a_runs, key=lambda r: r['wall'])
        # Over thousands of periods a slip's timing is sensitive to the integration error
        # (a shifted slip moves the final y_p by ~33 pm), so accuracy is judged against a
        # tight reference: LSODA (compiled rhs) at --slice-rtol. Measured on a recorded
        # 2000-period slice: LSODA at rtol 1e-9 ended one slip (33 pm) from LSODA at 1e-10,
        # so 1e-9 is no reference there; the end point stays a chaotic measure (a slip
        # earlier or later), read it over several slices.
        ref = replay_lsoda(sconf, f2, v2, period, args.slice_rtol, plant_atol * 1e-3, start)
        rows = [('plant', best2[0], best2[2], best2[1]),
                ("(a) LSODA, numpy rhs, plant's tolerances", a['wall'], a['n_rhs'],
                 np.asarray(a['state'])),
                (f'(b) LSODA, njit rhs, rtol {args.slice_rtol:g} (reference)', ref[0], ref[2],
                 ref[1])]
        _table(f'Slow-push slice: {args.slice_periods} periods at '
               f'{args.slice_velocity * 1e6:g} um/s from t = {start[0] * 1e6:.0f} us, '
               f'{int(counts2.sum())} slips', rows, best2[1], best2[0],
               args.slice_periods * period * 1e6, check=False)
        _rounds(a_runs, runs)
        y_ref = ref[1][dynamics.YP]
        print(f'against the reference: plant {(best2[1][dynamics.YP] - y_ref) * 1e12:.3g} pm, '
              f"(a) at the plant's tolerances {(a['state'][dynamics.YP] - y_ref) * 1e12:.3g} pm")
        print()

    # 3. Cost model over every replayed period.
    walls, slips = np.concatenate(all_walls), np.concatenate(all_slips)
    a, b, quiet, n_quiet = cost_model(walls, slips)
    print(f'Cost model over {len(walls)} periods ({n_quiet} quiet, {int(slips.sum())} '
          f'slips): wall = a + b * slips, a = {a * 1e6:.1f} us per period, '
          f'b = {b * 1e3:.3f} ms per slip; median quiet period {quiet * 1e6:.1f} us '
          '(targets: <= 40 us per quiet period, <= 0.5 ms per slip)')

    # 4. End to end.
    if args.end_to_end:
        print()
        for fraction in (0.1, 1.0):
            out = _subprocess(['e2e', args.scenario, str(fraction)], {})
            print(f'{args.scenario} x {fraction:g} (embedded, closed loop, default '
                  f'controller): {out["ticks"]} periods, wall {out["wall"]:.2f} s, peak RSS '
                  f'{out["rss_peak_kib"] / 1024:.0f} MiB (after start-up '
                  f'{out["rss_before_kib"] / 1024:.0f} MiB), travel '
                  f'{out["travel"] * 1e9:.2f} nm, velocity ratio {out["ratio"]:.4f}, '
                  f'success {out["success"]}')
    return 0


if __name__ == '__main__':
    if len(sys.argv) > 1 and sys.argv[1] == '--worker':
        _worker(sys.argv[2:])
    else:
        sys.exit(main())

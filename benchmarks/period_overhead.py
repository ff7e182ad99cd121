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
Period overhead: the Python around each control period of an embedded run, before vs after.

An embedded run (:func:`afm_ros.embedded.run_embedded`) spends each control period in the
compiled integrator kernel (``radau.integrate_period``) and in Python around it: the rest
of ``Plant.advance`` (input checks, extremes, outputs, the result), the controller
(``Controller.update``), the record (``RunRecord.add_tick``/``add_period``/``end`` and
fetching the controller diagnostics) and the loop itself (commands, the sub-step policy,
the observation). This benchmark times each part on the first ``--periods`` periods of a
shipped scenario (default: the 100 nm push at 1 um/s, the paper's ``smc``, spooled
record), for the code of this tree (*new*) and the code of a base commit (*old*, default
:data:`BASE`), in one process, interleaved, ``--repeats`` times.

The old code is the base commit's text of the files the period overhead lives in
(:data:`OLD_MODULES`), loaded as separate modules (``afm_old_*``) whose imports of each
other are renamed; everything else (the kernels, the configuration, the linearization) is
this tree's, shared by both. The old controllers are built with the new ones' gains and
model. Both runs must give the same record (compared bit for bit, printed).

Parts come from instrumented runs (a timer around the kernel, ``Plant.advance``,
``Controller.update`` and the record's methods: ~0.1 us of timer per wrapped call,
counted in its part); *loop* is the instrumented run's wall time less the parts and the
wrappers' own cost (calibrated on a no-op), *total* from runs without instruments.
Per period: the minimum over the repeats (the least contended: the machine is shared) and
the median; read the ratios, measured in the same run.

Usage::

    .venv/bin/python benchmarks/period_overhead.py [--periods 5000] [--repeats 5]
        [--base <commit>] [--scenario push_100nm_1um_s] [--controller smc]
"""
import argparse
import os
from pathlib import Path
import statistics
import subprocess
import sys
import tempfile
import time
import types

import numpy as np

from afm_ros import embedded as new_embedded
from afm_ros.config import load_config
from afm_ros.model import plant as new_plant
from afm_ros.model import radau

#: The commit before the period-overhead work (issue 11, item 3).
BASE = '1f2eca4'
#: Module of this package -> its old copy's name (dependencies first).
OLD_MODULES = {
    'afm_ros.columns': 'afm_old_columns',
    'afm_ros.runrecord': 'afm_old_runrecord',
    'afm_ros.control.base': 'afm_old_base',
    'afm_ros.control.smc': 'afm_old_smc',
    'afm_ros.control.pid': 'afm_old_pid',
    'afm_ros.control.lqr': 'afm_old_lqr',
    'afm_ros.model.plant': 'afm_old_plant',
    'afm_ros.embedded': 'afm_old_embedded',
}
PARTS = ('kernel', 'advance', 'controller', 'record', 'loop')
ROOT = Path(__file__).resolve().parents[1]


def load_old(base: str) -> dict[str, types.ModuleType]:
    """Load the base commit's text of :data:`OLD_MODULES` as separate modules."""
    mods = {}
    for name, alias in OLD_MODULES.items():
        path = name.replace('.', '/') + '.py'
        src = subprocess.run(['git', 'show', f'{base}:{path}'], cwd=ROOT, check=True,
                             capture_output=True, text=True).stdout
        for other, other_alias in OLD_MODULES.items():
            src = src.replace(f'from {other} import', f'from {other_alias} import')
        # The old controllers must not replace the new ones in the registry.
        src = src.replace('\n@register\n', '\n')
        mod = types.ModuleType(alias)
        mod.__file__ = f'{base}:{path}'
        sys.modules[alias] = mod
        exec(compile(src, mod.__file__, 'exec'), mod.__dict__)
        mods[name] = mod
    return mods


class Timers:
    """Accumulated seconds per part."""

    def __init__(self) -> None:
        self.seconds = dict.fromkeys(PARTS, 0.0)
        self.calls = 0

    def wrap(self, part: str, fn):
        """Return ``fn`` timed into ``part``."""
        clock, acc = time.perf_counter, self.seconds

        def timed(*args, **kwargs):
            self.calls += 1
            start = clock()
            try:
                return fn(*args, **kwargs)
            finally:
                acc[part] += clock() - start
        return timed


def wrapper_cost(n: int = 20000) -> float:
    """Seconds a wrapped call adds outside its own timer (min of 5 rounds of n no-ops)."""
    timed = Timers().wrap('loop', lambda *a, **k: None)
    best = float('inf')
    for _ in range(5):
        start = time.perf_counter()
        for _ in range(n):
            timed(1, 2, a=3)
        bare = time.perf_counter()
        for _ in range(n):
            (lambda *a, **k: None)(1, 2, a=3)
        best = min(best, ((bare - start) - (time.perf_counter() - bare)) / n)
    return max(best, 0.0)


class _Radau(types.ModuleType):
    """``radau`` as a plant module sees it, with integrate_period timed."""

    def __init__(self, timers: Timers) -> None:
        super().__init__('radau_timed')
        self.__dict__.update(radau.__dict__)
        self.integrate_period = timers.wrap('kernel', radau.integrate_period)


def make_controller(config, name: str, module: types.ModuleType | None):
    """Return a new controller, or the old module's class with the same gains and model."""
    ctrl = config.create_controller(name)
    if module is None:
        return ctrl
    cls = next(v for v in vars(module).values()
               if isinstance(v, type) and getattr(v, 'name', None) == name
               and v.__module__ == module.__name__)
    return cls(ctrl.gains, ctrl.model, ctrl.period, ctrl.saturation)


def run(config, args, emb, plant_mod, ctrl_mod, timers: Timers | None):
    """One run of ``emb.run_embedded``; with ``timers``, its parts instrumented."""
    ctrl = make_controller(config, args.controller, ctrl_mod)
    saved = {}
    if timers is not None:
        saved = {'radau': plant_mod.radau, 'Plant': emb.Plant, 'RunRecord': emb.RunRecord}
        plant_mod.radau = _Radau(timers)

        class Plant(saved['Plant']):
            advance = timers.wrap('advance', saved['Plant'].advance)

        class RunRecord(saved['RunRecord']):
            add_tick = timers.wrap('record', saved['RunRecord'].add_tick)
            add_period = timers.wrap('record', saved['RunRecord'].add_period)
            end = timers.wrap('record', saved['RunRecord'].end)

        emb.Plant, emb.RunRecord = Plant, RunRecord
        ctrl.update = timers.wrap('controller', ctrl.update)
        for name in ('diagnostics', 'diagnostics_parts'):
            if hasattr(ctrl, name):
                setattr(ctrl, name, timers.wrap('record', getattr(ctrl, name)))
    try:
        with tempfile.TemporaryDirectory(prefix='period_overhead_') as spool:
            rec = emb.run_embedded(config, ctrl, n_ticks=args.periods, spool_dir=spool)
            arrays = {k: np.asarray(v) for k, v in rec.columns().items()}
            arrays['diag_keys'] = rec.diagnostics.keys
    finally:
        if timers is not None:
            plant_mod.radau = saved['radau']
            emb.Plant, emb.RunRecord = saved['Plant'], saved['RunRecord']
    return rec.wall_time, arrays


def same(a: dict, b: dict) -> bool:
    """Whether two runs' columns are bit-identical (nan where nan)."""
    if a.keys() != b.keys():
        return False
    for k in a:
        if k == 'diag_keys':
            if a[k] != b[k]:
                return False
        elif not np.array_equal(a[k], b[k], equal_nan=True):
            return False
    return True


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--periods', type=int, default=5000)
    parser.add_argument('--repeats', type=int, default=5)
    parser.add_argument('--base', default=BASE)
    parser.add_argument('--scenario', default='push_100nm_1um_s')
    parser.add_argument('--controller', default='smc')
    args = parser.parse_args()
    os.environ.setdefault('OPENBLAS_NUM_THREADS', '1')
    old = load_old(args.base)
    config = load_config(scenario=args.scenario)
    versions = {
        'old': (old['afm_ros.embedded'], old['afm_ros.model.plant'],
                old[f'afm_ros.control.{args.controller}']),
        'new': (new_embedded, new_plant, None),
    }
    # Warm-up: kernels loaded, first-call allocations out of the figures.
    small = argparse.Namespace(**{**vars(args), 'periods': 20})
    for emb, plant_mod, ctrl_mod in versions.values():
        run(config, small, emb, plant_mod, ctrl_mod, None)
    parts = {v: {p: [] for p in PARTS + ('total',)} for v in versions}
    overhead = wrapper_cost()
    records = {}
    for _ in range(args.repeats):
        for v, (emb, plant_mod, ctrl_mod) in versions.items():
            timers = Timers()
            wall, _ = run(config, args, emb, plant_mod, ctrl_mod, timers)
            total, records[v] = run(config, args, emb, plant_mod, ctrl_mod, None)
            sec = timers.seconds
            # advance's timer holds the kernel's: its own is the difference. The loop: the
            # same run's wall time less the parts and the wrappers' own cost.
            sec['loop'] = (wall - sec['advance'] - sec['controller'] - sec['record']
                           - timers.calls * overhead)
            sec['advance'] -= sec['kernel']
            sec['total'] = total
            for p, s in sec.items():
                parts[v][p].append(s / args.periods * 1e6)
    print(f'{args.scenario}, {args.controller}, first {args.periods} periods, spooled record, '
          f'{args.repeats} repeats interleaved; old = {args.base}')
    print(f'same record old/new (bit for bit): {same(records["old"], records["new"])}')
    print('us per period: min over repeats (the least contended), [median]')
    print(f'{"part":<12}{"old":>18}{"new":>18}{"old/new (min)":>15}')
    for p in PARTS + ('python', 'total'):
        if p == 'python':   # everything but the kernel, in the instrumented runs
            for v in versions:
                parts[v][p] = [sum(xs) for xs in zip(*(parts[v][q] for q in PARTS[1:]))]
        cells = [f'{min(parts[v][p]):7.2f} [{statistics.median(parts[v][p]):7.2f}]'
                 for v in versions]
        ratio = min(parts['old'][p]) / max(min(parts['new'][p]), 1e-9)
        print(f'{p:<12}{cells[0]:>18}{cells[1]:>18}{ratio:>15.2f}')
    print(f'total: runs without instruments; python: advance + controller + record + loop; '
          f'advance: its own (the kernel excluded); loop: the instrumented run less its parts '
          f'and {overhead * 1e6:.2f} us per wrapped call')
    # Deterministic: the Python-level calls (functions and C calls) of each period.
    calls = {}
    for v, (emb, plant_mod, ctrl_mod) in versions.items():
        counts = {'call': 0, 'c_call': 0}

        def profile(frame, event, arg, counts=counts):
            if event in counts:
                counts[event] += 1
        sys.setprofile(profile)
        try:
            run(config, args, emb, plant_mod, ctrl_mod, None)
        finally:
            sys.setprofile(None)
        calls[v] = {k: n / args.periods for k, n in counts.items()}
    print('calls per period (sys.setprofile, the whole run): '
          + '; '.join(f'{v} {c["call"]:.1f} Python + {c["c_call"]:.1f} C'
                      for v, c in calls.items()))


if __name__ == '__main__':
    main()

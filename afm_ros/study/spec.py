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
The study file: base configuration, controllers, sweeps and uncertainty, resolved to runs.

A study file (YAML) holds::

    name: velocity_sweep            # results go to <out>/<name>/
    base:
      parameters: ../default.yaml   # optional; relative to the study file (default: shipped)
      scenario: paper_0p5um_s       # optional shipped overlay (afm_ros.config)
      overrides:                    # optional dotted path -> value, for every run
        scenario.segment_durations: [20.0e-6, 40.0e-6]
    controllers: [pid, smc]         # default: every controller with a gain group
    seed: 1                         # one seed for the whole study
    samples: 30                     # Monte Carlo samples per sweep point and controller
    sweep:                          # cartesian product, first entry slowest
      - path: scenario.segment_velocities[1]     # [i]: one element of a list
        values: [1.0e-6, 5.0e-5]
      - path: plant.friction.static_force
        start: 0.5e-9
        stop: 2.0e-9
        num: 4
        spacing: linear               # or log
    uncertainty:
      plant:                          # the true plant differs; the controller keeps nominal
        cantilever.tip_mass: {distribution: normal, sigma: 0.1}
      controller_model:               # the controller's model differs from nominal
        interaction.hamaker_tp: {distribution: uniform, low: -0.2, high: 0.2}

An uncertainty entry draws d ~ U(low, high) or N(0, sigma) and gives x0 (1 + d) when
``relative`` (the default) or x0 + d (in the parameter's SI unit) otherwise, around the
nominal x0 of the swept configuration. A plant entry leaves the controller's model at x0
(``controller.model.<path>``, unless the base sets it), so the study measures robustness
to a plant the controller does not know; a sweep changes plant and model together.

Sample s draws from ``numpy.random.default_rng([seed, s])``, the entries in file order
(plant first), so every controller and sweep point sees the same plants (paired
comparisons) and a run's configuration depends on (seed, s) only, never on the order runs
are executed in. Pure: numpy, yaml and :mod:`afm_ros.config`.
"""
from __future__ import annotations

import copy
import dataclasses
from dataclasses import dataclass
import itertools
from pathlib import Path
from typing import Any, Mapping

import numpy as np
import yaml

from afm_ros.config import (
    default_config_path,
    from_parameters,
    merge_scenario,
    read_parameters_file,
)
from afm_ros.control.registry import check_names
from afm_ros.params import ParameterError
from afm_ros.study.paths import get_path, plain, run_key, set_path
from afm_ros.study.sampling import (
    apply_sample,
    number,
    parse_uncertain,
    StudyError,
    Uncertain,
)

__all__ = ['load_study', 'Run', 'Study', 'StudyError', 'run_key']

TOP_KEYS = ('name', 'base', 'controllers', 'seed', 'samples', 'sweep', 'uncertainty')


@dataclass(frozen=True)
class Run:
    """One resolved run: index, identity, and its full parameter mapping."""

    index: int
    point: int                   #: sweep point index
    sample: int
    controller: str
    swept: Mapping[str, Any]     #: sweep path -> value
    drawn: Mapping[str, float]   #: uncertainty column -> resolved value
    raw: Mapping[str, Any]
    key: str


@dataclass(frozen=True)
class Study:
    """A parsed, fully resolved and validated study."""

    name: str
    path: Path
    seed: int
    samples: int
    controllers: tuple[str, ...]
    sweep_paths: tuple[str, ...]
    uncertain: tuple[Uncertain, ...]
    base: Mapping[str, Any]
    runs: tuple[Run, ...]

    def sweep_column(self, path: str) -> str:
        """Return the table column of swept ``path`` (apart from a drawn one of that name)."""
        drawn = {u.column for u in self.uncertain}
        return f'{path} (nominal)' if path in drawn else path


def _sweep_values(where: str, entry: Any) -> tuple[str, list[Any]]:
    if not isinstance(entry, Mapping) or 'path' not in entry:
        raise StudyError(f'{where}: expected a mapping with "path" and "values" or '
                         f'"start", "stop", "num"')
    path = entry['path']
    keys = set(entry) - {'path'}
    if keys == {'values'}:
        values = entry['values']
        if not isinstance(values, list) or not values:
            raise StudyError(f'{where} ({path}): values must be a non-empty list')
        return path, [plain(v) for v in values]
    if keys - {'spacing'} != {'start', 'stop', 'num'}:
        raise StudyError(f'{where} ({path}): give "values", or "start", "stop", "num" '
                         f'(and "spacing"); got {", ".join(sorted(keys))}')
    start = number(f'{where}.start', entry['start'])
    stop = number(f'{where}.stop', entry['stop'])
    num = entry['num']
    if isinstance(num, bool) or not isinstance(num, int) or num < 1:
        raise StudyError(f'{where}.num: expected an integer >= 1, got {num!r}')
    spacing = entry.get('spacing', 'linear')
    if spacing == 'linear':
        grid = np.linspace(start, stop, num)
    elif spacing == 'log':
        if not (start > 0 and stop > 0):
            raise StudyError(f'{where} ({path}): log spacing needs start, stop > 0')
        grid = np.geomspace(start, stop, num)
    else:
        raise StudyError(f'{where}.spacing: {spacing!r} is not linear or log')
    return path, [float(v) for v in grid]


def _base(study_dir: Path, spec: Any) -> dict[str, Any]:
    spec = spec or {}
    if not isinstance(spec, Mapping) or set(spec) - {'parameters', 'scenario', 'overrides'}:
        raise StudyError('base: expected a mapping of parameters, scenario, overrides')
    path = spec.get('parameters')
    raw = read_parameters_file(study_dir / path if path else default_config_path())
    if spec.get('scenario') is not None:
        merge_scenario(raw, spec['scenario'])
    for dotted, value in (spec.get('overrides') or {}).items():
        _check_path(raw, f'base.overrides.{dotted}', dotted)
        set_path(raw, dotted, plain(value))
    return raw


def _check_path(raw: Mapping[str, Any], where: str, path: str) -> None:
    probe = path
    if path.startswith('controller.model.'):  # a model override: its plant path must exist
        probe = 'plant.' + path[len('controller.model.'):]
    try:
        get_path(raw, probe)
    except KeyError:
        raise StudyError(f'{where}: unknown parameter path {path!r}') from None


def load_study(path: str | Path) -> Study:
    """
    Read, resolve and validate every run of a study file.

    Raises
    ------
    StudyError
        For an unknown key or parameter path, a bad distribution or grid, or a run whose
        configuration fails validation; the message names the file and the entry.

    """
    path = Path(path)
    try:
        return _load(path)
    except (StudyError, ParameterError) as exc:
        raise StudyError(f'{path}: {exc}') from None


def _load(path: Path) -> Study:
    try:
        doc = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as exc:
        raise StudyError(f'cannot read the study file: {exc}') from None
    if not isinstance(doc, Mapping):
        raise StudyError('expected a mapping (name, base, controllers, ...)')
    unknown = sorted(set(doc) - set(TOP_KEYS))
    if unknown:
        raise StudyError(f'unknown key {unknown[0]!r} (known: {", ".join(TOP_KEYS)})')
    base = _base(path.parent, doc.get('base'))
    nominal = from_parameters(copy.deepcopy(base))
    names = doc.get('controllers') or sorted(nominal.controller.gains)
    if not isinstance(names, list) or not all(isinstance(n, str) for n in names):
        raise StudyError(f'controllers: expected a list of names, got {names!r}')
    try:
        check_names(names)
    except ParameterError as exc:
        raise StudyError(f'controllers: {exc}') from None
    for name in names:
        if name not in nominal.controller.gains:
            raise StudyError(f'controllers: {name!r} has no gain group controller.{name}')
    seed, samples = doc.get('seed', 0), doc.get('samples', 1)
    for key, value, low in (('seed', seed, 0), ('samples', samples, 1)):
        if isinstance(value, bool) or not isinstance(value, int) or value < low:
            raise StudyError(f'{key}: expected an integer >= {low}, got {value!r}')
    sweeps = doc.get('sweep') or []
    if not isinstance(sweeps, list):
        raise StudyError('sweep: expected a list of entries')
    grid = [_sweep_values(f'sweep[{i}]', e) for i, e in enumerate(sweeps)]
    for i, (sweep_path, _) in enumerate(grid):
        if sweep_path == 'controller.name':
            raise StudyError(f'sweep[{i}]: list the controllers in "controllers" instead')
        _check_path(base, f'sweep[{i}]', sweep_path)
    uncertain = []
    unc = doc.get('uncertainty') or {}
    if not isinstance(unc, Mapping) or set(unc) - {'plant', 'controller_model'}:
        raise StudyError('uncertainty: expected groups plant and controller_model')
    for target in ('plant', 'controller_model'):
        for entry_path, spec in (unc.get(target) or {}).items():
            where = f'uncertainty.{target}.{entry_path}'
            _check_path(base, where, f'plant.{entry_path}')
            if isinstance(get_path(base, f'plant.{entry_path}'), (bool, str, list)):
                raise StudyError(f'{where}: not a number in the base configuration')
            uncertain.append(parse_uncertain(target, entry_path, spec))
    study = Study(name=str(doc.get('name') or path.stem), path=path, seed=seed,
                  samples=samples, controllers=tuple(names),
                  sweep_paths=tuple(p for p, _ in grid), uncertain=tuple(uncertain),
                  base=base, runs=())
    runs = _resolve(study, [v for _, v in grid])
    return dataclasses.replace(study, runs=tuple(runs))


def _resolve(study: Study, grid: list[list[Any]]) -> list[Run]:
    draws = []
    for s in range(study.samples):
        rng = np.random.default_rng([study.seed, s])
        draws.append([u.draw(rng) for u in study.uncertain])
    runs: list[Run] = []
    for point, values in enumerate(itertools.product(*grid)):
        swept = dict(zip(study.sweep_paths, values))
        nominal = dict(copy.deepcopy(study.base))  # a mutable copy for set_path
        for sweep_path, value in swept.items():
            set_path(nominal, sweep_path, value)
        for name in study.controllers:
            for s in range(study.samples):
                raw, drawn = apply_sample(nominal, study.uncertain, draws[s])
                raw['controller']['name'] = name
                where = (f'run {len(runs)} (sweep point {point} {swept or ""}, controller '
                         f'{name}, sample {s}{", drawn " + str(drawn) if drawn else ""})')
                try:
                    from_parameters(copy.deepcopy(raw))
                except ParameterError as exc:
                    culprit = [u.column for u in study.uncertain if u.column in str(exc)]
                    culprit += [p for p in study.sweep_paths if p.split('[')[0] in str(exc)]
                    entry = f'entry {culprit[0]}: ' if culprit else ''
                    raise StudyError(f'{entry}{where}: {exc}') from None
                runs.append(Run(index=len(runs), point=point, sample=s, controller=name,
                                swept=swept, drawn=drawn, raw=raw,
                                key=run_key(raw, name)))
    return runs

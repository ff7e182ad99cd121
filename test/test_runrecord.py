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
The run record in flat memory: blocked columns, spooling, the sub-step policy's effect.

Columns against plain numpy arrays at block boundaries; an embedded run in memory and
spooled (tiny blocks, so every column crosses many) gives the very same record and
metrics; a spooled fill of N and 4N periods peaks at the same traced memory; metrics of a
run that keeps only windows equal those with every step kept (contact, its loss, from
the period extremes).
"""
import copy
import math
import tracemalloc

import numpy as np
import pytest

from afm_ros import metrics
from afm_ros.columns import Column, Diagnostics, put_floats, Rows
from afm_ros.config import from_parameters, load_config
from afm_ros.embedded import EXTREME_KEYS, run_embedded, RunRecord
from afm_ros.metrics import summary_metrics
from afm_ros.model import dynamics
from afm_ros.model.derived import derive
from afm_ros.runrecord import SubstepLog


@pytest.mark.parametrize('spool', [False, True])
def test_column_equals_numpy_across_blocks(tmp_path, spool):
    rng = np.random.default_rng(1)
    ref = rng.normal(size=(53, 3))
    col = Column((3,), block=8, path=tmp_path / 'c.bin' if spool else None)
    for row in ref[:20]:
        col.append(row)
    col.extend(ref[20:41])
    for row in ref[41:]:
        col.append(list(row))
    assert len(col) == 53
    assert np.array_equal(np.asarray(col), ref)
    assert np.array_equal(col[5:30], ref[5:30]) and np.array_equal(col[-1], ref[-1])
    assert np.array_equal(col[::7], ref[::7])
    pieces = list(col.blocks(3, 50, size=10))
    assert [a for a, _ in pieces] == [3, 13, 23, 33, 43]
    assert np.array_equal(np.concatenate([p for _, p in pieces]), ref[3:50])
    if spool:
        # 6 full blocks of 8 rows on disk, the 5 others in the buffer.
        assert col.nbytes_disk == 48 * 3 * 8 and col.nbytes_memory == 8 * 3 * 8
    scalars = Column(block=4)
    for v in range(10):
        scalars.append(float(v))
    assert scalars[7] == 7.0 and isinstance(scalars[7], float)
    assert list(scalars) == [float(v) for v in range(10)]
    with pytest.raises(IndexError):
        scalars[10]


def test_diagnostics_keep_the_first_keys():
    diag = Diagnostics(block=2)
    diag.append({'a': 1.0, 'b': 2.0})
    diag.append({'b': 4.0, 'a': 3.0})          # another order: by key
    diag.append({'a': 5.0, 'c': 9.0})          # b missing -> nan, c dropped
    assert diag.keys == ('a', 'b') and diag.dropped == {'c'}
    assert diag[1] == {'a': 3.0, 'b': 4.0}
    assert diag[2]['a'] == 5.0 and math.isnan(diag[2]['b'])
    assert np.array_equal(diag.column('a'), [1.0, 3.0, 5.0])
    assert [d['a'] for d in diag] == [1.0, 3.0, 5.0] and len(diag) == 3


def test_substep_log_keeps_only_the_kept_periods():
    log = SubstepLog(2, block=3)
    for k in range(10):
        keep = k in (2, 3, 4, 8)
        t = np.arange(k + 1) * 0.1 + k if keep else None
        log.add(t, np.column_stack([t, -t]) if keep else None)
    assert log.n_periods == 10 and log.n_kept == 4
    assert log.kept_ranges() == [(2, 5), (8, 9)]
    t, x = log.period(3)
    assert np.array_equal(t, np.arange(4) * 0.1 + 3) and np.array_equal(x[:, 1], -t)
    assert len(log.period(5)[0]) == 0
    assert [len(t) for t, _ in log.periods()] == [0, 0, 3, 4, 5, 0, 0, 0, 9, 0]


@pytest.fixture(scope='module')
def config():
    return load_config()


def test_spooled_run_equals_the_one_in_memory(config, tmp_path):
    memory = run_embedded(config, n_ticks=40)
    spooled = run_embedded(config, n_ticks=40, spool_dir=tmp_path, block=16)
    assert spooled.nbytes_disk > 0   # 40 ticks in blocks of 16: two blocks went to disk
    for name in ('t', 'state', 'outputs', 'force', 'stage_velocity', 'extremes'):
        assert np.array_equal(np.asarray(getattr(memory, name)),
                              np.asarray(getattr(spooled, name)), equal_nan=True), name
    assert list(memory.diagnostics) == list(spooled.diagnostics)
    assert all(np.array_equal(a, b) for a, b in zip(memory.substep_x, spooled.substep_x))
    assert summary_metrics(memory, config) == summary_metrics(spooled, config)


def _fill(record: RunRecord, n: int) -> None:
    """
    Fill ``record`` with a synthetic run of n periods.

    Ticks in contact (h = 1.5 A), extremes in contact; the first 50 periods keep 5 steps
    each, at the rest state (h = 2 nm: out of contact), so first contact is at 50 us.
    """
    x, out = np.zeros(dynamics.N_STATES), np.zeros(len(dynamics.OUTPUT_NAMES))
    ext = dict(zip(EXTREME_KEYS, (1e-10, 2e-10, 1e-3, 1e-9)))
    diag = {f'd{i}': float(i) for i in range(8)}
    for k in range(n):
        x[dynamics.YP] = k * 1e-12
        out[dynamics.O_H], out[dynamics.O_ZA] = 1.5e-10, 7.68e-8
        record.add_tick(k * 1e-6, x, k * 1e-12, out, 7.68e-8)
        steps = k * 1e-6 + np.arange(1, 6) * 2e-7 if k < 50 else None
        record.add_period(1e-10, 1e-6, diag, ext, steps,
                          None if steps is None else np.tile(x, (5, 1)))
    record.add_tick(n * 1e-6, x, n * 1e-12, out, 7.68e-8)
    record.end()


def test_spooled_memory_is_flat_in_run_length(config, tmp_path, monkeypatch):
    monkeypatch.setattr(metrics, 'CHUNK', 4096)
    warm = RunRecord(tmp_path / 'warm', block=1024)
    _fill(warm, 2000)
    summary_metrics(warm, config)  # first-call allocations out of the comparison
    peaks, sizes = {}, {}
    for n in (10_000, 40_000):
        tracemalloc.start()
        rec = RunRecord(tmp_path / f'run{n}', block=1024)
        _fill(rec, n)
        m = summary_metrics(rec, config)
        peaks[n] = tracemalloc.get_traced_memory()[1]
        tracemalloc.stop()
        sizes[n] = rec.nbytes_disk
        assert m['contact_time'] == pytest.approx(50e-6, rel=1e-12) and m['success']
    data = sizes[40_000] - sizes[10_000]
    assert data > 30_000 * 250   # 35 float64 (280 bytes) per period went to disk
    # Four times the run, the same peak: far below the 3N periods of data written.
    assert abs(peaks[40_000] - peaks[10_000]) < 0.02 * data, peaks


def _copy(rec: RunRecord, keep, extremes: np.ndarray | None = None,
          inject: tuple[int, np.ndarray] | None = None) -> RunRecord:
    """Return ``rec`` with the steps of the periods ``keep(k)`` says, other extremes."""
    out = RunRecord()
    arr = rec.arrays()
    ext = np.asarray(rec.extremes) if extremes is None else extremes
    for k in range(rec.n_periods + 1):
        out.add_tick(arr['t'][k], arr['state'][k], arr['stage_position'][k],
                     arr['outputs'][k], arr['set_height'][k])
        if k == rec.n_periods:
            out.end()
            break
        t, x = rec.substep_t[k], rec.substep_x[k].copy()
        if inject is not None and inject[0] == k:
            x[len(x) // 2] = inject[1]
        out.add_period(arr['force'][k], arr['stage_velocity'][k], None,
                       dict(zip(EXTREME_KEYS, ext[k])), *((t, x) if keep(k) else (None, None)))
    return out


def test_windows_give_the_metrics_of_every_step(config):
    raw = copy.deepcopy(dict(config.raw))
    raw['workcell'] = {**raw['workcell'], 'substeps': 'all'}
    every = from_parameters(raw)
    # Only the approach and the snap-in (0-25 us) keep their steps.
    raw['workcell'] = {**raw['workcell'], 'substeps': 'windows',
                       'substep_windows': [0.0, 25.0e-6]}
    windows = from_parameters(raw)
    a, b = run_embedded(every), run_embedded(windows)
    assert a.substeps.n_kept == 60
    assert b.substeps.n_kept == 25 and b.substeps.kept_ranges() == [(0, 25)]
    assert np.array_equal(np.asarray(a.state), np.asarray(b.state))
    assert np.array_equal(np.asarray(a.extremes), np.asarray(b.extremes))
    ma = summary_metrics(a, every)
    assert ma == summary_metrics(b, windows)
    assert ma['success'] and 20e-6 < ma['contact_time'] < 21e-6


def test_contact_lost_between_ticks_is_seen_in_the_extremes(config):
    """A step out of contact inside a period whose ticks are both in contact."""
    rec = run_embedded(config)
    packed = dynamics.pack(config.plant, derive(config.plant))
    k = 40
    x = rec.substep_x[k][len(rec.substep_x[k]) // 2].copy()
    x[dynamics.YP] += 2e-9   # the particle 2 nm ahead: h > a0
    t = rec.substep_t[k][len(rec.substep_t[k]) // 2]
    yc = rec.stage_position[k] + rec.stage_velocity[k] * (t - rec.t[k])
    h = dynamics.interaction(x, yc, packed)[dynamics.O_H]
    assert h > config.plant.interaction.interatomic_distance
    ext = np.asarray(rec.extremes).copy()
    ext[k, 1] = max(ext[k, 1], h)
    every = _copy(rec, lambda j: True, ext, (k, x))
    window = _copy(rec, lambda j: j < 25, ext, (k, x))
    ticks_only = _copy(rec, lambda j: j < 25, np.full_like(ext, np.nan), (k, x))
    m_every, m_window = summary_metrics(every, config), summary_metrics(window, config)
    assert m_every['lost_contact'] and m_window['lost_contact']
    assert m_every == m_window
    # Without the extremes the ticks (all in contact after the snap-in) miss it.
    assert not summary_metrics(ticks_only, config)['lost_contact']


@pytest.mark.parametrize('spool', [False, True])
def test_rows_write_their_columns_as_appends_would(tmp_path, spool):
    """Rows through one buffer == each column appended; direct appends keep their place."""
    rng = np.random.default_rng(2)
    a, b = rng.normal(size=(41,)), rng.normal(size=(41, 3))
    path = (lambda n: tmp_path / n) if spool else (lambda n: None)
    ca, cb = Column(block=8, path=path('a.bin')), Column((3,), block=8, path=path('b.bin'))
    rows = Rows([ca, cb], chunk=5)
    for i in range(40):
        rows.pending.append(a[i])
        put_floats(rows.pending, b[i] if i % 3 else list(b[i]))   # array or sequence
        rows.commit()
        assert len(ca) == len(cb) == i + 1   # pending rows count
    ca.append(a[40])   # a direct append after pending rows: after them
    cb.extend(b[40:])
    assert np.array_equal(np.asarray(ca), a) and np.array_equal(np.asarray(cb), b)
    strided = np.arange(6.0)[::2]
    rows.pending.append(1.0)
    put_floats(rows.pending, strided)
    rows.commit()
    assert np.array_equal(cb[-1], strided)
    rows.pending.append(1.0)
    put_floats(rows.pending, [1.0, 2.0])   # a short row is rejected, nothing kept of it
    with pytest.raises(ValueError, match='needs 4 values, got 3'):
        rows.commit()
    assert len(ca) == len(cb) == 42 and len(rows.pending) == 0
    small = Column((3,), block=4)
    small.extend(b[:10])   # the buffered path of a small extend, across blocks
    with pytest.raises(ValueError, match='multiple of 3'):
        small.extend(np.zeros(4))
    assert np.array_equal(np.asarray(small), b[:10])


def test_record_rejects_a_malformed_tick_whole():
    rec = RunRecord()
    rec.add_tick(0.0, np.zeros(dynamics.N_STATES), 0.0, np.zeros(10), 1.0)
    with pytest.raises(ValueError):
        rec.add_tick(1.0, np.zeros(dynamics.N_STATES - 1), 0.0, np.zeros(10), 1.0)
    with pytest.raises(TypeError):
        rec.add_tick(1.0, np.zeros(dynamics.N_STATES), 'x', np.zeros(10), 1.0)
    rec.add_tick(2.0, np.ones(dynamics.N_STATES, np.float32), 0.0, np.zeros(10), 1.0)
    assert np.array_equal(np.asarray(rec.t), [0.0, 2.0])
    assert np.array_equal(rec.state[1], np.ones(dynamics.N_STATES))


def test_diagnostics_append_with_equals_the_built_dict():
    built, parts = Diagnostics(block=2), Diagnostics(block=2)
    live = {'a': 1.0, 'b': 2.0}
    for k in range(5):
        live['a'] = float(k)
        if k == 3:
            live['c'] = 7.0   # a key added later: dropped, as from a dict
        built.append(dict(live, n=float(k)))
        parts.append_with(live, 'n', float(k))
    assert parts.keys == built.keys == ('a', 'b', 'n') and parts.dropped == {'c'}
    assert list(parts) == list(built)
    assert parts[4] == {'a': 4.0, 'b': 2.0, 'n': 4.0}


def test_embedded_fast_paths_match_the_controller_api(config):
    """diagnostics_parts rebuilds diagnostics(); the record equals the dict path's."""
    from afm_ros.control.registry import create
    from afm_ros.embedded import observation
    from afm_ros.model.plant import Plant
    for name in ('smc', 'pid', 'lqr'):
        ctrl = create(config.controller, config.raw['plant'], config.scenario.control_period,
                      name)
        plant = Plant(config.plant)
        obs = observation(0.0, plant, config.plant.geometry.set_height, 0.0)
        assert obs.state is not plant.state and np.array_equal(obs.state, plant.state)
        ctrl.update(obs)
        live, key, value = ctrl.diagnostics_parts()
        assert dict(live, **{key: value}) == ctrl.diagnostics()
        fast = run_embedded(config, ctrl.__class__(ctrl.gains, ctrl.model, ctrl.period,
                                                   ctrl.saturation), n_ticks=25)
        slow_ctrl = ctrl.__class__(ctrl.gains, ctrl.model, ctrl.period, ctrl.saturation)
        slow_ctrl.diagnostics_parts = lambda: None   # the dict path
        slow = run_embedded(config, slow_ctrl, n_ticks=25)
        assert list(fast.diagnostics) == list(slow.diagnostics), name
        # The tick outputs are the last period's (computed once): those of the tick state.
        packed = dynamics.pack(config.plant, derive(config.plant))
        want = [dynamics.interaction(x, yc, packed)
                for x, yc in zip(np.asarray(fast.state), np.asarray(fast.stage_position))]
        assert np.array_equal(np.asarray(fast.outputs), want), name

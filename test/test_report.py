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
The report command: figures, metrics.json and stick-slip statistics.

Statistics against synthetic runs with known answers; the figures and metrics.json on an
embedded run; the bag path (sub-steps re-integrated from the tick states) against the
embedded truth; and the command on a bag recorded by the launcher.
"""
import copy
import hashlib
import json
import math
from pathlib import Path
import subprocess
import sys

import numpy as np
import pytest
from rosutil import executable, REPO_ROOT, ros_test_env

from afm_ros.config import from_parameters, load_config
from afm_ros.embedded import run_embedded, RunRecord
from afm_ros.model import dynamics
from afm_ros.model.derived import derive
from afm_ros.report import cli, METRICS_FILE, write_report
from afm_ros.report.figures import FILES
from afm_ros.report.stickslip import default_threshold, detect_slips, statistics
from afm_ros.report.timeline import timeline
from afm_ros.runrecord import SubstepLog

BAG_GRID = 1e-9        # a bag stamps in whole nanoseconds

PERIOD = 1e-6
GRID = 0.5e-9          # sub-step spacing of the synthetic runs [s]
STEP = 0.05e-9         # slip size [m]
RAMP = 4e-9            # slip duration [m/s -> 0.0125 m/s during a slip]
SLIP_PERIOD = 0.4e-6   # one slip every 400 ns
N_SLIPS = 20
CONTACT = 2e-6         # the synthetic first contact [s]
N_TICKS = 12
H_REST = -1.0e-10      # separation while the particle is at rest [m]


def staircase(t: np.ndarray) -> np.ndarray:
    """y_p(t): at rest until the first slip, then N_SLIPS linear ramps of STEP in RAMP."""
    first = CONTACT + 0.1e-6
    y = np.zeros_like(t)
    for j in range(N_SLIPS):
        start = first + j * SLIP_PERIOD
        y += STEP * np.clip((t - start) / RAMP, 0.0, 1.0)
    return y


def synthetic_record(config, stage_velocity: float = 0.0) -> tuple[RunRecord, float]:
    """Return a run whose tip stands still at the stage position Y; return (record, Y)."""
    p, d = config.plant, derive(config.plant)
    r_sum = p.tip.radius + p.particle.radius
    dz = p.particle.radius - p.geometry.set_height
    # Stage (and apex, theta = z = 0) placed so that h = H_REST with the particle at rest.
    y_stage = d.d_set - math.sqrt((r_sum + H_REST) ** 2 - dz ** 2)
    rec = RunRecord()
    for k in range(N_TICKS + 1):
        t_k = k * PERIOD
        rec.t.append(t_k)
        x = np.zeros(dynamics.N_STATES)
        x[dynamics.YP] = staircase(np.array([t_k]))[0]
        rec.state.append(x)
        rec.stage_position.append(y_stage)
        rec.outputs.append(np.full(len(dynamics.OUTPUT_NAMES), np.nan))
        rec.set_height.append(p.geometry.set_height)
        rec.force.append(0.0 if k < N_TICKS else np.nan)
        rec.stage_velocity.append(stage_velocity if k < N_TICKS else np.nan)
        if k == N_TICKS:
            break
        ts = t_k + GRID * np.arange(1, int(round(PERIOD / GRID)) + 1)
        xs = np.zeros((len(ts), dynamics.N_STATES))
        xs[:, dynamics.YP] = staircase(ts)
        xs[:, dynamics.YP_DOT] = np.gradient(xs[:, dynamics.YP], ts)
        rec.substeps.add(ts, xs)
    return rec, y_stage


def separation(config, y_p: np.ndarray, y_stage: float) -> np.ndarray:
    """Return h from the geometry (docs/MODEL.md, Geometry) with theta = z = 0: the reference."""
    p, d = config.plant, derive(config.plant)
    dy = d.d_set + y_p - y_stage
    dz = p.particle.radius - p.geometry.set_height
    return np.hypot(dy, dz) - (p.tip.radius + p.particle.radius)


@pytest.fixture(scope='module')
def config():
    return load_config()


def test_staircase_statistics_have_the_known_answers(config):
    rec, y_stage = synthetic_record(config)
    line = timeline(rec, config)
    assert line.source == 'record'
    stats, slips = statistics(line, rec, CONTACT, threshold=1e-3)
    assert stats['slip_count'] == N_SLIPS == len(slips)
    assert stats['mean_slip_size'] == pytest.approx(STEP, rel=1e-6)
    assert stats['slip_size_std'] == pytest.approx(0.0, abs=1e-6 * STEP)
    assert stats['mean_slip_duration'] == pytest.approx(RAMP, rel=1e-6)
    assert stats['push_distance'] == pytest.approx(N_SLIPS * STEP, rel=1e-9)
    assert stats['slips_per_nm'] == pytest.approx(1.0 / (STEP * 1e9), rel=1e-6)  # 20 /nm
    window = N_TICKS * PERIOD - CONTACT
    assert stats['stuck_fraction'] == pytest.approx(1.0 - N_SLIPS * RAMP / window, rel=1e-9)
    assert stats['motion_onset_time'] == pytest.approx(CONTACT + 0.1e-6, abs=1e-15)
    assert stats['push_onset_time'] == stats['motion_onset_time']
    # Separation: at rest it is H_REST; averaged over the window it is the time mean of the
    # geometric separation along the staircase (dense independent grid).
    assert stats['motion_onset_separation'] == pytest.approx(H_REST, abs=1e-15)
    dense = np.linspace(CONTACT, N_TICKS * PERIOD, 2_000_001)
    reference = separation(config, staircase(dense), y_stage)
    assert stats['mean_separation_contact'] == pytest.approx(reference.mean(), rel=1e-4)
    assert stats['separation_min_contact'] == pytest.approx(H_REST, abs=1e-15)
    assert stats['separation_max_contact'] == pytest.approx(reference.max(), rel=1e-9)


def test_no_contact_reports_only_the_onset(config):
    rec, _ = synthetic_record(config)
    stats, slips = statistics(timeline(rec, config), rec, math.nan, threshold=1e-3)
    assert slips == [] and stats['slip_count'] == 0
    assert math.isnan(stats['slips_per_nm']) and math.isnan(stats['stuck_fraction'])
    assert stats['motion_onset_time'] == pytest.approx(CONTACT + 0.1e-6, abs=1e-15)


def test_slip_detection_merges_ringing_and_survives_nanosecond_stamps():
    t = np.arange(0.0, 2e-6, 0.1e-9)
    # One slip that rings (two fast stretches 2 ns apart), then a clean one 500 ns later.
    y = (0.03e-9 * np.clip((t - 0.2e-6) / 3e-9, 0, 1) - 0.005e-9 * np.clip(
        (t - 0.205e-6) / 1e-9, 0, 1) + 0.005e-9 * np.clip((t - 0.207e-6) / 1e-9, 0, 1)
        + 0.03e-9 * np.clip((t - 0.7e-6) / 3e-9, 0, 1))
    slips = detect_slips(t, y, 1e-3)
    assert len(slips) == 2
    assert slips[0].size == pytest.approx(0.03e-9, rel=1e-6)
    assert slips[0].end == pytest.approx(0.208e-6, abs=1e-12)
    assert len(detect_slips(t, y, 1e-3, merge_gap=1e-9)) == 3
    # A bag stamps in whole nanoseconds: several steps share a stamp; same slips.
    stamped = np.round(t * 1e9) * 1e-9
    assert [round(s.size * 1e12) for s in detect_slips(stamped, y, 1e-3)] == [30, 30]
    with pytest.raises(ValueError, match='threshold'):
        detect_slips(t, y, 0.0)


def test_default_threshold_follows_the_stage_speed(config):
    rec, _ = synthetic_record(config, stage_velocity=5e-5)
    assert default_threshold(rec) == pytest.approx(20.0 * 5e-5)
    rec0, _ = synthetic_record(config, stage_velocity=0.0)
    assert default_threshold(rec0) == 1e-3


@pytest.fixture(scope='module')
def embedded_smc():
    raw = copy.deepcopy(dict(load_config().raw))
    raw['controller']['name'] = 'smc'
    cfg = from_parameters(raw)
    return run_embedded(cfg), cfg


def bag_like(record: RunRecord) -> RunRecord:
    """Return what a bag keeps: tick data, and between ticks only y_p at nanosecond stamps."""
    rec = copy.copy(record)
    t = np.concatenate(list(record.substep_t))
    y = np.concatenate(list(record.substep_x))[:, dynamics.YP]
    rec.substeps = SubstepLog(dynamics.N_STATES)
    rec.path = (np.concatenate([[record.t[0]], np.round(t * 1e9) * 1e-9]),
                np.concatenate([[record.state[0][dynamics.YP]], y]))
    return rec


def test_bag_path_resimulates_the_embedded_truth(embedded_smc):
    record, cfg = embedded_smc
    truth = timeline(record, cfg)
    bag = timeline(bag_like(record), cfg)
    assert truth.source == 'record' and bag.source == 'resimulated'
    assert bag.max_deviation < 1e-15  # each period ends on the recorded next tick
    # Same trajectory: y_p of the re-integration at the embedded step times.
    after = truth.t > 21e-6  # after the snap-in ringing (0.4 m/s, grids differ there)
    y_bag = np.interp(truth.t[after], bag.t, bag.x[:, dynamics.YP])
    assert np.max(np.abs(y_bag - truth.x[after, dynamics.YP])) < 5e-12
    contact = 21e-6
    ref, _ = statistics(truth, record, contact)
    got, _ = statistics(bag, bag_like(record), contact)
    assert got['slip_count'] == ref['slip_count'] > 40
    for key in ('mean_slip_size', 'stuck_fraction', 'mean_separation_contact',
                'motion_onset_separation'):
        assert got[key] == pytest.approx(ref[key], rel=1e-3), key


def test_report_on_an_embedded_run_writes_every_file(embedded_smc, tmp_path):
    record, cfg = embedded_smc
    report = write_report(record, cfg, tmp_path / 'out')
    names = sorted(p.name for p in report.files)
    assert names == sorted([*FILES, METRICS_FILE])
    for name in FILES:
        data = (tmp_path / 'out' / name).read_bytes()
        assert data[:8] == b'\x89PNG\r\n\x1a\n' and 20_000 < len(data) < 400_000, name
    doc = json.loads((tmp_path / 'out' / METRICS_FILE).read_text())
    assert doc['controller'] == 'smc' and doc['timeline']['source'] == 'record'
    assert doc['summary']['success'] is True
    s = doc['stick_slip']
    # The paper's story in numbers (docs/MODEL.md, The default scenario: ~30 slips per nm;
    # contact below a0).
    assert 20 < s['slips_per_nm'] < 45 and 0.9 < s['stuck_fraction'] < 1.0
    assert s['mean_separation_contact'] < 3.75e-10
    assert s['motion_onset_separation'] > 3.75e-10  # snap-in from the attractive branch


def test_cli_errors_are_one_line(tmp_path, capsys):
    from afm_ros.bag import BagError

    def broken(_):
        raise BagError('not an MCAP file')

    (tmp_path / 'bag').mkdir()
    assert cli.main([str(tmp_path / 'bag')], broken) == 1
    assert capsys.readouterr().err == 'error: not an MCAP file\n'
    assert cli.main([str(tmp_path / 'missing')], broken) == 1
    assert 'error: bag not found' in capsys.readouterr().err
    assert cli.default_out_dir(Path('/x/bags/run1')) == Path('/x/bags/run1.report')
    (tmp_path / 'bag' / 'metadata.yaml').write_text('')
    (tmp_path / 'bag' / 'bag_0.mcap').write_bytes(b'')
    assert cli.default_out_dir(tmp_path / 'bag' / 'bag_0.mcap') == tmp_path / 'bag.report'


@pytest.mark.ros
@pytest.mark.timeout(300)
def test_report_command_on_a_launcher_bag(tmp_path):
    env = ros_test_env(56)
    run = subprocess.run([str(executable('workcell')), '--bag-dir', str(tmp_path),
                          '--name', 'run', '--quiet'], env=env, cwd=REPO_ROOT,
                         capture_output=True, text=True, timeout=240)
    assert run.returncode == 0, run.stderr
    bag = tmp_path / 'run'
    before = {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in bag.iterdir()}
    proc = subprocess.run([str(executable('afm_report')), str(bag)], env=env, cwd=tmp_path,
                          capture_output=True, text=True, timeout=240)
    assert proc.returncode == 0, proc.stderr
    out = tmp_path / 'run.report'
    assert f'report: {out}' in proc.stdout
    for name in (*FILES, METRICS_FILE):
        assert (out / name).stat().st_size > 1000, name
    assert {p.name: hashlib.sha256(p.read_bytes()).hexdigest()
            for p in bag.iterdir()} == before  # the bag is only read
    doc = json.loads((out / METRICS_FILE).read_text())
    # The bag records every integrator step (/plant/substeps): no re-integration needed.
    assert doc['timeline']['source'] == 'record'
    assert doc['recorded_path_slip_count'] is None  # no y_p-only /particle_path in it
    # The same scenario in-process gives the same stick-slip (the nodes are deterministic,
    # and the bag holds the very sub-steps).
    cfg = load_config()
    record = run_embedded(cfg)
    ref = write_report(record, cfg, tmp_path / 'embedded').stick_slip
    got = doc['stick_slip']
    assert got['slip_count'] == ref['slip_count']
    assert got['stuck_fraction'] == pytest.approx(ref['stuck_fraction'], rel=1e-12)
    assert got['mean_slip_size'] == pytest.approx(ref['mean_slip_size'], rel=1e-12)
    # From a source tree too; errors are one line.
    bad = subprocess.run([sys.executable, '-m', 'afm_ros.report.cli',
                          str(tmp_path / 'nope')], env=env, cwd=REPO_ROOT,
                         capture_output=True, text=True, timeout=120)
    assert bad.returncode == 1 and bad.stderr.startswith('error: ')
    assert 'Traceback' not in bad.stderr


def write_synthetic_bag(path: Path, config) -> None:
    """
    Write a bag as the launcher would, with the staircase on /plant/substeps.

    The run of :func:`synthetic_record` (the tip still at the stage position Y, the
    particle on the staircase, every period's steps kept); recorded separation 1 nm
    before CONTACT and H_REST from then on. Not a run of the plant, so the report must
    measure what was recorded.
    """
    from geometry_msgs.msg import PointStamped, TwistStamped, WrenchStamped
    from rclpy.serialization import serialize_message
    from sensor_msgs.msg import JointState

    from afm_ros.bag.writer import BagWriter
    from afm_ros.nodes.convert import stamp, substeps_msg
    from afm_ros.topics import channel_names

    h_set = config.plant.geometry.set_height
    rec, y_stage = synthetic_record(config)
    raw = json.loads(json.dumps(dict(config.raw)))  # plain containers for YAML
    run_config = {'parameters': {'/**': {'ros__parameters': raw}}}
    types = {'/tip_state': 'sensor_msgs/msg/JointState',
             '/particle_state': 'sensor_msgs/msg/JointState',
             '/interaction': 'sensor_msgs/msg/JointState',
             '/piezo_force': 'geometry_msgs/msg/WrenchStamped',
             '/stage_velocity': 'geometry_msgs/msg/TwistStamped',
             '/height_setpoint': 'geometry_msgs/msg/PointStamped',
             '/plant/substeps': 'sensor_msgs/msg/PointCloud2'}
    with BagWriter(path, config=run_config) as bag:
        for name, kind in types.items():
            bag.add_topic(name, kind)
        for k in range(N_TICKS + 1):
            t_ns = int(round(k * PERIOD * 1e9))
            y_k = float(staircase(np.array([k * PERIOD]))[0])
            msgs = {}
            tip = JointState(name=['torsion', 'deflection', 'stage'],
                             position=[0.0, 0.0, y_stage], velocity=[0.0, 0.0, 0.0])
            part = JointState(name=['particle', 'bristle'], position=[y_k, 0.0],
                              velocity=[0.0, 0.0])
            h = 1e-9 if k * PERIOD < CONTACT else H_REST
            inter = JointState(name=list(channel_names('/interaction')),
                               position=[h, 0.0, 0.0, 0.0, 0.0, h_set, 0.0, 0.0, 0.0, 0.0,
                                         h, h, 0.0, 0.0])
            msgs['/tip_state'], msgs['/particle_state'], msgs['/interaction'] = \
                tip, part, inter
            setpoint = PointStamped()
            setpoint.point.z = h_set
            msgs['/height_setpoint'] = setpoint
            if k < N_TICKS:
                msgs['/piezo_force'] = WrenchStamped()
                msgs['/stage_velocity'] = TwistStamped()
            if k > 0:  # period k-1's steps, stamped t_k
                ts, xs = rec.substeps.period(k - 1)
                msgs['/plant/substeps'] = substeps_msg(t_ns, np.column_stack([ts, xs]))
            for name, msg in msgs.items():
                msg.header.stamp = stamp(t_ns)
                bag.write(name, serialize_message(msg), t_ns, t_ns)


def test_report_measures_a_synthetic_bag(config, tmp_path, capsys):
    bag = tmp_path / 'synthetic'
    write_synthetic_bag(bag, config)
    assert cli.main([str(bag)]) == 0
    captured = capsys.readouterr()
    assert 'warning' not in captured.err  # every step is in the bag: nothing re-integrated
    doc = json.loads((tmp_path / 'synthetic.report' / METRICS_FILE).read_text())
    assert doc['timeline']['source'] == 'record'
    assert doc['recorded_path_slip_count'] is None
    s = doc['stick_slip']
    # The staircase's known answers (as test_staircase_statistics_have_the_known_answers
    # has them in memory), now through the bag and its pure decoding.
    assert s['slip_count'] == N_SLIPS
    assert s['mean_slip_size'] == pytest.approx(STEP, rel=1e-6)
    assert s['slips_per_nm'] == pytest.approx(1.0 / (STEP * 1e9), rel=1e-6)
    assert s['mean_slip_duration'] == pytest.approx(RAMP, rel=1e-6)
    # The steps' geometry is in contact from the start (h = H_REST at rest): contact is
    # the first that lasts a period (metrics.summary_metrics), within period 1.
    contact = doc['summary']['contact_time']
    assert PERIOD <= contact < 2 * PERIOD
    window = N_TICKS * PERIOD - contact
    assert s['stuck_fraction'] == pytest.approx(1.0 - N_SLIPS * RAMP / window, rel=1e-9)
    assert s['motion_onset_time'] == pytest.approx(CONTACT + 0.1e-6, abs=1e-15)
    assert s['motion_onset_separation'] == pytest.approx(H_REST, abs=1e-15)
    _, y_stage = synthetic_record(config)
    dense = np.linspace(contact, N_TICKS * PERIOD, 2_000_001)
    reference = separation(config, staircase(dense), y_stage)
    assert s['mean_separation_contact'] == pytest.approx(reference.mean(), rel=1e-4)


def long_record(config, spool_dir, n_quiet: int = 25_000) -> RunRecord:
    """
    Return a spooled run of ``n_quiet`` quiet periods then the staircase's N_TICKS.

    Only the staircase periods keep their steps; every period has extremes; contact (h =
    H_REST at the ticks, extremes in contact) from tick 10 on.
    """
    short, y_stage = synthetic_record(config)
    rec = RunRecord(spool_dir, block=2048)
    shift = n_quiet * PERIOD
    x = np.zeros(dynamics.N_STATES)
    out = np.zeros(len(dynamics.OUTPUT_NAMES))
    out[dynamics.O_ZA] = config.plant.geometry.set_height
    ext = {'separation_min': H_REST, 'separation_max': H_REST, 'particle_velocity_max': 0.0,
           'normal_force_max': 0.0}
    for k in range(n_quiet + N_TICKS + 1):
        out[dynamics.O_H] = 1e-9 if k < 10 else H_REST
        j = k - n_quiet
        if j >= 0:
            x = np.asarray(short.state[j]).copy()
        rec.add_tick(k * PERIOD, x, y_stage, out, config.plant.geometry.set_height)
        if j == N_TICKS:
            rec.end()
            break
        steps = (None, None) if j < 0 else (short.substep_t[j] + shift, short.substep_x[j])
        rec.add_period(0.0, 0.0, {'K_LQ_1': float(k % 7)}, ext, *steps)
    return rec


def test_report_of_a_long_spooled_run_draws_envelopes_and_a_kept_window(config, tmp_path):
    rec = long_record(config, tmp_path / 'spool')
    assert rec.spooled and rec.nbytes_disk > 25_000 * 250
    report = write_report(rec, config, tmp_path / 'out')
    assert sorted(p.name for p in report.files) == sorted([*FILES, METRICS_FILE])
    for name in FILES:
        data = (tmp_path / 'out' / name).read_bytes()
        assert data[:8] == b'\x89PNG\r\n\x1a\n' and len(data) > 10_000, name
    doc = json.loads((tmp_path / 'out' / METRICS_FILE).read_text())
    assert doc['detail_window']['first_period'] == 25_000
    assert doc['detail_window']['end_period'] == 25_000 + N_TICKS
    assert doc['statistics_from'].startswith('detail window (kept window')
    assert doc['summary']['contact_time'] == pytest.approx(10 * PERIOD)
    # The staircase moves the particle 1 nm away from the tip standing still: h > a0 on
    # the kept steps.
    assert doc['summary']['lost_contact'] is True
    s = doc['stick_slip']
    # The staircase in the kept window: its known slips.
    assert s['slip_count'] == N_SLIPS
    assert s['mean_slip_size'] == pytest.approx(STEP, rel=1e-6)
    assert s['mean_slip_duration'] == pytest.approx(RAMP, rel=1e-6)


def test_envelopes_keep_every_extreme(config, tmp_path, monkeypatch):
    from afm_ros.report import decimate
    from afm_ros.report.decimate import envelopes
    monkeypatch.setattr(decimate, 'CHUNK', 1000)   # columns that span a chunk boundary
    rec = long_record(config, None, n_quiet=5000)
    env = envelopes(rec, ('separation', 'y_p'), columns=100)
    sep = np.asarray(rec.outputs)[:, dynamics.O_H]
    assert len(env['separation'].t) == 100
    assert np.nanmin(env['separation'].lo) == pytest.approx(min(sep.min(), H_REST))
    assert np.nanmax(env['separation'].hi) == pytest.approx(sep.max())
    y = np.asarray(rec.state)[:, dynamics.YP]
    assert np.nanmax(env['y_p'].hi) == y.max() and np.nanmin(env['y_p'].lo) == y.min()
    # Column c covers ticks [c n / 100, (c + 1) n / 100).
    edges = np.linspace(0, len(y), 101).astype(int)
    assert np.array_equal(env['y_p'].hi, [y[a:b].max() for a, b in zip(edges, edges[1:])])
    assert np.array_equal(env['y_p'].t, np.asarray(rec.t)[edges[:-1]])   # each column's start


def test_long_bags_are_spooled_short_ones_are_not(config, tmp_path, monkeypatch):
    from afm_ros import runrecord
    from afm_ros.bag import record as bagrecord

    bag = tmp_path / 'synthetic'
    write_synthetic_bag(bag, config)
    assert not bagrecord.is_long_bag(bag, config)
    # N_TICKS periods: long once the threshold is at or below the bag's length.
    monkeypatch.setattr(runrecord, 'LONG_PERIODS', N_TICKS)
    assert bagrecord.is_long_bag(bag, config)
    monkeypatch.setattr(runrecord, 'LONG_PERIODS', N_TICKS + 1)
    assert not bagrecord.is_long_bag(bag, config)

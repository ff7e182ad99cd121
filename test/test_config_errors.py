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
Bad configuration gets one clean error naming the file or key (issue 16, items 9-11, 14).

The launcher's validation accepts exactly what the nodes' rcl parser reads. The reference
for "what a node reads" is rcl itself: rclpy parses the same file as a node's
``--params-file`` would.
"""
import copy
import math
from pathlib import Path
import subprocess

import pytest
import rclpy
from rclpy.node import Node
from rosutil import executable, REPO_ROOT, ros_test_env, run_domain
import yaml

from afm_ros import config as config_module
from afm_ros.config import load_config, read_parameters_file
from afm_ros.paramfile import ros_scalar
from afm_ros.params import ParameterError
from afm_ros.scenario import MAX_STAMP_NS

SHIPPED = REPO_ROOT / 'config' / 'default.yaml'
DOMAIN = 86


def _write(tmp_path: Path, text: str, name: str = 'params.yaml') -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def _shipped_with(old: str, new: str) -> str:
    text = SHIPPED.read_text()
    assert text.count(old) == 1, old
    return text.replace(old, new)


def _rcl_reads(path: Path, domain: int = DOMAIN) -> dict:
    """Return the parameters rcl reads from ``path`` (as a node's --params-file)."""
    context = rclpy.Context()
    rclpy.init(args=['probe', '--ros-args', '--params-file', str(path)], context=context,
               domain_id=run_domain(domain))
    try:
        node = Node('probe', context=context,
                    automatically_declare_parameters_from_overrides=True)
        got = {name: p.value for name, p in node.get_parameters_by_prefix('').items()}
        node.destroy_node()
        return got
    finally:
        rclpy.shutdown(context=context)


# --- 16.9: a file that is not text --------------------------------------------------


def test_a_binary_parameters_file_is_an_error_naming_it(tmp_path):
    path = tmp_path / 'binary.yaml'
    path.write_bytes(b'/**:\n  ros__parameters: {}\n\xd0\x00\xff')
    with pytest.raises(ParameterError, match=rf'^{path}: not a parameters file \(not UTF-8'):
        read_parameters_file(path)


@pytest.mark.ros
def test_workcell_with_a_binary_params_file_exits_2_naming_it(tmp_path):
    proc = subprocess.run([str(executable('workcell')), '--params', '/bin/true', '--bag-dir',
                           str(tmp_path), '--quiet'], env=ros_test_env(DOMAIN),
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2, proc.stderr
    assert '/bin/true: not a parameters file (not UTF-8 text' in proc.stderr
    assert 'Traceback' not in proc.stderr
    assert list(tmp_path.iterdir()) == []  # nothing started, nothing written


# --- 16.10: an integer in a list of doubles -------------------------------------------


@pytest.mark.ros
def test_an_integer_in_a_double_list_is_refused_by_rcl_and_named_here(tmp_path):
    path = _write(tmp_path, _shipped_with('segment_velocities: [5.0e-5, 5.0e-5]',
                                          'segment_velocities: [5.0e-5, 0]'))
    with pytest.raises(ParameterError, match=r'^scenario\.segment_velocities\[1\]: the '
                       r'integer 0 in a list of doubles.*write 0\.0'):
        load_config(path)
    # What the nodes would do with the file: rcl refuses it.
    with pytest.raises(Exception, match='Sequence should be of same type'):
        _rcl_reads(path)


@pytest.mark.ros
def test_all_integer_list_and_integer_scalar_in_double_fields_agree_with_rcl(tmp_path):
    # rcl reads [1, 1, 1] as an integer array and 2330 as an integer; both are accepted
    # here (converted), and a node gets the same numbers (nodes/parameters.py declares
    # them as doubles).
    text = _shipped_with('density: 2330.0 ', 'density: 2330 ')
    text = text.replace('q1: [1.0e-4, 1.0, 1.0e-4]   # Q1 on the scaled x1 = [theta, e_z, '
                        'theta_dot]\n        r1: 25.0                    # R1 on the scaled '
                        'x2 = z_dot\n        switching_gain', 'q1: [1, 1, 1]\n        r1: 25.0'
                        '\n        switching_gain', 1)
    path = _write(tmp_path, text)
    config = load_config(path)
    assert config.controller.gains['smc'].q1 == (1.0, 1.0, 1.0)
    assert config.plant.cantilever.density == 2330.0
    got = _rcl_reads(path)
    assert list(got['controller.smc.q1']) == [1, 1, 1]
    assert got['plant.cantilever.density'] == 2330 and type(got['plant.cantilever.density']) \
        is int


# --- 16.11: tick stamps that collide or overflow --------------------------------------


def _scenario(period: float, durations: list[float]) -> dict:
    raw = copy.deepcopy(read_parameters_file(SHIPPED))
    n = len(durations)
    raw['scenario'] = {'control_period': period, 'segment_names': [f's{i}' for i in range(n)],
                       'segment_durations': durations, 'segment_velocities': [0.0] * n,
                       'segment_set_heights': [7.68e-8] * n}
    return raw


@pytest.mark.parametrize('period', [1.0e-10, 5.0e-10, 1.5e-9, 2.5e-7 + 1e-12])
def test_a_period_that_is_not_whole_nanoseconds_is_rejected(period):
    with pytest.raises(ParameterError, match=r'^scenario\.control_period: .* not a whole '
                       r'number of nanoseconds'):
        config_module.from_parameters(_scenario(period, [period * 10]))


@pytest.mark.parametrize('period', [1.0e-9, 3.0e-9, 2.5e-7, 1.0e-6, 1.3e-5, 1.0e-3, 0.1])
def test_accepted_periods_stamp_every_tick_at_distinct_whole_multiples(period):
    sc = config_module.from_parameters(_scenario(period, [period * 1000])).scenario
    ns = round(period * 1e9)
    # The reference: tick k at exactly k * period_ns (integer arithmetic).
    assert [sc.tick_time_ns(k) for k in range(sc.n_ticks + 1)] == \
        [k * ns for k in range(sc.n_ticks + 1)]


def test_before_the_fix_1e_10_stamps_collided():
    # The case of issue 16.11, computed as the nodes stamp ticks: five ticks at 0 ns.
    assert [int(round(k * 1.0e-10 * 1e9)) for k in range(5)] == [0, 0, 0, 0, 0]


def test_a_scenario_whose_stamps_leave_double_precision_is_rejected():
    period = 1.0e-3
    limit = MAX_STAMP_NS * 1e-9  # 2**53 ns, about 104 days
    longest = math.floor(limit / period) * period - period
    assert config_module.from_parameters(_scenario(period, [longest])).scenario.n_ticks == \
        round(longest / period)
    for durations in ([longest + 2 * period], [longest, longest], [1.0e300, 1.0e300]):
        with pytest.raises(ParameterError, match=r'^scenario\.segment_durations: .* must '
                           r'end before 9\.0072e\+06 s'):
            config_module.from_parameters(_scenario(period, durations))


def test_integers_that_do_not_fit_a_ros_parameter_are_rejected():
    raw = copy.deepcopy(read_parameters_file(SHIPPED))
    raw['plant']['integrator']['max_steps'] = 2 ** 63
    with pytest.raises(ParameterError, match=r'^plant\.integrator\.max_steps: .*\(64 bits\)'):
        config_module.from_parameters(raw)
    raw['plant']['integrator']['max_steps'] = 2 ** 63 - 1
    assert config_module.from_parameters(raw).plant.integrator.max_steps == 2 ** 63 - 1


@pytest.mark.parametrize('key', ['watchdog_timeout', 'startup_timeout'])
def test_timeouts_that_overflow_a_wait_are_rejected(key):
    raw = copy.deepcopy(read_parameters_file(SHIPPED))
    raw['workcell'][key] = 1.0e300  # threading and rclpy waits raise OverflowError
    with pytest.raises(ParameterError, match=rf'^workcell\.{key}: must be <= 1e\+09 s'):
        config_module.from_parameters(raw)


@pytest.mark.parametrize('key, value, why', [
    ('stream_stride', 0, 'must be > 0, got 0'), ('stream_stride', -1, 'must be > 0, got -1'),
    ('stream_stride', 1.5, 'expected an integer, got 1.5'),
    ('stream_stride', '10', "expected an integer, got '10'"),
    ('stream_stride', True, 'expected an integer, got True'),
    ('record_lead', -1, 'must be >= 0, got -1'),
    ('record_lead', 1000, r"must be <= 999 messages \(below the writers' history"),
    ('record_lead', 1.5, 'expected an integer, got 1.5'),
    ('record_lead', '200', "expected an integer, got '200'"),
    ('record_lead', True, 'expected an integer, got True')])
def test_a_bad_integer_workcell_parameter_is_rejected_naming_the_key(key, value, why):
    raw = copy.deepcopy(read_parameters_file(SHIPPED))
    raw['workcell'][key] = value
    with pytest.raises(ParameterError, match=rf'^workcell\.{key}: {why}'):
        config_module.from_parameters(raw)


def test_a_bad_stream_stride_in_the_file_is_rejected_naming_the_key(tmp_path):
    path = _write(tmp_path, _shipped_with('stream_stride: 1 ', 'stream_stride: ten '))
    with pytest.raises(ParameterError, match=r'^workcell\.stream_stride: expected an '
                       r'integer, got .ten.'):
        load_config(path)
    path = _write(tmp_path, _shipped_with('stream_stride: 1 ', 'stream_stride: 10 '))
    assert load_config(path).workcell.stream_stride == 10


def test_a_bad_record_lead_in_the_file_is_rejected_naming_the_key(tmp_path):
    path = _write(tmp_path, _shipped_with('record_lead: 200 ', 'record_lead: lots '))
    with pytest.raises(ParameterError, match=r'^workcell\.record_lead: expected an '
                       r'integer, got .lots.'):
        load_config(path)
    for lead in (0, 999):
        path = _write(tmp_path, _shipped_with('record_lead: 200 ', f'record_lead: {lead} '))
        assert load_config(path).workcell.record_lead == lead


# --- 16.14: numbers spelled as rcl reads them -----------------------------------------


def test_both_spellings_of_an_exponent_give_the_same_configuration(tmp_path):
    plain = load_config(SHIPPED)
    short = _write(tmp_path, _shipped_with('control_period: 1.0e-6', 'control_period: 1e-6')
                   .replace('tip_inertia: 23.4e-22', 'tip_inertia: 2.34E-21'))
    config = load_config(short)
    assert config.scenario.control_period == 1e-6 == plain.scenario.control_period
    assert config.plant == plain.plant and config.scenario == plain.scenario


#: Plain scalars and what rcl_yaml_param_parser made of each (measured in this venv).
RCL_SCALARS = ['1e-6', '1E6', '.5', '5.', '+1', '-1e+3', '0x10', '010', '08', '00', 'inf',
               '-inf', 'nan', '.inf', 'infinity', '0x1p3', '1_000', '1:20', '0o10', '0b11',
               '1e400', '1e-400', '9223372036854775808', 'yes', 'On', 'n', 'Y', 'tRUE',
               'null', '~', 'standard', '2e']


@pytest.mark.ros
def test_scalars_are_typed_as_rcl_types_them(tmp_path):
    text = '/**:\n  ros__parameters:\n' + ''.join(
        f'    p{i}: {v}\n' for i, v in enumerate(RCL_SCALARS))
    got = _rcl_reads(_write(tmp_path, text), DOMAIN + 1)
    for i, text_value in enumerate(RCL_SCALARS):
        ours, theirs = ros_scalar(text_value), got[f'p{i}']
        assert type(ours) is type(theirs), (text_value, ours, theirs)
        assert ours == theirs or (ours != ours and theirs != theirs), (text_value, ours, theirs)


# --- other holes of the same family ---------------------------------------------------


def test_a_key_given_twice_is_an_error_naming_it_and_the_line(tmp_path):
    text = _shipped_with('        width: 48.0e-6              # m\n',
                         '        width: 48.0e-6\n        width: 1.0\n')
    line = text.splitlines().index('        width: 1.0') + 1
    path = _write(tmp_path, text)
    with pytest.raises(ParameterError, match=rf"^{path}: not valid YAML: key 'width' given "
                       rf'twice in one mapping\n\s+in "{path}", line {line}, column 9'):
        read_parameters_file(path)


@pytest.mark.parametrize('spelling', ['.nan', 'nan', 'NaN', '.inf', '-inf'])
def test_non_finite_numbers_in_yaml_are_rejected_naming_the_key(tmp_path, spelling):
    path = _write(tmp_path, _shipped_with('radius: 25.0e-9', f'radius: {spelling}'))
    with pytest.raises(ParameterError, match=r'^plant\.tip\.radius: must be finite'):
        load_config(path)


def test_a_negative_radius_is_rejected_naming_the_key(tmp_path):
    path = _write(tmp_path, _shipped_with('radius: 150.0e-9', 'radius: -150.0e-9'))
    with pytest.raises(ParameterError, match=r'^plant\.particle\.radius: must be > 0, got '
                       r'-1\.5e-07 m'):
        load_config(path)


def test_a_missing_file_a_folder_or_a_device_is_an_error_naming_it():
    with pytest.raises(ParameterError, match=r'^parameters file not found: /nonexistent\.yaml$'):
        read_parameters_file('/nonexistent.yaml')
    for path in ('/tmp', '/dev/zero'):  # /dev/zero would be read for ever
        with pytest.raises(ParameterError, match=rf'^{path}: not a parameters file \(a folder '
                           r'or device'):
            read_parameters_file(path)


def test_a_misspelled_key_in_a_scenario_overlay_names_the_key_and_the_file(
        tmp_path, monkeypatch):
    overlay = _write(tmp_path, '/**:\n  ros__parameters:\n    scenario:\n'
                     '      segment_duration: [1.0e-5, 1.0e-5]\n', 'typo.yaml')

    def dirs(sub: str = '') -> list[Path]:
        return [tmp_path] if sub == 'scenarios' else [REPO_ROOT / 'config']
    monkeypatch.setattr(config_module, 'shipped_config_dirs', dirs)
    with pytest.raises(ParameterError, match=rf'^unknown parameter scenario\.segment_duration '
                       rf'.*\(set in {overlay}\)$'):
        load_config(SHIPPED, 'typo')


@pytest.mark.ros
def test_a_written_parameters_file_reads_back_alike_in_rcl_and_here(tmp_path):
    raw = read_parameters_file(SHIPPED)
    # Strings rcl would type otherwise if left unquoted: a boolean, doubles.
    raw['scenario']['segment_names'] = ['n', 'inf']
    raw['controller']['smc']['design'] = 'reduced'
    path = _write(tmp_path, config_module.parameters_document(raw))
    assert read_parameters_file(path) == raw
    got = _rcl_reads(path, DOMAIN + 2)
    assert list(got['scenario.segment_names']) == ['n', 'inf']
    flat = config_module.flatten(raw)
    for key, value in flat.items():
        theirs = list(got[key]) if isinstance(value, list) else got[key]
        assert theirs == value and type(theirs) is type(value), (key, theirs, value)
    # What yaml.safe_dump writes (as the launcher's params.yaml did): rcl reads n as false.
    plain = _write(tmp_path, yaml.safe_dump({'/**': {'ros__parameters': raw}}), 'plain.yaml')
    with pytest.raises(Exception, match='Sequence should be of same type'):
        _rcl_reads(plain, DOMAIN + 2)


def _workcell(tmp_path: Path, domain: int, name: str, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([str(executable('workcell')), '--bag-dir', str(tmp_path / 'bags'),
                           '--name', name, '--quiet', *args], env=ros_test_env(domain),
                          cwd=REPO_ROOT, capture_output=True, text=True, timeout=300)


@pytest.mark.ros
def test_the_workcell_runs_a_file_with_exponents_and_rejects_a_mixed_list(tmp_path):
    # The launcher and every node agree on both files (16.10, 16.14).
    short = _write(tmp_path, _shipped_with('control_period: 1.0e-6', 'control_period: 1e-6'),
                   'short.yaml')
    proc = _workcell(tmp_path, DOMAIN + 3, 'short', '--params', str(short), '--no-record')
    assert proc.returncode == 0, proc.stdout + proc.stderr
    mixed = _write(tmp_path, _shipped_with('segment_velocities: [5.0e-5, 5.0e-5]',
                                           'segment_velocities: [5.0e-5, 0]'), 'mixed.yaml')
    proc = _workcell(tmp_path, DOMAIN + 3, 'mixed', '--params', str(mixed))
    assert proc.returncode == 2
    assert 'scenario.segment_velocities[1]: the integer 0 in a list of doubles' in proc.stderr
    assert 'Traceback' not in proc.stderr and not (tmp_path / 'bags' / 'mixed').exists()


@pytest.mark.ros
def test_dotted_names_are_parameters_as_rcl_names_them(tmp_path):
    # An overlay may write `plant.tip.radius: 2.0e-8`: one parameter for rcl, and here.
    text = SHIPPED.read_text() + '/**:\n  ros__parameters:\n    plant.tip.radius: 2.0e-8\n'
    text = text.replace('/**:\n  ros__parameters:\n    plant:', 'plant_node:\n  '
                        'ros__parameters:\n    plant:', 1)
    path = _write(tmp_path, text)
    assert load_config(path).plant.tip.radius == 2.0e-8
    assert _rcl_reads(path, DOMAIN + 4)['plant.tip.radius'] == 2.0e-8


def test_one_name_twice_in_a_section_is_an_error_naming_it(tmp_path):
    path = _write(tmp_path, _shipped_with('    scenario:\n', '    scenario.control_period: '
                                          '2.0e-6\n    scenario:\n'))
    with pytest.raises(ParameterError, match=rf'^{path}: parameter scenario\.control_period '
                       r'given twice$'):
        read_parameters_file(path)
    path = _write(tmp_path, '/**:\n  ros__parameters:\n    plant: 1.0\n    plant.tip: 2.0\n')
    with pytest.raises(ParameterError, match=rf'^{path}: plant is both a value and a group'):
        read_parameters_file(path)


def test_ros_parameters_that_are_not_a_mapping_are_an_error_naming_the_file(tmp_path):
    path = _write(tmp_path, '/**:\n  ros__parameters: [1, 2]\n')
    with pytest.raises(ParameterError, match=rf"^{path}: ros__parameters of section '/\*\*' "
                       r'must be a mapping'):
        read_parameters_file(path)

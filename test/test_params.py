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
Every bad parameter is rejected, with a message that names it.

The validation is the one every node and the launcher run
(``afm_ros.config.from_parameters`` and ``read_parameters_file``).

Each case edits one value of a copy of the shipped ``config/default.yaml``; the unedited
copy must pass, so each rejection is caused by the edit alone.
"""
import copy
import math

import pytest
import yaml

from afm_ros.config import default_config_path, from_parameters, load_config, read_parameters_file
from afm_ros.params import ParameterError


@pytest.fixture(scope='module')
def shipped():
    return read_parameters_file(default_config_path())


def _edited(shipped, dotted, value):
    raw = copy.deepcopy(shipped)
    *path, last = dotted.split('.')
    node = raw
    for key in path:
        node = node[key]
    if value is _DELETE:
        del node[last]
    else:
        node[last] = value
    return raw


_DELETE = object()


def _rejected(raw, pattern):
    with pytest.raises(ParameterError, match=pattern):
        from_parameters(raw)


def test_shipped_config_is_valid(shipped):
    config = from_parameters(copy.deepcopy(shipped))
    assert config.plant.cantilever.length == 225e-6
    assert load_config().plant == config.plant


@pytest.mark.parametrize('dotted', ['plant.cantilever.thikness', 'plant.tip.mass',
                                    'plant.options.friction', 'scenario.period',
                                    'workcell.timeout'])
def test_unknown_key(shipped, dotted):
    _rejected(_edited(shipped, dotted, 1.0), rf'unknown parameter {dotted}\b')


def test_unknown_group(shipped):
    raw = copy.deepcopy(shipped)
    raw['plnt'] = raw.pop('plant')
    _rejected(raw, "unknown parameter group 'plnt'")


@pytest.mark.parametrize('dotted', ['plant.tip.radius', 'plant.friction.static_force',
                                    'plant.geometry.initial_gap', 'plant.options.jkr_feedback',
                                    'scenario.control_period'])
def test_missing_key(shipped, dotted):
    _rejected(_edited(shipped, dotted, _DELETE), rf'missing parameter {dotted}$')


@pytest.mark.parametrize('value', [math.nan, math.inf, -math.inf])
@pytest.mark.parametrize('dotted', ['plant.cantilever.length', 'plant.interaction.hamaker_tp',
                                    'plant.cantilever.damping_ratio_z',
                                    'plant.friction.viscous_damping'])
def test_non_finite(shipped, dotted, value):
    _rejected(_edited(shipped, dotted, value), rf'^{dotted}: must be finite')


LENGTHS = ['plant.cantilever.thickness', 'plant.cantilever.width', 'plant.cantilever.length',
           'plant.cantilever.tip_height', 'plant.tip.radius', 'plant.particle.radius',
           'plant.interaction.interatomic_distance', 'plant.geometry.set_height']
MASSES = ['plant.cantilever.density', 'plant.cantilever.tip_mass',
          'plant.cantilever.tip_inertia', 'plant.particle.density']
MODULI = ['plant.cantilever.youngs_modulus', 'plant.tip.youngs_modulus',
          'plant.particle.youngs_modulus', 'plant.substrate.youngs_modulus']
STIFFNESSES = ['plant.friction.bristle_stiffness']


@pytest.mark.parametrize('value', [0.0, -1e-9])
@pytest.mark.parametrize('dotted', LENGTHS + MASSES + MODULI + STIFFNESSES)
def test_non_positive(shipped, dotted, value):
    _rejected(_edited(shipped, dotted, value), rf'^{dotted}: must be > 0')


@pytest.mark.parametrize('value', [-1.0, -1.5, 0.5, 0.6])
@pytest.mark.parametrize('dotted', ['plant.cantilever.poisson_ratio',
                                    'plant.tip.poisson_ratio', 'plant.particle.poisson_ratio',
                                    'plant.substrate.poisson_ratio'])
def test_poisson_ratio_outside_its_range(shipped, dotted, value):
    _rejected(_edited(shipped, dotted, value), rf'^{dotted}: must lie in \(-1, 0.5\)')


@pytest.mark.parametrize('value', [-0.99, 0.0, 0.49])
def test_poisson_ratio_inside_its_range_is_accepted(shipped, value):
    config = from_parameters(_edited(shipped, 'plant.particle.poisson_ratio', value))
    assert config.plant.particle.poisson_ratio == value


@pytest.mark.parametrize('gap', [0.0, -1e-9, -30e-9])
def test_initial_overlap_of_tip_and_particle(shipped, gap):
    # D_set is derived from the gap h0 (item 3): h0 <= 0 is the overlap (the literal
    # Table 1 D_set = 133.4 nm would start 22.8 nm inside the particle).
    _rejected(_edited(shipped, 'plant.geometry.initial_gap', gap),
              r'^plant.geometry.initial_gap: must be > 0')


def test_tip_apex_inside_the_substrate(shipped):
    _rejected(_edited(shipped, 'plant.geometry.set_height', 20e-9),
              r'^plant.geometry.set_height: .* into the substrate')


def test_set_height_from_which_the_gap_cannot_be_reached(shipped):
    _rejected(_edited(shipped, 'plant.geometry.set_height', 400e-9),
              r'^plant.geometry: no horizontal distance gives the initial gap')


def test_coulomb_above_static_friction(shipped):
    _rejected(_edited(shipped, 'plant.friction.coulomb_force', 2e-9),
              r'^plant.friction.coulomb_force: must not exceed static_force')


@pytest.mark.parametrize('dotted, value', [
    ('plant.cantilever.youngs_modulus', '169e9'),
    ('plant.tip.radius', '25.0e-9'),
    ('plant.cantilever.length', True),
    ('plant.integrator.max_steps', 2.5),
])
def test_wrong_type(shipped, dotted, value):
    _rejected(_edited(shipped, dotted, value), rf'^{dotted}: expected an? ')


@pytest.mark.parametrize('dotted, value', [
    ('plant.options.modulus_form', 'Standard'),
    ('plant.options.friction_sign', 'coulomb'),
    ('plant.options.contact_height', 'apex'),
])
def test_unknown_option_choice(shipped, dotted, value):
    _rejected(_edited(shipped, dotted, value), rf"^{dotted}: '{value}' is not one of ")


def test_option_flag_must_be_a_boolean(shipped):
    _rejected(_edited(shipped, 'plant.options.jkr_feedback', 'yes'),
              r'^plant.options.jkr_feedback: expected true or false')


def test_unknown_controller(shipped):
    _rejected(_edited(shipped, 'controller.name', 'pdi'), r"unknown controller 'pdi'")


def test_scenario_segments_must_be_whole_periods(shipped):
    _rejected(_edited(shipped, 'scenario.segment_durations', [20.5e-6, 40e-6]),
              r'^scenario.segment_durations\[0\]: .* not a whole number of control periods')


# ---------------------------------------------------------------------------------------
# The parameters file itself


def _write(tmp_path, doc):
    path = tmp_path / 'params.yaml'
    path.write_text(doc if isinstance(doc, str) else yaml.safe_dump(doc))
    return path


def test_misspelled_section(tmp_path, shipped):
    path = _write(tmp_path, {'plant_nod': {'ros__parameters': {'plant': shipped['plant']}}})
    with pytest.raises(ParameterError, match=r"unknown section 'plant_nod'"):
        read_parameters_file(path)


def test_misspelled_ros_parameters(tmp_path, shipped):
    path = _write(tmp_path, {'/**': {'ros_parameters': shipped}})
    with pytest.raises(ParameterError, match=r"section '/\*\*' must hold exactly"):
        read_parameters_file(path)


def test_double_without_a_decimal_point_is_a_double_as_ros_reads_it(tmp_path, shipped):
    # PyYAML's YAML 1.1 reads 1e-6 as the string '1e-6', but rcl (what a node reads the
    # file with) reads a double: the launcher must read it as the nodes do (issue 16.14;
    # test_config_errors.py compares with rcl itself).
    text = default_config_path().read_text().replace('thickness: 1.0e-6',
                                                     'thickness: 1e-6')
    assert 'thickness: 1e-6' in text
    raw = read_parameters_file(_write(tmp_path, text))
    assert raw['plant']['cantilever']['thickness'] == 1e-6
    assert from_parameters(raw).plant == from_parameters(copy.deepcopy(shipped)).plant
    # A quoted number stays a string, for rcl as here, and is rejected naming the key.
    raw = read_parameters_file(_write(tmp_path, text.replace('thickness: 1e-6',
                                                             "thickness: '1e-6'")))
    _rejected(raw, r"^plant.cantilever.thickness: expected a number \[m\], got '1e-6'")


def test_file_errors_name_the_file(tmp_path):
    with pytest.raises(ParameterError, match='parameters file not found'):
        read_parameters_file(tmp_path / 'missing.yaml')
    bad = _write(tmp_path, 'plant: [unclosed\n')
    with pytest.raises(ParameterError, match=rf'{bad}: not valid YAML'):
        read_parameters_file(bad)


def test_substep_policy_keys_default_for_files_without_them(shipped):
    # Bags recorded before the policy store parameter sets without these keys.
    raw = copy.deepcopy(shipped)
    for key in ('substeps', 'substep_auto_ticks', 'substep_windows'):
        del raw['workcell'][key]
    workcell = from_parameters(raw).workcell
    assert (workcell.substeps, workcell.substep_auto_ticks, workcell.substep_windows) == \
        ('auto', 20000, (0.0, 1.0e-4))
    assert workcell == from_parameters(copy.deepcopy(shipped)).workcell  # = the shipped file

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
The 3D scene (afm_ros.scene): frames against hand-computed values and the model's geometry.

References: the apex position of docs/MODEL.md Eqs. 5-6 written out by hand, and
:func:`afm_ros.model.dynamics.interaction` (the plant's own apex and separation);
quaternions against the axis-angle formula and rotation matrices.
"""

import math
from types import SimpleNamespace

import numpy as np
import pytest

from afm_ros import scene
from afm_ros.config import load_config
from afm_ros.model import dynamics
from afm_ros.model.derived import derive

PARAMS = load_config().plant
GEOM = scene.Geometry.from_params(PARAMS)
PACKED = dynamics.pack(PARAMS, derive(PARAMS))


def _state(theta=0.0, z=0.0, stage=0.0, particle=0.0):
    return scene.SceneState(t_ns=1000, theta=theta, z=z, stage=stage, particle=particle)


def test_geometry_of_the_default_parameters():
    # Table 1: H = 12 um, t = 1 um -> H' = 12.5 um; D_set = 161.15 nm (docs/MODEL.md).
    assert GEOM.tip_lever == pytest.approx(12.5e-6, rel=1e-12)
    assert GEOM.d_set == pytest.approx(161.15e-9, rel=1e-4)
    assert (GEOM.tip_radius, GEOM.particle_radius, GEOM.set_height) == (25e-9, 150e-9,
                                                                        7.68e-8)


def test_frames_at_rest_by_hand():
    chain = scene.frames(GEOM, _state())
    assert [(f.parent, f.child) for f in chain] == [
        ('substrate', 'stage'), ('stage', 'cantilever_base'),
        ('cantilever_base', 'tip_apex'), ('substrate', 'particle')]
    apex, rot = scene.in_substrate(chain, 'tip_apex')
    # At rest the apex centre is at the set height above the origin (the frame's definition).
    assert apex == pytest.approx((0.0, 0.0, 7.68e-8), abs=1e-21)
    assert rot == (0.0, 0.0, 0.0, 1.0)
    base, _ = scene.in_substrate(chain, 'cantilever_base')
    assert base == pytest.approx((0.0, 0.0, 7.68e-8 + 12.5e-6), abs=1e-20)
    particle, _ = scene.in_substrate(chain, 'particle')
    assert particle == pytest.approx((0.0, GEOM.d_set, 150e-9), abs=1e-21)
    # The initial gap h0 = 2 nm between the spheres (item 3).
    gap = math.dist(apex, particle) - 25e-9 - 150e-9
    assert gap == pytest.approx(2e-9, rel=1e-9)
    assert scene.static_frames(GEOM) == [scene.Frame(
        'substrate', 'particle_initial', (0.0, GEOM.d_set, 150e-9), scene.IDENTITY)]


def test_torsion_moves_the_apex_as_eq_6():
    # theta = 0.01 rad, z = 3 nm, stage 2 nm: y_a = y_c - H' sin(theta),
    # z_a = h_set + z + H' (1 - cos(theta)), written out by hand.
    theta, z, yc = 0.01, 3e-9, 2e-9
    apex, rot = scene.in_substrate(scene.frames(GEOM, _state(theta, z, yc)), 'tip_apex')
    hp = 12.5e-6
    assert apex[1] == pytest.approx(yc - hp * math.sin(theta), rel=1e-12)
    assert apex[2] == pytest.approx(7.68e-8 + z + hp * (1 - math.cos(theta)), rel=1e-12)
    assert apex[0] == 0.0
    # The axis-angle quaternion of -theta about +x.
    assert rot == pytest.approx((-math.sin(theta / 2), 0.0, 0.0, math.cos(theta / 2)),
                                abs=1e-15)


@pytest.mark.parametrize('seed', range(5))
def test_frames_agree_with_the_plant_geometry(seed):
    # The plant's own apex position and separation (dynamics.interaction) at random states.
    rng = np.random.default_rng(seed)
    x = np.zeros(dynamics.N_STATES)
    x[dynamics.THETA] = rng.uniform(-2e-3, 2e-3)
    x[dynamics.Z] = rng.uniform(-5e-9, 5e-9)
    x[dynamics.YP] = rng.uniform(0.0, 5e-9)
    yc = rng.uniform(0.0, 5e-9)
    out = dynamics.interaction(x, yc, PACKED)
    chain = scene.frames(GEOM, _state(x[dynamics.THETA], x[dynamics.Z], yc, x[dynamics.YP]))
    apex, _ = scene.in_substrate(chain, 'tip_apex')
    particle, _ = scene.in_substrate(chain, 'particle')
    assert apex[1] == pytest.approx(out[dynamics.O_YA], rel=1e-12, abs=1e-22)
    assert apex[2] == pytest.approx(out[dynamics.O_ZA], rel=1e-12)
    separation = math.dist(apex, particle) - GEOM.tip_radius - GEOM.particle_radius
    assert separation == pytest.approx(out[dynamics.O_H], rel=1e-7, abs=1e-18)


def test_rotate_matches_the_rotation_matrix():
    rng = np.random.default_rng(7)
    for _ in range(5):
        axis = rng.normal(size=3)
        axis /= np.linalg.norm(axis)
        angle = rng.uniform(-3, 3)
        q = (*(axis * math.sin(angle / 2)), math.cos(angle / 2))
        v = tuple(rng.normal(size=3))
        # Rodrigues' formula.
        k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]],
                      [-axis[1], axis[0], 0]])
        r = np.eye(3) + math.sin(angle) * k + (1 - math.cos(angle)) * k @ k
        assert scene.rotate(q, v) == pytest.approx(tuple(r @ v), abs=1e-12)


def test_shapes_are_drawn_at_one_scale():
    theta, z, yc, yp = 1e-3, 2e-9, 3e-9, 1e-9
    s = _state(theta, z, yc, yp)
    drawn = {shape.name: shape for shape in scene.shapes(GEOM, s, label='x')}
    assert sorted(drawn) == sorted(scene.MARKER_IDS)
    chain = scene.frames(GEOM, s)
    k = scene.DRAW_SCALE
    for name in ('particle', 'tip_apex'):
        position, _ = scene.in_substrate(chain, name)
        assert drawn[name].position == pytest.approx(tuple(k * v for v in position))
    # 1 nm drawn as 1 cm; the 150 nm particle as a 3 m ball, the 25 nm apex as 0.5 m.
    assert k * 1e-9 == pytest.approx(0.01)
    assert drawn['particle'].scale == pytest.approx((3.0, 3.0, 3.0))
    assert drawn['tip_apex'].scale == pytest.approx((0.5, 0.5, 0.5))
    # The shank joins the apex to c, along the twisted tip axis, H' long.
    apex = np.array(drawn['tip_apex'].position)
    base = k * np.array(scene.in_substrate(chain, 'cantilever_base')[0])
    shank = drawn['tip_shank']
    assert shank.position == pytest.approx(tuple((apex + base) / 2))
    assert shank.scale[2] == pytest.approx(k * 12.5e-6)
    axis = np.array(scene.rotate(shank.rotation, (0.0, 0.0, 1.0)))
    assert axis == pytest.approx((base - apex) / np.linalg.norm(base - apex), abs=1e-12)
    # The cantilever's free end holds c: the box's near face centre, t/2 below its centre.
    beam = drawn['cantilever']
    end = np.array(beam.position) + np.array(scene.rotate(
        beam.rotation, (k * 225e-6 / 2, 0.0, -k * 1e-6 / 2)))
    assert end == pytest.approx(base, abs=1e-9)
    # The substrate's top face is the plane z = 0 and lies under both bodies.
    slab = drawn['substrate']
    assert slab.position[2] + slab.scale[2] / 2 == pytest.approx(0.0, abs=1e-12)
    assert abs(slab.position[1] - drawn['particle'].position[1]) < slab.scale[1] / 2
    assert drawn['label'].text == 'x'
    assert 'label' not in {sh.name for sh in scene.shapes(GEOM, s)}


def test_state_from_messages_reads_by_name():
    stamp = SimpleNamespace(sec=2, nanosec=5)
    # Channels in another order, plus an extra one: read by name, not by position.
    tip = SimpleNamespace(header=SimpleNamespace(stamp=stamp),
                          name=['stage', 'extra', 'deflection', 'torsion'],
                          position=[3e-9, 9.0, 2e-9, 1e-3])
    particle = SimpleNamespace(name=['bristle', 'particle'], position=[1e-12, 4e-9])
    s = scene.state_from_messages(tip, particle, delta_ps=0.5e-9)
    assert s == scene.SceneState(t_ns=2_000_000_005, theta=1e-3, z=2e-9, stage=3e-9,
                                 particle=4e-9, delta_ps=0.5e-9)
    assert scene.in_substrate(scene.frames(GEOM, s), 'particle')[0][2] == pytest.approx(
        149.5e-9)


def test_label_text():
    s = _state(particle=1.234e-9)
    assert scene.label_text(s, -0.05e-9, 3.2e-9) == (
        't 1.00 us  y_p 1.234 nm  h -0.050 nm  F 3.20 nN')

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
The workcell as a 3D scene: coordinate frames and marker shapes from the plant's state.

Pure (no ROS imports): :mod:`afm_ros.nodes.viz_node` turns the values into
``tf2_msgs``/``visualization_msgs`` messages and :mod:`afm_ros.nodes.live_node` into
Foxglove schemas.

Frames (REP-103: metres, right-handed, z up; y is the push direction, x the cantilever's
long axis). ``substrate`` is the fixed frame, its origin on the substrate surface below the
initial apex (the frame of ``/particle_pose``, :mod:`afm_ros.topics`). The geometry is
docs/MODEL.md's (Eqs. 5, 6, 10, 12):

- ``stage``: the stage-driven clamp, at ``(0, y_c, h_set + H')``: where the cantilever end
  c sits undeflected (``h_set`` the set height, ``H' = H + t/2``, Eq. 10).
- ``cantilever_base``: the end c, child of ``stage``, translated by the deflection z (up)
  and twisted by the torsion theta about x. The model's theta moves the apex to
  ``y_c - H' sin(theta)`` (Eq. 6), i.e. a rotation by ``-theta`` about +x.
- ``tip_apex``: the centre of the apex sphere, ``(0, 0, -H')`` in ``cantilever_base``;
  it lands at ``(0, y_a, z_a)`` of Eqs. 5-6.
- ``particle``: the particle centre, ``(0, D_set + y_p, R_p - delta_ps)`` in
  ``substrate`` (delta_ps, the JKR depth in the substrate, only with ``jkr_feedback``).
- ``particle_initial`` (static): where the particle centre starts, ``(0, D_set, R_p)``.

Markers are a drawing, not a measurement: the scene spans a micrometre and moves by
nanometres, below what RViz's or Foxglove's camera resolves (their near planes sit at
about a centimetre). Every marker coordinate and size is therefore multiplied by
:data:`DRAW_SCALE` = 1e7: a nanometre is drawn as a centimetre, the 150 nm particle as a
3 m ball, the 2 nm initial gap as 2 cm. The scale is the same along every axis and for
every body, so contacts and gaps are drawn as they are (a motion exaggeration on its own
would draw the tip inside the particle). The frames stay in true metres; the markers
(frame ``substrate``) therefore coincide with them only at the origin.
"""
from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Any

from afm_ros import messages
from afm_ros.model.derived import derive
from afm_ros.model.params import PlantParams
from afm_ros.topics import channel_names, FRAME_ID

#: Drawn metres per true metre of every marker (1 nm -> 1 cm; see the module docstring).
DRAW_SCALE = 1e7
#: Drawn thickness of the substrate slab and its half-width beyond the bodies [true m].
SUBSTRATE_THICKNESS = 20e-9
SUBSTRATE_MARGIN = 300e-9
#: Marker ids, stable over a run (a marker with the same namespace and id is replaced).
MARKER_IDS = {'substrate': 0, 'particle': 1, 'tip_apex': 2, 'tip_shank': 3,
              'cantilever': 4, 'label': 5}
#: RGBA colours (0..1).
COLORS = {'substrate': (0.55, 0.55, 0.6, 1.0), 'particle': (0.85, 0.65, 0.15, 1.0),
          'tip_apex': (0.2, 0.45, 0.85, 1.0), 'tip_shank': (0.2, 0.45, 0.85, 0.6),
          'cantilever': (0.6, 0.65, 0.75, 0.8), 'label': (1.0, 1.0, 1.0, 1.0)}
#: Drawn height of the label text [drawn m].
LABEL_HEIGHT = 0.2

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]  # x, y, z, w (ROS order)
IDENTITY: Quat = (0.0, 0.0, 0.0, 1.0)


@dataclass(frozen=True)
class Geometry:
    """The dimensions the scene needs, in metres (from the plant parameters)."""

    tip_lever: float        #: H' = H + t/2, end c to apex centre (Eq. 10)
    set_height: float       #: h_set, apex centre height at rest
    d_set: float            #: initial horizontal apex-particle centre distance (item 3)
    tip_radius: float       #: R_t
    particle_radius: float  #: R_p
    length: float           #: cantilever L
    width: float            #: cantilever w
    thickness: float        #: cantilever t

    @classmethod
    def from_params(cls, p: PlantParams) -> Geometry:
        """Return the geometry of validated plant parameters."""
        d = derive(p)
        cb = p.cantilever
        return cls(tip_lever=d.tip_lever, set_height=p.geometry.set_height, d_set=d.d_set,
                   tip_radius=p.tip.radius, particle_radius=p.particle.radius,
                   length=cb.length, width=cb.width, thickness=cb.thickness)


@dataclass(frozen=True)
class SceneState:
    """The plant's state values the scene is drawn from (SI)."""

    t_ns: int               #: simulation time [ns]
    theta: float            #: torsion [rad]
    z: float                #: deflection of the end c, up [m]
    stage: float            #: stage position y_c [m]
    particle: float         #: particle displacement y_p [m]
    delta_ps: float = 0.0   #: particle depth in the substrate (JKR feedback only) [m]


@dataclass(frozen=True)
class Frame:
    """One transform: ``child``'s origin and orientation in ``parent`` [m; unit quaternion]."""

    parent: str
    child: str
    translation: Vec3
    rotation: Quat


@dataclass(frozen=True)
class Shape:
    """
    One marker, in frame ``substrate``, drawn coordinates (true metres x DRAW_SCALE).

    ``kind``: 'cube', 'sphere', 'cylinder' (axis along the shape's local z) or 'text';
    ``scale``: full extents along the local axes (diameters for spheres and cylinders);
    ``text``: the label of a 'text' shape.
    """

    name: str
    kind: str
    position: Vec3
    rotation: Quat
    scale: Vec3
    color: tuple[float, float, float, float]
    text: str = ''

    @property
    def id(self) -> int:  # noqa: A003  (visualization_msgs/Marker's field name)
        """Return the marker number, from :data:`MARKER_IDS`."""
        return MARKER_IDS[self.name]


def state_from_messages(tip: Any, particle: Any, delta_ps: float = 0.0) -> SceneState:
    """
    Return the scene state of a ``/tip_state`` and a ``/particle_state`` (read by name).

    The stamp is the ``/tip_state``'s; a channel missing from a message gives NaN.
    """
    theta, z, stage = messages.named(tip, channel_names('/tip_state'))
    y_p, _ = messages.named(particle, channel_names('/particle_state'))
    return SceneState(t_ns=messages.stamp_ns(tip.header.stamp), theta=theta, z=z,
                      stage=stage, particle=y_p, delta_ps=float(delta_ps))


def torsion_quaternion(theta: float) -> Quat:
    """Return the rotation of the end c by torsion ``theta`` [rad]: -theta about +x."""
    return (-math.sin(theta / 2.0), 0.0, 0.0, math.cos(theta / 2.0))


def rotate(q: Quat, v: Vec3) -> Vec3:
    """Rotate vector ``v`` by unit quaternion ``q`` (x, y, z, w)."""
    qx, qy, qz, qw = q
    # v' = v + 2 w (q x v) + 2 q x (q x v)
    cx, cy, cz = qy * v[2] - qz * v[1], qz * v[0] - qx * v[2], qx * v[1] - qy * v[0]
    dx, dy, dz = qy * cz - qz * cy, qz * cx - qx * cz, qx * cy - qy * cx
    return (v[0] + 2.0 * (qw * cx + dx), v[1] + 2.0 * (qw * cy + dy),
            v[2] + 2.0 * (qw * cz + dz))


def static_frames(g: Geometry) -> list[Frame]:
    """Return the frames that never move (``/tf_static``)."""
    return [Frame(FRAME_ID, 'particle_initial', (0.0, g.d_set, g.particle_radius), IDENTITY)]


def frames(g: Geometry, s: SceneState) -> list[Frame]:
    """Return the moving frames at state ``s`` (``/tf``), parents before children."""
    return [
        Frame(FRAME_ID, 'stage', (0.0, s.stage, g.set_height + g.tip_lever), IDENTITY),
        Frame('stage', 'cantilever_base', (0.0, 0.0, s.z), torsion_quaternion(s.theta)),
        Frame('cantilever_base', 'tip_apex', (0.0, 0.0, -g.tip_lever), IDENTITY),
        Frame(FRAME_ID, 'particle',
              (0.0, g.d_set + s.particle, g.particle_radius - s.delta_ps), IDENTITY),
    ]


def in_substrate(chain: list[Frame], child: str) -> tuple[Vec3, Quat]:
    """Return ``child``'s position and orientation in ``substrate``, composing ``chain``."""
    by_child = {f.child: f for f in chain}
    path = []
    name = child
    while name != FRAME_ID:
        path.append(by_child[name])
        name = by_child[name].parent
    position: Vec3 = (0.0, 0.0, 0.0)
    rotation: Quat = IDENTITY
    for f in reversed(path):
        moved = rotate(rotation, f.translation)
        position = (position[0] + moved[0], position[1] + moved[1], position[2] + moved[2])
        rotation = _multiply(rotation, f.rotation)
    return position, rotation


def _multiply(a: Quat, b: Quat) -> Quat:
    """Return the Hamilton product a b (apply b, then a)."""
    ax, ay, az, aw = a
    bx, by, bz, bw = b
    return (aw * bx + ax * bw + ay * bz - az * by, aw * by - ax * bz + ay * bw + az * bx,
            aw * bz + ax * by - ay * bx + az * bw, aw * bw - ax * bx - ay * by - az * bz)


def _drawn(v: tuple[float, ...]) -> Vec3:
    """Return the 3-vector ``v`` [m] at the drawing scale."""
    return (v[0] * DRAW_SCALE, v[1] * DRAW_SCALE, v[2] * DRAW_SCALE)


def shapes(g: Geometry, s: SceneState, label: str = '') -> list[Shape]:
    """
    Return the markers at state ``s``: substrate, particle, tip apex and shank, cantilever.

    Drawn coordinates (true metres x :data:`DRAW_SCALE`, frame ``substrate``). The tip is
    drawn as its apex sphere and a shank of the apex diameter up to c (the model has no
    cone angle); the cantilever as a box of L x w x t whose free end holds c, twisted
    with it. ``label``: a text shown above the particle (empty: no label).
    """
    chain = frames(g, s)
    apex, _ = in_substrate(chain, 'tip_apex')
    base, twist = in_substrate(chain, 'cantilever_base')
    centre, _ = in_substrate(chain, 'particle')
    half = g.d_set + g.particle_radius + SUBSTRATE_MARGIN
    beam = rotate(twist, (-g.length / 2.0, 0.0, g.thickness / 2.0))
    out = [
        Shape('substrate', 'cube', _drawn((0.0, g.d_set / 2.0, -SUBSTRATE_THICKNESS / 2.0)),
              IDENTITY, _drawn((2.0 * half, 2.0 * half, SUBSTRATE_THICKNESS)),
              COLORS['substrate']),
        Shape('particle', 'sphere', _drawn(centre), IDENTITY,
              _drawn((2.0 * g.particle_radius,) * 3), COLORS['particle']),
        Shape('tip_apex', 'sphere', _drawn(apex), IDENTITY,
              _drawn((2.0 * g.tip_radius,) * 3), COLORS['tip_apex']),
        Shape('tip_shank', 'cylinder',
              _drawn(tuple((a + b) / 2.0 for a, b in zip(apex, base))), twist,
              _drawn((2.0 * g.tip_radius, 2.0 * g.tip_radius, g.tip_lever)),
              COLORS['tip_shank']),
        Shape('cantilever', 'cube', _drawn(tuple(b + m for b, m in zip(base, beam))), twist,
              _drawn((g.length, g.width, g.thickness)), COLORS['cantilever']),
    ]
    if label:
        top = (centre[0], centre[1], centre[2] + 2.0 * g.particle_radius)
        out.append(Shape('label', 'text', _drawn(top), IDENTITY,
                         (LABEL_HEIGHT, LABEL_HEIGHT, LABEL_HEIGHT), COLORS['label'], label))
    return out


def label_text(s: SceneState, separation: float, normal_force: float) -> str:
    """Return the label: time [us], particle displacement [nm], gap [nm], force [nN]."""
    return (f't {s.t_ns / 1e3:.2f} us  y_p {s.particle * 1e9:.3f} nm  '
            f'h {separation * 1e9:.3f} nm  F {normal_force * 1e9:.2f} nN')

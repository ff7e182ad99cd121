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
What several controllers compute alike: saturation, the boundary-layer switch, redesigns.

Plain functions on Python floats (one call per tick: no arrays built), so a controller
that uses them gives the same bits as the expression written out; the ``_jit`` ones are
the same source compiled, for controllers whose tick is a numba kernel.
"""

from __future__ import annotations

import math

from numba import njit

#: Relative slack of :func:`redesign_due`: tick times come from integer nanosecond stamps
#: (t_k = k T), so k periods after a redesign can fall 1 ulp short of the period; without
#: it the redesign would slip one tick.
REDESIGN_SLACK = 1e-9


def saturate(u: float, limit: float) -> float:
    """Return u [N] clipped to [-limit, limit] (the sign of u kept at the bound)."""
    return u if abs(u) <= limit else math.copysign(limit, u)


def boundary_layer_switch(s: float, boundary_layer: float, gain: float, b_s: float
                          ) -> float:
    """
    Return the switching term -M sat(s / phi) sign(b_s) [N].

    Paper Eq. 29, with the sign that opposes s (docs/CONTROL.md 1.1, item 16).

    ``s`` [m/s] the sliding variable, ``boundary_layer`` phi [m/s] > 0, ``gain`` M [N],
    ``b_s`` = ds_dot/du (or its sampled counterpart h . B), whose sign orients the term so
    that s s_dot < 0 outside |s| <= phi. Inside the layer the term is linear in s.
    """
    sat = max(-1.0, min(1.0, s / boundary_layer))
    return -gain * sat * math.copysign(1.0, b_s)


saturate_jit = njit(cache=True)(saturate)
boundary_layer_switch_jit = njit(cache=True)(boundary_layer_switch)


def redesign_due(t: float, last: float | None, period: float) -> bool:
    """
    Return whether a design made at ``last`` [s] (None: none yet) is due again at ``t`` [s].

    Due once ``period`` [s] has passed, to :data:`REDESIGN_SLACK` relative: the successive
    linearization of Eq. 21 every ``relinearization_period``.
    """
    return last is None or t - last >= period * (1 - REDESIGN_SLACK)

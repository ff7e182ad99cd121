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
Closed-loop poles of the sliding-surface design per regime (approach, contact).

``python -m afm_ros.control.poles [PARAMS] [--approach T] [--contact T]`` runs the
configured scenario with the paper's continuous SMC (``smc``), takes the observed state at
a time before contact and one in contact, redesigns there and prints:

- the sliding dynamics of the continuous design, eig(A11 - A12 K) of Eq. 24 with the LQ
  slopes of Eq. 27 [1/s], and its reaching rate in the boundary layer M |g . B| / phi;
- the closed loop of the sampled system under the discrete SMC
  (:mod:`.discrete_smc`): z-plane eigenvalues of the nominal linearized kept dynamics
  with the disturbance estimate (:func:`sampled_poles`).

Pure: numpy and the embedded run, no ROS.
"""

from __future__ import annotations

import argparse
import math
from typing import TypedDict

import numpy as np

from afm_ros.config import load_config, WorkcellConfig
from afm_ros.control import linearize as lz
from afm_ros.control.base import Observation
from afm_ros.control.discrete_smc import DiscreteSmcController
from afm_ros.control.surface import Surface, SurfaceController
from afm_ros.embedded import run_embedded

#: Default design times [s]: mid-approach, and mid-push (contact at ~20.2 us by default).
APPROACH_TIME = 10e-6
CONTACT_TIME = 40e-6


class RegimePoles(TypedDict):
    """The poles of one regime (:func:`regime_poles`)."""

    t: float                 #: design time [s]
    sliding: np.ndarray      #: eig(A11 - A12 K) (n1,) [1/s], complex
    reaching_rate: float     #: M |g . B| / phi [1/s]
    sampled: np.ndarray      #: z-plane eigenvalues of the discrete SMC loop (n + 1,)
    period: float            #: control period T [s]


def _surface(ctrl: SurfaceController) -> Surface:
    """Return the controller's current surface; ValueError before its first design."""
    if ctrl.surface is None:
        raise ValueError(f'{ctrl.name}: no surface designed yet (call redesign first)')
    return ctrl.surface


def sampled_poles(ctrl: DiscreteSmcController) -> np.ndarray:
    """
    Return the z-plane eigenvalues (n + 1,) of the discrete SMC's nominal sampled loop.

    On the linearized kept dynamics of the current surface (deviations x, A and B at the
    design point), one period is x_k+1 = Phi x_k + Gamma B u_k (Phi = I + Gamma A), the
    command inside the boundary layer is u_k = kx . x_k + kd d^_k with
    kx = ((rho - 1) g - h A) / (h . B) - (M / phi) sign(h . B) g, kd = -1 / (h . B), and
    the estimate d^_k+1 = (1 - L) d^_k (no model error: the innovation is -d^_k). The
    state is [x, d^]; eigenvalues are computed on the scaled states (similar matrix).
    """
    sf = _surface(ctrl)
    g = ctrl.gains
    index = lz.INDEX[sf.design.kind]
    a = sf.lin.a[np.ix_(index, index)]
    b = sf.lin.b[index]
    gamma = ctrl.gamma
    n = len(index)
    phi = np.eye(n) + gamma @ a
    gk = sf._g_kept
    h = gk @ gamma
    h_b = float(h @ b)
    kx = ((g.reaching_ratio - 1.0) * gk - h @ a) / h_b \
        - g.switching_gain / g.boundary_layer * math.copysign(1.0, h_b) * gk
    kd = -1.0 / h_b
    loop = np.zeros((n + 1, n + 1))
    loop[:n, :n] = phi + np.outer(gamma @ b, kx)
    loop[:n, n] = gamma @ b * kd
    loop[n, n] = 1.0 - g.estimator_gain
    sigma = np.append(ctrl.scales[0][index], ctrl.scales[0][index][-1])
    return np.linalg.eigvals(loop * sigma[None, :] / sigma[:, None])


def continuous_poles(ctrl: SurfaceController) -> tuple[np.ndarray, float]:
    """Return (eig(A11 - A12 K) [1/s], the boundary-layer reaching rate M |g . B| / phi)."""
    sf = _surface(ctrl)
    a11, a12 = sf.design.partition()
    sliding = np.linalg.eigvals(a11 - a12 @ sf.k_scaled[None, :]) * sf.design.omega
    g_b = float(sf.gradient @ sf.lin.b)
    return sliding, ctrl.gains.switching_gain * abs(g_b) / ctrl.gains.boundary_layer


def regime_poles(config: WorkcellConfig, times: dict[str, float]) -> dict[str, RegimePoles]:
    """Redesign at the state of the default ``smc`` run at each of ``times`` [s]; poles."""
    period = config.scenario.control_period
    rec = run_embedded(config, config.create_controller('smc'))
    t = np.asarray(rec.t[:])
    out: dict[str, RegimePoles] = {}
    for regime, when in times.items():
        k = int(np.searchsorted(t, when - 1e-3 * period))
        if not 0 < k < len(t) - 1:
            raise ValueError(f'{regime}: t = {when} s is outside the run')
        ctrl = config.create_controller('discrete_smc')
        if not isinstance(ctrl, DiscreteSmcController):   # a built-in name: no plug-in
            raise TypeError(f'discrete_smc is a {type(ctrl).__name__}')
        ctrl._last_u = float(rec.force[k - 1])
        velocity, height, _ = config.scenario.command(k)
        ctrl.redesign(Observation(t=float(t[k]), state=np.asarray(rec.state[k]),
                                  stage_position=float(rec.stage_position[k]),
                                  stage_velocity=velocity, set_height=height))
        sliding, reach = continuous_poles(ctrl)
        out[regime] = {'t': float(t[k]), 'sliding': sliding, 'reaching_rate': reach,
                       'sampled': sampled_poles(ctrl), 'period': period}
    return out


def format_table(poles: dict[str, RegimePoles]) -> str:
    """Return the poles as a plain-text table (one block per regime)."""
    lines = []
    for regime, p in poles.items():
        lines.append(f'{regime} (design at t = {p["t"] * 1e6:.1f} us):')
        lines.append('  continuous sliding dynamics eig(A11 - A12 K) [1/s], '
                     '|exp(lambda T)|:')
        for lam in sorted(p['sliding'], key=lambda v: (abs(v), v.imag)):
            lines.append(f'    {lam.real:+11.4g} {lam.imag:+11.4g}j   '
                         f'{abs(np.exp(lam * p["period"])):.6f}')
        lines.append(f'  continuous reaching rate in the layer M |g.B| / phi = '
                     f'{p["reaching_rate"]:.4g} 1/s')
        lines.append('  discrete SMC, sampled closed loop (z-plane), |z|:')
        for z in sorted(p['sampled'], key=lambda v: (abs(v), v.imag)):
            lines.append(f'    {z.real:+.6f} {z.imag:+.6f}j   {abs(z):.6f}')
    return '\n'.join(lines)


def main(argv: list[str] | None = None) -> int:
    """Print the closed-loop poles per regime."""
    ap = argparse.ArgumentParser(prog='python -m afm_ros.control.poles', description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument('params', nargs='?', help='parameters file (default: the shipped one)')
    ap.add_argument('--approach', type=float, default=APPROACH_TIME, help='design time [s]')
    ap.add_argument('--contact', type=float, default=CONTACT_TIME, help='design time [s]')
    args = ap.parse_args(argv)
    config = load_config(args.params)
    print(format_table(regime_poles(config, {'approach': args.approach,
                                             'contact': args.contact})))
    return 0


if __name__ == '__main__':
    raise SystemExit(main())

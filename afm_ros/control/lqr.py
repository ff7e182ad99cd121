"""
LQR about the operating point, on the sliding-mode controller's design model.

Every ``relinearization_period`` the model is linearized at the observed state and reduced
to xi = [theta, e_z, theta_dot', z_dot] (:func:`.linearize.design_model`, ``reduced``);
the gain minimizes the integral of xi~' Q xi~ + R u~^2 on scaled states, scaled time
tau = omega t and the scaled force u~ = u / (m omega^2 a0) (m = m_t + m_c). The command::

    u = u_ss - K xi,   xi = T (x[kept] - ref)

where ref is the SMC's reference (positions at the operating point, the height at its set
value, rates at rest) and u_ss the force that holds the linearized model there (zero
vertical acceleration at ref). No model inversion between redesigns: the contact force
drifts with the push, which is what this baseline is for.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from afm_ros.control import linearize as lz
from afm_ros.control.base import Controller, ControllerError, Observation
from afm_ros.control.registry import register
from afm_ros.model import dynamics
from afm_ros.params import param, ParameterError


@dataclass(frozen=True, kw_only=True)
class LqrParams:
    """Weights on the scaled design states and force, and the redesign period."""

    q: tuple[float, ...] = param('1', 'nonnegative', 'Q diagonal on the scaled '
                                 '[theta, e_z, theta_dot, z_dot]')
    r: float = param('1', 'positive', 'R on the scaled force')
    relinearization_period: float = param('s', 'positive', 'time between redesigns')

    def validate(self, prefix: str) -> None:
        """Check Q has four entries and weights e_z."""
        if len(self.q) != 4:
            raise ParameterError(f'{prefix}.q: has {len(self.q)} entries; needs 4, one per '
                                 f'[theta, e_z, theta_dot, z_dot]')
        if self.q[1] <= 0.0:
            raise ParameterError(f'{prefix}.q: the e_z weight must be > 0, got {self.q!r}')


@register
class LqrController(Controller):
    """State-feedback LQR, redesigned at each operating point; see the module docstring."""

    name = 'lqr'
    Params = LqrParams

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.lin: lz.Linearization | None = None
        self.dm: lz.DesignModel | None = None
        self.k = np.zeros(4)
        self.u_ss = 0.0
        self.relinearizations = 0
        self.design_failures = 0
        self.design_report = ''
        self._last_u = 0.0
        sigma, omega = lz.scales(self.model, self.derived)
        self.force_scale = self.derived.mass_z * omega * sigma[dynamics.Z_DOT]

    def redesign(self, obs: Observation) -> None:
        """Linearize at ``obs``, solve the LQ problem, set K and u_ss."""
        g = self.gains
        lin = lz.linearize(self.packed, obs.t, obs.state, self._last_u, obs.stage_position)
        self.relinearizations += 1
        dm = lz.design_model(lin, self.model, self.derived, 'reduced')
        a, b = dm.scaled()
        b = b[:, None] * self.force_scale
        k, _, problems = lz.lq_gain(a, b, np.diag(g.q), np.array([[g.r]]), dm.names)
        self.lin = lin
        if k is None:
            self.design_failures += 1
            self.design_report = f't = {obs.t:.6g} s: LQR design failed: {"; ".join(problems)}'
            if self.dm is not None:
                return   # keep the previous gain (and its coordinates)
            raise ControllerError(self.design_report)
        self.dm = dm
        self.k = self.force_scale * k.ravel() / dm.sigma

    def _compute(self, obs: Observation) -> float:
        g = self.gains
        if self.lin is None or obs.t - self.lin.t >= g.relinearization_period * (1 - 1e-9):
            self.redesign(obs)
        lin, dm = self.lin, self.dm
        ref = lz.reference(lin, 'reduced', self.derived, self.model.geometry.set_height,
                           obs.set_height)
        target = lin.x0.copy()
        target[list(dm.kept)] = ref
        zd = dynamics.Z_DOT
        u_ss = lin.u0 - (lin.f0[zd] + lin.a[zd] @ (target - lin.x0)) / lin.b[zd]
        xi = dm.transform @ (obs.state[list(dm.kept)] - ref)
        feedback = -float(self.k @ xi)
        self._last_u = u_ss + feedback
        self._diagnostics.update(u_ss=u_ss, feedback=feedback, e_z=float(xi[1]),
                                 relinearizations=float(self.relinearizations),
                                 design_failures=float(self.design_failures))
        for i, k in enumerate(self.k, 1):
            self._diagnostics[f'K_{i}'] = float(k)
        return self._last_u

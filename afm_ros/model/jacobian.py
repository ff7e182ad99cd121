"""
Jacobian d rhs / d x of the plant's right-hand side (the integrator's and controllers' entry).

Placeholder until the analytic Jacobian lands: forwards to the finite-difference
:func:`afm_ros.model.dynamics.jacobian`. Same signature as that function.
"""
from __future__ import annotations

from afm_ros.model.dynamics import jacobian as jacobian_fd

jacobian = jacobian_fd

__all__ = ['jacobian', 'jacobian_fd']

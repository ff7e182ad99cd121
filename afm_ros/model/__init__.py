"""Pure plant model: parameters, derived constants, equations of motion, integrator."""

# Stage velocity x controller (issue 14): the default scenario's push segment (40 us after
# the 20 us approach at 50 um/s) at 1 um/s to 200 um/s, every controller on the nominal
# plant (no uncertainty: one run per point and controller).
#   afm_study velocity_sweep               (results in studies/velocity_sweep/)
name: velocity_sweep
controllers: [classical_smc, lqr, pid, smc, super_twisting]
seed: 14
sweep:
  - path: scenario.segment_velocities[1]   # m/s, the push segment
    values: [1.0e-6, 5.0e-6, 2.0e-5, 5.0e-5, 1.0e-4, 2.0e-4]

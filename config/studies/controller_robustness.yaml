# Monte Carlo robustness of the controllers (issue 14): 30 plants x 5 controllers on the
# default scenario (20 us approach + 40 us push at 50 um/s). Every controller keeps its
# nominal model (config/default.yaml) while the true plant varies; its stiffness estimate
# is off by its own few per cent. Sample s is the same plant for every controller (paired).
#   afm_study controller_robustness        (results in studies/controller_robustness/)
name: controller_robustness
controllers: [classical_smc, lqr, pid, smc, super_twisting]
seed: 14
samples: 30
uncertainty:
  plant:                            # relative deviations: x0 (1 + d)
    cantilever.tip_mass: {distribution: normal, sigma: 0.1}
    interaction.hamaker_tp: {distribution: uniform, low: -0.2, high: 0.2}
    interaction.hamaker_ps: {distribution: uniform, low: -0.2, high: 0.2}
    tip.surface_energy: {distribution: uniform, low: -0.1, high: 0.1}
    friction.static_force: {distribution: uniform, low: -0.3, high: 0.3}
  controller_model:
    cantilever.youngs_modulus: {distribution: normal, sigma: 0.02}

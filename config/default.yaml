# afm_ros default configuration: the paper's Table 1 with the corrections of docs/MODEL.md.
# A ROS 2 parameters file: every node reads the groups it needs from '/**'. SI units
# throughout (units in the schema: afm_ros/model/params.py, afm_ros/scenario.py).
# Numbers are read as ROS reads them: 1e-6 and 1.0e-6 are both doubles; an integer (6)
# where a double is expected is taken as 6.0, but not inside a list of doubles, which ROS
# refuses to mix ([5.0e-5, 0]: write 0.0). A quoted number ('1e-6') is a string.
/**:
  ros__parameters:
    plant:
      cantilever:
        thickness: 1.0e-6           # m
        width: 48.0e-6              # m
        length: 225.0e-6            # m
        density: 2330.0             # kg/m^3
        youngs_modulus: 169.0e+9    # Pa
        poisson_ratio: 0.27
        tip_height: 12.0e-6         # m
        tip_mass: 3.0e-10           # kg (implausible, kept: docs/MODEL.md item 13)
        tip_inertia: 23.4e-22       # kg m^2
        damping_ratio_z: 0.0        # the paper has no structural damping
        damping_ratio_theta: 0.0
      tip:
        radius: 25.0e-9             # m
        youngs_modulus: 135.0e+9    # Pa
        poisson_ratio: 0.17
        surface_energy: 1.4         # J/m^2
      particle:
        radius: 150.0e-9            # m
        density: 2230.0             # kg/m^3 (not gold: item 13)
        youngs_modulus: 3.8e+9      # Pa
        poisson_ratio: 0.42
        surface_energy: 1.5         # J/m^2
      substrate:
        youngs_modulus: 73.0e+9     # Pa
        poisson_ratio: 0.16
        surface_energy: 0.16        # J/m^2
      interaction:
        interatomic_distance: 3.75e-10  # m, a0
        hamaker_tp: 33.6e-20        # J
        hamaker_ps: 8.1e-20         # J
        liquid_surface_energy: 0.0  # J/m^2: vacuum cell (item 11)
      friction:
        static_force: 1.0e-9        # N, F_s
        coulomb_force: 6.0e-10      # N, F_c
        bristle_stiffness: 1.0e+5   # N/m, sigma_0
        bristle_damping: 1.5e-6     # N s/m, sigma_1
        stribeck_velocity: 1.0e-5   # m/s, v_s
        damping_velocity: 0.1       # m/s, v_d
        viscous_damping: 0.0        # N s/m, F_v
      geometry:
        set_height: 7.68e-8         # m, h_set
        initial_gap: 2.0e-9         # m, h0 -> D_set = 161.15 nm (item 3)
      options:
        modulus_form: standard      # or: paper
        friction_sign: lugre        # or: paper
        contact_height: actual      # or: setpoint
        jkr_feedback: false
      integrator:
        rtol: 1.0e-7
        length_tolerance: 1.0e-15   # m
        max_steps: 200000
    scenario:
      control_period: 1.0e-6        # s, zero-order hold
      segment_names: [approach, push]
      segment_durations: [20.0e-6, 40.0e-6]   # s
      segment_velocities: [5.0e-5, 5.0e-5]    # m/s (Table 1 V_stage, item 14)
      segment_set_heights: [7.68e-8, 7.68e-8] # m
    controller:
      name: discrete_smc            # the paper's LQ surface, sampled reaching law + disturbance
                                    # estimate (CONTROL.md sec. 4-5); smc: the paper's own law
      saturation: 1.0e-7            # N, |u| limit
      pid:
        kp: 8.9                     # N/m (50 k_z)
        ki: 3.0e+5                  # N/(m s)
        kd: 7.4e-5                  # N s/m (damping ratio ~0.7)
        feedforward: true
      smc:                          # optimal sliding mode (paper Sec. 3; docs/CONTROL.md)
        design: reduced             # or: full (the paper's; reported and replaced)
        q1: [1.0e-4, 1.0, 1.0e-4]   # Q1 on the scaled x1 = [theta, e_z, theta_dot]
        r1: 25.0                    # R1 on the scaled x2 = z_dot
        switching_gain: 2.0e-9      # N, M
        boundary_layer: 1.0e-5      # m/s, phi
        relinearization_period: 10.0e-6  # s
        equivalent_control: model   # or: linearized
      discrete_smc:                 # the same surface, sampled reaching law (CONTROL.md sec. 4)
        design: reduced
        q1: [1.0e-4, 1.0, 1.0e-4]   # Q1 on the scaled x1 = [theta, e_z, theta_dot]
        r1: 25.0                    # R1 on the scaled x2 = z_dot
        reaching_ratio: 0.85        # rho: s_k+1 = rho s_k on the nominal sampled model
        switching_gain: 2.0e-9      # N, M
        boundary_layer: 1.0e-5      # m/s, phi
        estimator_gain: 0.7         # L: d^ += L (innovation); 1: one-step-delayed estimate
        relinearization_period: 10.0e-6  # s
      lqr:
        q: [1.0e-4, 1.0, 1.0e-4, 1.0e-4]  # on the scaled [theta, e_z, theta_dot, z_dot]
        r: 10.0                     # on the scaled force
        relinearization_period: 10.0e-6  # s
      classical_smc:
        slope: 1.0e+5               # 1/s, lambda
        switching_gain: 2.0e-9      # N, M
        boundary_layer: 1.0e-5      # m/s, phi
      super_twisting:
        slope: 1.0e+5               # 1/s, lambda
        k1: 1.0e-7                  # N/(m/s)^0.5
        k2: 3.0e-5                  # N/s
    workcell:
      watchdog_timeout: 10.0        # s (wall clock)
      startup_timeout: 60.0         # s (wall clock)
      record: false                 # the launcher sets true when it records
      record_lead: 200              # messages a topic may lead the recorder's progress
                                    # (record only; 0: no wait; <= 999)
      substep_stride: 1             # every n-th integrator step of a kept period
      stream_stride: 1              # /particle_pose, /interaction every n-th tick (and the
                                    # last; extremes over the periods between); 1: every tick
      substeps: auto                # all | windows | none | auto: which periods keep every
                                    # integrator step (all periods keep their extremes)
      substep_auto_ticks: 20000     # auto: all steps up to this many periods, else windows
      substep_windows: [0.0, 1.0e-4]  # s, flat [start, end, ...]; negative start or
                                    # end <= 0 counts from the scenario end

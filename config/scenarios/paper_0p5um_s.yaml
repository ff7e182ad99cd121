# The paper's stated particle speed, 0.5 um/s (Sec. 4): the stage approaches 3 nm from the
# 2 nm initial gap (the particle snaps in near h ~ 1 nm, after ~1 nm of travel), then
# pushes 20 nm. 46 ms, 46000 control periods (1 us).
# An overlay: ros2 run afm_ros plant_node --ros-args --params-file default.yaml
#   --params-file scenarios/paper_0p5um_s.yaml; afm_ros.config.load_config(scenario=...).
/**:
  ros__parameters:
    scenario:
      segment_names: [approach, push]
      segment_durations: [6.0e-3, 40.0e-3]     # s: 3 nm, then 20 nm at 0.5 um/s
      segment_velocities: [5.0e-7, 5.0e-7]     # m/s
      segment_set_heights: [7.68e-8, 7.68e-8]  # m
    workcell:
      substeps: auto
      # Every step of the approach (the snap-in and first contact) and of the last 200 us
      # (stick-slip at integrator resolution); elsewhere the per-period extremes.
      substep_windows: [0.0, 6.0e-3, -2.0e-4, 0.0]

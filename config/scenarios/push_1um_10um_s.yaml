# A long fast push: approach 3 nm at 10 um/s across the snap-in, then 1 um pushed at
# 10 um/s (0.1 s). 100.3 ms, 100300 control periods (1 us).
/**:
  ros__parameters:
    scenario:
      segment_names: [approach, push]
      segment_durations: [3.0e-4, 0.1]         # s: 3 nm, then 1 um at 10 um/s
      segment_velocities: [1.0e-5, 1.0e-5]     # m/s
      segment_set_heights: [7.68e-8, 7.68e-8]  # m
    workcell:
      substeps: auto
      # Every step of the approach and of the last 100 us (~1 nm, ~30 slips).
      substep_windows: [0.0, 3.0e-4, -1.0e-4, 0.0]

# A realistic push: approach 3 nm at 1 um/s across the snap-in, then exactly 100 nm pushed
# at 1 um/s (0.1 s). 103 ms, 103000 control periods (1 us).
/**:
  ros__parameters:
    scenario:
      segment_names: [approach, push]
      segment_durations: [3.0e-3, 0.1]         # s: 3 nm, then 100 nm at 1 um/s
      segment_velocities: [1.0e-6, 1.0e-6]     # m/s
      segment_set_heights: [7.68e-8, 7.68e-8]  # m
    workcell:
      substeps: auto
      # Every step of the approach and of the last 200 us; elsewhere the extremes.
      substep_windows: [0.0, 3.0e-3, -2.0e-4, 0.0]

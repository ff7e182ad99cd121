"""Reproduce the paper's figures and metrics from a run (pure: no ROS imports)."""

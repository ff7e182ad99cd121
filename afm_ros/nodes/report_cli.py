"""
``afm_report``'s installed entry point (setup.py names it); the command is pure.

It lives in :mod:`afm_ros.report.cli` and reads bags without rclpy; this name stays only
until setup.py points ``afm_report`` at ``afm_ros.report.cli:main``.
"""
from afm_ros.report.cli import main

__all__ = ['main']

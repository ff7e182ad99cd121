"""
afm_ros: an AFM nanomanipulation workcell for ROS 2.

Pure layers (no ROS imports): :mod:`afm_ros.params`, :mod:`afm_ros.model`,
:mod:`afm_ros.control`, :mod:`afm_ros.scenario`, :mod:`afm_ros.config`, :mod:`afm_ros.bag`.
ROS layer: :mod:`afm_ros.nodes` and the launcher :mod:`afm_ros.launcher`.
"""

__version__ = '0.1.0'

<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>afm_ros</name>
  <version>0.1.0</version>
  <description>
    AFM nanomanipulation workcell: a lumped 3-DOF cantilever pushing a nanoparticle
    (DMT interaction, JKR contact depths, LuGre friction), the optimal sliding-mode
    height controller of the source paper and alternatives, a stage-velocity trajectory
    publisher, an MCAP recorder and player.
  </description>
  <maintainer email="maintainers@afm-ros.invalid">afm_ros maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <!-- /tf and /tf_static of viz_node, published only where tf2_msgs is installed. -->
  <exec_depend>tf2_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-numba</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <!-- Pure CDR decoding of bags (afm_ros.bag.decode). mcap-ros2-support has no rosdep
       key: rosdep users run `rosdep install ... \-\-skip-keys mcap-ros2-support` and get
       it from PyPI with `pip install -r requirements.txt` (scripts/setup.sh does it,
       under constraints.txt), as mcap below. -->
  <exec_depend>mcap-ros2-support</exec_depend>
  <!-- Also needed, installed from PyPI by scripts/setup.sh (no rosdep key on every
       platform): mcap (bag writing/reading); foxglove-sdk (live_node, no rosdep key:
       rosdep users skip it and pip install -r requirements.txt). -->

  <test_depend>ament_copyright</test_depend>
  <test_depend>ament_flake8</test_depend>
  <test_depend>ament_pep257</test_depend>
  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-pytest-timeout</test_depend>
  <test_depend>ament_index_python</test_depend>
  <test_depend>rcl_interfaces</test_depend>
  <!-- Also for the tests, from PyPI (requirements-dev.txt; no rosdep key): rosbags, an
       independent bag reader the bag tests check against. -->

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>

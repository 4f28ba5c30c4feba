<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>hetfluid_ros</name>
  <version>0.1.0</version>
  <description>GPU (NVIDIA Warp) SPH fluid and rigid-body simulation as a ROS 2 service: topic-driven scene control, particle clouds, body poses, MCAP logging and replay.</description>
  <maintainer email="dev@hetfluid.invalid">hetfluid_ros developers</maintainer>
  <license>Apache-2.0</license>

  <!-- every ROS package the code imports; `pip install .[ros]` (make) brings the PyPI wheels of the
       first twelve instead, for a machine without a system ROS -->
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>nav_msgs</exec_depend>
  <exec_depend>visualization_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <!-- optional at run time: each is used when it imports (simulation_interfaces: the standard
       simulation services; tf2_msgs: /tf is published, not only recorded; matplotlib: figures
       with the full annotations instead of the built-in drawing) -->
  <exec_depend>simulation_interfaces</exec_depend>
  <exec_depend>tf2_msgs</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <!-- launch/hetfluid.launch.py -->
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-trimesh-pip</exec_depend>
  <!-- no rosdep keys, so pip installs them (`pip install .`, or `make`): warp-lang (NVIDIA Warp),
       numba (with llvmlite; the broad phase's multicore loops: Ubuntu's python3-numba is older than tested),
       mcap (with lz4), zstandard (MCAP chunk compression), charset-normalizer (trimesh's text-mesh sniffing) -->

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-hypothesis</test_depend>
  <test_depend>python3-rosbags-pip</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>

<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>blfanbg_ros</name>
  <version>0.1.0</version>
  <description>BLF-ANBG manipulator control (Yang et al., Actuators 2022, 11, 127) for ROS 2 Jazzy: a PMSM-driven n-joint arm simulator, the controller and its baselines, MCAP recording and paper reports.</description>
  <maintainer email="maintainers@blfanbg-ros.invalid">blfanbg_ros maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-mcap-pip</exec_depend>
  <exec_depend>python3-zstandard</exec_depend>
  <exec_depend>python3-lz4</exec_depend>
  <exec_depend>python3-numba-pip</exec_depend>
  <exec_depend>python3-pyarrow-pip</exec_depend>
  <exec_depend>python3-tqdm-pip</exec_depend>
  <exec_depend>python3-dask-pip</exec_depend>
  <exec_depend>python3-distributed-pip</exec_depend>
  <exec_depend>example-robot-data</exec_depend>

  <!-- keys not in rosdistro are defined in rosdep/blfanbg_ros.yaml (see the README) -->
  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-hypothesis</test_depend>
  <test_depend>python3-mcap-ros2-support-pip</test_depend>
  <test_depend>python3-rosbags-pip</test_depend>
  <test_depend>pinocchio</test_depend>
  <test_depend>python3-mujoco-pip</test_depend>
  <test_depend>python3-foxglove-sdk-pip</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>

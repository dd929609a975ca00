<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>cube_sorter_vision</name>
  <version>0.1.0</version>
  <description>Camera node, ArUco marker detection with poses in base_link, camera and hand-eye calibration.</description>
  <maintainer email="cube-sorter-dev@example.org">cube_sorter developers</maintainer>
  <license>Apache-2.0</license>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>cube_sorter_interfaces</exec_depend>
  <exec_depend>cube_sorter_robot</exec_depend>
  <test_depend>python3-pytest</test_depend>
  <export>
    <build_type>ament_python</build_type>
  </export>
</package>

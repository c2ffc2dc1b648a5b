<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>el_plant</name>
  <version>0.1.0</version>
  <description>A plant node: one agent's arm in its own process, on ros2_control's joint_states and effort command topics.</description>
  <maintainer email="dev@el-network.local">EL developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>el_core</exec_depend>
  <exec_depend>el_msgs_shim</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>

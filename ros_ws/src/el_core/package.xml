<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>el_core</name>
  <version>0.1.0</version>
  <description>The ROS-free core: agent models, finite-time observer, model-independent controller, follower step, inbox, step drivers, journal, leader trajectories, switching graphs, topology announcer, parameter ranges.</description>
  <maintainer email="dev@el-network.local">EL developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>pinocchio</exec_depend>
  <exec_depend>example-robot-data</exec_depend>
  <exec_depend>python3-mujoco-pip</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>

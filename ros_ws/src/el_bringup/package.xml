<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>el_bringup</name>
  <version>0.1.0</version>
  <description>The launcher (a library), the command line el, the demo and the benchmarks; the scenario files and the Fast DDS profile.</description>
  <maintainer email="dev@el-network.local">EL developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>el_agent</exec_depend>
  <exec_depend>el_analysis</exec_depend>
  <exec_depend>el_bag</exec_depend>
  <exec_depend>el_core</exec_depend>
  <exec_depend>el_experiment</exec_depend>
  <exec_depend>el_foxglove</exec_depend>
  <exec_depend>el_leader</exec_depend>
  <exec_depend>el_plant</exec_depend>
  <exec_depend>el_msgs_shim</exec_depend>
  <exec_depend>el_recorder</exec_depend>
  <exec_depend>el_topology</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>python3-distributed</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-tqdm</exec_depend>
  <exec_depend>python3-yaml</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>

<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>el_experiment</name>
  <version>0.1.0</version>
  <description>The experiment without ROS: scenario model and loader, sampled series, reference run, claims and metrics, gain theory.</description>
  <maintainer email="dev@el-network.local">EL developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>el_core</exec_depend>
  <exec_depend>python3-networkx</exec_depend>
  <exec_depend>python3-distributed</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-optuna</exec_depend>
  <exec_depend>python3-pyarrow</exec_depend>
  <exec_depend>python3-yaml</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>

<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>el_bag</name>
  <version>0.1.0</version>
  <description>MCAP bags in rosbag2's layout without ROS: writer, reader, recovery of a killed recorder's file, message definitions from the installed interface packages.</description>
  <maintainer email="dev@el-network.local">EL developers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>python3-mcap</exec_depend>
  <exec_depend>python3-yaml</exec_depend>

  <test_depend>el_core</test_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>

<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>peak_filter</name>
  <version>0.1.0</version>
  <description>Example controller plugin: a PES-driven peak filter that adds loop gain at one frequency</description>
  <maintainer email="bench@example.invalid">Virtual drive bench developers</maintainer>
  <license>Apache-2.0</license>
  <!-- the same dependencies as pyproject.toml's; a controller plugin needs no ROS package of its own -->
  <exec_depend>hdd_common</exec_depend>
  <exec_depend>hdd_controllers</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <test_depend>python3-pytest</test_depend>
  <export>
    <build_type>ament_python</build_type>
  </export>
</package>

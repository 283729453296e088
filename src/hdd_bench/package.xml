<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>hdd_bench</name>
  <version>0.1.0</version>
  <description>Bench: run sequencing, simulated clock, bags, analysis and reports of the virtual HDD servo bench</description>
  <maintainer email="bench@example.invalid">Virtual drive bench developers</maintainer>
  <license>Apache-2.0</license>
  <exec_depend>hdd_common</exec_depend>
  <exec_depend>hdd_plant</exec_depend>
  <exec_depend>hdd_controllers</exec_depend>
  <exec_depend>hdd_shaker</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>geometry_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>lifecycle_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <!-- finds the installed config folder (share/hdd_bench/config) outside a checkout -->
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-numba</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-rosbags-pip</exec_depend>
  <!-- the keys rosdep's default database may lack (the -pip ones, ...) are in config/rosdep/hdd_bench.yaml -->
  <exec_depend>python3-mcap-pip</exec_depend>
  <exec_depend>python3-control-pip</exec_depend>
  <exec_depend>python3-dask</exec_depend>
  <exec_depend>python3-distributed</exec_depend>
  <exec_depend>python3-lz4</exec_depend>
  <exec_depend>python3-zstandard</exec_depend>
  <exec_depend>python3-markdown-it</exec_depend>
  <exec_depend>python3-websockets</exec_depend>
  <exec_depend>python3-fsspec</exec_depend>
  <exec_depend>python3-s3fs</exec_depend>
  <test_depend>python3-pytest</test_depend>
  <export>
    <build_type>ament_python</build_type>
  </export>
</package>

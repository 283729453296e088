# The ROS 2 Jazzy packages the bench's package.xml files name, mapped to the PyPI wheels of
# requirements.lock (rclpy: ros-jazzy-rclpy with the Fast DDS middleware its [fastrtps] extra
# brings; a message package: its ros-* wheel).  For a machine with no ROS installed, where
# rosdep's default sources (which resolve these through the ROS distribution, to apt) are not
# used; a machine with ROS 2 Jazzy installed lists hdd_bench.yaml only.
rclpy:
  ubuntu:
    pip:
      packages: [ros-jazzy-rclpy, ros-rmw-fastrtps-cpp]
  debian:
    pip:
      packages: [ros-jazzy-rclpy, ros-rmw-fastrtps-cpp]
  fedora:
    pip:
      packages: [ros-jazzy-rclpy, ros-rmw-fastrtps-cpp]
  rhel:
    pip:
      packages: [ros-jazzy-rclpy, ros-rmw-fastrtps-cpp]
  osx:
    pip:
      packages: [ros-jazzy-rclpy, ros-rmw-fastrtps-cpp]
std_msgs:
  ubuntu:
    pip:
      packages: [ros-std-msgs]
  debian:
    pip:
      packages: [ros-std-msgs]
  fedora:
    pip:
      packages: [ros-std-msgs]
  rhel:
    pip:
      packages: [ros-std-msgs]
  osx:
    pip:
      packages: [ros-std-msgs]
geometry_msgs:
  ubuntu:
    pip:
      packages: [ros-geometry-msgs]
  debian:
    pip:
      packages: [ros-geometry-msgs]
  fedora:
    pip:
      packages: [ros-geometry-msgs]
  rhel:
    pip:
      packages: [ros-geometry-msgs]
  osx:
    pip:
      packages: [ros-geometry-msgs]
sensor_msgs:
  ubuntu:
    pip:
      packages: [ros-sensor-msgs]
  debian:
    pip:
      packages: [ros-sensor-msgs]
  fedora:
    pip:
      packages: [ros-sensor-msgs]
  rhel:
    pip:
      packages: [ros-sensor-msgs]
  osx:
    pip:
      packages: [ros-sensor-msgs]
rosgraph_msgs:
  ubuntu:
    pip:
      packages: [ros-rosgraph-msgs]
  debian:
    pip:
      packages: [ros-rosgraph-msgs]
  fedora:
    pip:
      packages: [ros-rosgraph-msgs]
  rhel:
    pip:
      packages: [ros-rosgraph-msgs]
  osx:
    pip:
      packages: [ros-rosgraph-msgs]
lifecycle_msgs:
  ubuntu:
    pip:
      packages: [ros-lifecycle-msgs]
  debian:
    pip:
      packages: [ros-lifecycle-msgs]
  fedora:
    pip:
      packages: [ros-lifecycle-msgs]
  rhel:
    pip:
      packages: [ros-lifecycle-msgs]
  osx:
    pip:
      packages: [ros-lifecycle-msgs]
rcl_interfaces:
  ubuntu:
    pip:
      packages: [ros-rcl-interfaces]
  debian:
    pip:
      packages: [ros-rcl-interfaces]
  fedora:
    pip:
      packages: [ros-rcl-interfaces]
  rhel:
    pip:
      packages: [ros-rcl-interfaces]
  osx:
    pip:
      packages: [ros-rcl-interfaces]
builtin_interfaces:
  ubuntu:
    pip:
      packages: [ros-builtin-interfaces]
  debian:
    pip:
      packages: [ros-builtin-interfaces]
  fedora:
    pip:
      packages: [ros-builtin-interfaces]
  rhel:
    pip:
      packages: [ros-builtin-interfaces]
  osx:
    pip:
      packages: [ros-builtin-interfaces]
ament_index_python:
  ubuntu:
    pip:
      packages: [ros-ament-index-python]
  debian:
    pip:
      packages: [ros-ament-index-python]
  fedora:
    pip:
      packages: [ros-ament-index-python]
  rhel:
    pip:
      packages: [ros-ament-index-python]
  osx:
    pip:
      packages: [ros-ament-index-python]

<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypenamespace="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>pamplate_bringup</name>
  <version>0.1.0</version>
  <description>Launcher, rosbag recorder, experiment report and batch experiments of the pamplate ball-and-plate rig.</description>
  <maintainer email="maintainers@pamplate.org">pamplate maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>pamplate_msgs</exec_depend>
  <exec_depend>pamplate_runtime</exec_depend>
  <exec_depend>pamplate_sim</exec_depend>
  <exec_depend>pamplate_control</exec_depend>
  <exec_depend>pamplate_driver</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <!-- Only for the optional `ros2 launch` file; the Python launcher needs neither. -->
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <!-- rosbags (pure-Python rosbag2 writer/reader) comes from PyPI: requirements.txt. -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>

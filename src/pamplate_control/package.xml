<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypenamespace="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>pamplate_control</name>
  <version>0.1.0</version>
  <description>LQR controller with a Kalman state estimator, and the reference trajectory node, for the pamplate ball-and-plate rig.</description>
  <maintainer email="maintainers@pamplate.org">pamplate maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>pamplate_sim</exec_depend>
  <exec_depend>pamplate_msgs</exec_depend>
  <exec_depend>pamplate_runtime</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-control-pip</exec_depend>
  <!-- OSQP (law: mpc). rosdistro's rosdep/python.yaml has no osqp key yet (neither
       python3-osqp nor python3-osqp-pip); this is the key its convention gives for the
       pip package osqp (pinned in requirements.txt). Until it is added there, skip the
       key in rosdep install and pip install osqp. -->
  <exec_depend>python3-osqp-pip</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>

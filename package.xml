<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>pam_manipulator</name>
  <version>0.1.0</version>
  <description>
    Identification and adaptive self-tuning control of a pneumatic artificial muscle (PAM) joint:
    a simulated antagonistic PAM joint, offline ARX identification from rosbag2 data (least
    squares, simple GA, modified GA), an online MRLS estimator with adaptive directional
    forgetting, and self-tuning MVC / GPC / PID controllers (Anh and Nam, Engineering 3, 2011).
  </description>
  <maintainer email="maintainers@users.noreply.pammanipulator.example">pam_manipulator maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>trajectory_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <!-- ros2 launch pam_manipulator pam_loop.launch.xml (the XML launch frontend) -->
  <exec_depend>ros2launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>launch_xml</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <!-- rosbags is not in rosdep's base keys; it installs from PyPI (pip install rosbags). -->
  <exec_depend>python3-rosbags-pip</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>

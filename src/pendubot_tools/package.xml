<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>pendubot_tools</name>
  <version>0.1.0</version>
  <description>The pendubot command and its tools: gain design, plots, identification, benchmarks, and ros2cli-like param/topic/service/run.</description>
  <maintainer email="pendubot@example.org">pendubot maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>pendubot_bringup</exec_depend>
  <exec_depend>pendubot_bag</exec_depend>
  <exec_depend>pendubot_model</exec_depend>
  <exec_depend>pendubot_control</exec_depend>
  <exec_depend>pendubot_sim</exec_depend>
  <exec_depend>pendubot_common</exec_depend>
  <exec_depend>pendubot_msgs</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>builtin_interfaces</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-yaml</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>

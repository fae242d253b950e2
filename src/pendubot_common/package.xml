<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>pendubot_common</name>
  <version>0.1.0</version>
  <description>ROS plumbing shared by the pendubot nodes: how a node process spins and shuts down, and the executor it uses.</description>
  <maintainer email="pendubot@example.org">pendubot maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>pendubot_model</exec_depend>
  <exec_depend>pendubot_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>

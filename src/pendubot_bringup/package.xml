<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>pendubot_bringup</name>
  <version>0.1.0</version>
  <description>Pendubot bring-up: launch descriptions, configuration, and the graph launcher (pendubot up) that starts the nodes as separate processes.</description>
  <maintainer email="pendubot@example.org">pendubot maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>pendubot_model</exec_depend>
  <exec_depend>pendubot_control</exec_depend>
  <exec_depend>pendubot_sim</exec_depend>
  <exec_depend>pendubot_driver</exec_depend>
  <exec_depend>pendubot_bag</exec_depend>
  <exec_depend>pendubot_msgs</exec_depend>
  <exec_depend>pendubot_common</exec_depend>
  <exec_depend>rclpy</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>std_srvs</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>launch</exec_depend>
  <exec_depend>launch_ros</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <!-- the live view's Foxglove WebSocket server (view.py): pip install foxglove-sdk -->
  <exec_depend>python3-foxglove-sdk-pip</exec_depend>
  <exec_depend>std_msgs</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>

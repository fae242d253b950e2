<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>pendubot_bag</name>
  <version>0.1.0</version>
  <description>rosbag2-compatible MCAP bags without rosbag2: writer, reader, reindex, info, and the bag_recorder and bag_player nodes (pendubot bag ...).</description>
  <maintainer email="pendubot@example.org">pendubot maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>pendubot_common</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <!-- pip only (requirements.txt): the MCAP container library -->
  <exec_depend>python3-mcap-pip</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>

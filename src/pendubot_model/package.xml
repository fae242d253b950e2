<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>pendubot_model</name>
  <version>0.1.0</version>
  <description>Pendubot plant model: parameter sets and their conversions, dynamics D C g and friction, energy, equilibria, linearisation, RK4 integrator. Pure Python, no ROS.</description>
  <maintainer email="pendubot@example.org">pendubot maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>

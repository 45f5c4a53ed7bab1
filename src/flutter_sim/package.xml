<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>flutter_sim</name>
  <version>0.1.0</version>
  <description>Aeroelastic core (structure, flaps, unsteady aerodynamics, ROM, flutter analysis) and the plant and recorder nodes.</description>
  <maintainer email="flutter-loop@example.com">Flutter loop team</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>flutter_msgs</exec_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>

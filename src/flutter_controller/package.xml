<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>flutter_controller</name>
  <version>0.1.0</version>
  <description>LQG flutter-suppression design, the controller interface and built-in controllers, the controller node, and the project CLI.</description>
  <maintainer email="flutter-loop@example.com">Flutter loop team</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>flutter_msgs</exec_depend>
  <exec_depend>flutter_sim</exec_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>

<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>evshield</name>
  <version>0.1.0</version>
  <description>EV-Shield tooling: the topic contract, the scenario launcher (evshield run), the
    crash-safe recorder, replay and evaluation, run metrics and paper-style plots.</description>
  <maintainer email="evshield@example.org">EV-Shield team</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>std_msgs</exec_depend>
  <exec_depend>sensor_msgs</exec_depend>
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>diagnostic_msgs</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>offline_synthesis</exec_depend>
  <exec_depend>grid_sim_node</exec_depend>
  <exec_depend>observer_node</exec_depend>
  <exec_depend>defender_node</exec_depend>
  <exec_depend>cms_ocpp_bridge</exec_depend>
  <exec_depend>attacker_node</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>

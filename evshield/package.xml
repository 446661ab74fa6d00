<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>evshield</name>
  <version>0.1.0</version>
  <description>EV-Shield tools (the top layer): the scenario launcher (evshield run), the
    crash-safe recorder, replay and evaluation, run metrics and paper-style plots.</description>
  <maintainer email="evshield@example.org">EV-Shield team</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>rcl_interfaces</exec_depend>
  <exec_depend>ament_index_python</exec_depend>
  <exec_depend>evshield_base</exec_depend>
  <exec_depend>offline_synthesis</exec_depend>
  <exec_depend>grid_sim_node</exec_depend>
  <exec_depend>observer_node</exec_depend>
  <exec_depend>defender_node</exec_depend>
  <exec_depend>cms_ocpp_bridge</exec_depend>
  <exec_depend>evcs_sim</exec_depend>
  <exec_depend>attacker_node</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-matplotlib</exec_depend>
  <exec_depend>python3-pil</exec_depend>
  <exec_depend>python3-psutil</exec_depend>
  <exec_depend>python3-setproctitle</exec_depend>
  <exec_depend>python3-mcap-pip</exec_depend>
  <exec_depend>python3-rosbags-pip</exec_depend>
  <exec_depend>python3-foxglove-sdk-pip</exec_depend>
  <exec_depend>python3-distributed-pip</exec_depend>

  <test_depend>python3-pytest</test_depend>
  <test_depend>python3-mcap-ros2-support-pip</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>

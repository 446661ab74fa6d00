<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>cms_ocpp_bridge</name>
  <version>0.1.0</version>
  <description>CMS bridge: splits defender commands over EVCS clusters as OCPP 2.1 SetChargingProfile requests and models delay and uncertainty, or runs an OCPP 2.1 CSMS on a real WebSocket.</description>
  <maintainer email="evshield@example.com">EV-Shield</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>evshield_base</exec_depend>
  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-jsonschema</exec_depend>
  <exec_depend>python3-ocpp-pip</exec_depend>
  <exec_depend>python3-websockets-pip</exec_depend>
  <exec_depend>python3-cryptography</exec_depend>
  <exec_depend>python3-uvloop</exec_depend>

  <test_depend>python3-hypothesis</test_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>

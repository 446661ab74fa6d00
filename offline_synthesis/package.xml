<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>offline_synthesis</name>
  <version>0.1.0</version>
  <description>EV-Shield offline numerics, no ROS: the grid case and its linearization (ANDES),
    Hankel reduction, observer, LMI synthesis, verification, margins, tuning, gain files.
    Keys ending in -pip are PyPI packages, pinned in the repository's requirements.txt.</description>
  <maintainer email="evshield@example.org">EV-Shield team</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>python3-numpy</exec_depend>
  <exec_depend>python3-scipy</exec_depend>
  <exec_depend>python3-yaml</exec_depend>
  <exec_depend>python3-andes-pip</exec_depend>
  <exec_depend>python3-control-pip</exec_depend>
  <exec_depend>python3-cvxpy-pip</exec_depend>
  <exec_depend>python3-kvxopt-pip</exec_depend>
  <exec_depend>python3-slycot-pip</exec_depend>
  <exec_depend>python3-threadpoolctl-pip</exec_depend>

  <test_depend>python3-numba-pip</test_depend>
  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>

<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>affine_nh_offline</name>
  <version>0.1.0</version>
  <description>Offline command line of affine_nh (scripts/simulate.sh): the core closed loop, its figures and, with --bag, a bag (no ROS imports).</description>
  <maintainer email="maintainers@example.com">affine_nh maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>affine_nh_core</exec_depend>
  <exec_depend>affine_nh_bag</exec_depend>  <!-- for the option bag -->

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>

<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>affine_nh_bag</name>
  <version>0.1.0</version>
  <description>ROS-free library of affine_nh bags (rosbag2 layout, MCAP): writing, reading, repair, analysis; bag.sh and analyze.sh.</description>
  <maintainer email="maintainers@example.com">affine_nh maintainers</maintainer>
  <license>Apache-2.0</license>

  <!-- No rclpy: the ROS nodes over this library are in affine_nh_bag_nodes. -->
  <exec_depend>affine_nh_msgs</exec_depend>  <!-- the .msg files whose text every bag carries -->
  <exec_depend>affine_nh_core</exec_depend>  <!-- the analysis: Timeseries, summarize, plots -->
  <exec_depend>std_msgs</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>

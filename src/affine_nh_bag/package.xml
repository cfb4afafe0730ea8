<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>affine_nh_bag</name>
  <version>0.1.0</version>
  <description>MCAP recording (rosbag2 layout), replay, repair, and analysis of affine_nh runs.</description>
  <maintainer email="maintainers@example.com">affine_nh maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>affine_nh_msgs</exec_depend>
  <exec_depend>affine_nh_core</exec_depend>
  <exec_depend>affine_nh_ros</exec_depend>  <!-- the node parameters' list, checked by the controller replay -->
  <exec_depend>affine_nh_controller</exec_depend>  <!-- the controller replay: controller_node -->
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>

<?xml version="1.0"?>
<?xml-model href="http://download.ros.org/schema/package_format3.xsd" schematypens="http://www.w3.org/2001/XMLSchema"?>
<package format="3">
  <name>affine_nh_bag_nodes</name>
  <version>0.1.0</version>
  <description>ROS nodes over the affine_nh_bag library: recorder_node and replay_node.</description>
  <maintainer email="maintainers@example.com">affine_nh maintainers</maintainer>
  <license>Apache-2.0</license>

  <exec_depend>rclpy</exec_depend>
  <exec_depend>affine_nh_msgs</exec_depend>
  <exec_depend>affine_nh_bag</exec_depend>
  <exec_depend>affine_nh_ros</exec_depend>  <!-- the topic table; the node parameters checked by the controller replay -->
  <exec_depend>affine_nh_controller</exec_depend>  <!-- the controller replay: controller_node and its parameters -->
  <exec_depend>rosgraph_msgs</exec_depend>
  <exec_depend>std_msgs</exec_depend>

  <test_depend>python3-pytest</test_depend>

  <export>
    <build_type>ament_python</build_type>
  </export>
</package>

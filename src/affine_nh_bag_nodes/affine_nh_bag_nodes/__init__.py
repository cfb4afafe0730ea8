"""The ROS layer of affine_nh bags (rclpy): recorder_node, replay_node, their QoS mapping and the recorder benchmark."""

"""The ROS layer every node of the suite shares: topics and QoS, message conversions, parameters, executor."""

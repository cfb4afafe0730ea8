"""ROS-free library of affine_nh bags (rosbag2 layout, MCAP): write, read, repair, analyse; the nodes are in affine_nh_bag_nodes."""

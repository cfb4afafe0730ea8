"""MCAP recording (rosbag2 layout), replay, repair, and analysis of affine_nh runs."""

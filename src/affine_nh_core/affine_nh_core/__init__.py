"""Mathematics of affine_nh: constrained models, exact plant, adaptive controller, references, offline closed loop (no ROS imports)."""

"""The offline command line (scripts/simulate.sh) above affine_nh_core and the affine_nh_bag library (no ROS imports)."""

"""Mathematics of affine_nh: constrained models, exact plant, adaptive controller, references, offline closed loop (no ROS imports).

Modules: errors, inputs (files a user names, the YAML loader), outputs (writing files), model, boat,
wheeled_robot, plant, controller, reference, config, closed_loop,
plots (matplotlib, imported only when used), batch.  See docs/core.md.
The command line (scripts/simulate.sh) is above the core, in affine_nh_offline.
"""

__version__ = "0.1.0"

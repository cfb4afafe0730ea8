"""Mathematics of affine_nh: constrained models, exact plant, adaptive controller, references, offline closed loop (no ROS imports).

Modules: errors, model, boat, wheeled_robot, plant, controller, reference, config, closed_loop,
plots (matplotlib, imported only when used), batch, cli.  See docs/core.md.
"""

__version__ = "0.1.0"

"""test/mavlink: the pymavlink-only modules of affine_nh_sim import without a build too."""

import sys
from pathlib import Path

try:
    import affine_nh_sim.mavlink_link  # noqa: F401  (the colcon-built package)
except ImportError:
    sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "src" / "affine_nh_sim"))

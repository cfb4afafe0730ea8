"""The suite's run nodes (plant, controller, trajectory) in one process on one executor.

`scripts/run_sim.sh --processes one` starts it; the recorder stays its own process (the bag
transport). The same --ros-args as the three nodes take: a -p applies to every node, and a node
parameter only to the node that declares it. Exit status as run_sim.sh gives for three processes:
0 when the plant ends the run, the ending node's status otherwise, named on stderr.
"""
from __future__ import annotations

from affine_nh_controller.controller_node import ControllerNode
from affine_nh_controller.trajectory_node import TrajectoryNode
from affine_nh_ros.executor import run_nodes
from affine_nh_sim.plant_node import PlantNode

#: built in this order: the plant comes last, as run_sim.sh starts it after the others
SUITE = (ControllerNode, TrajectoryNode, PlantNode)


def main(args=None) -> int:
    return run_nodes(SUITE, args)


if __name__ == "__main__":
    raise SystemExit(main())

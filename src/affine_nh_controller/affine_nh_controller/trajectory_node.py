"""trajectory_node: streams the desired motion z_d(t) of affine_nh_core's references as `reference`.

Also publishes the desired configuration path q_d (eq. 7 integrated along z_d, from
reference.q_d0) once as nav_msgs/Path on `desired_path` (transient local, for viewers; decimated, at
most PATH_MAX_POSES poses over the first PATH_MAX_SAMPLES periods), and fills Reference.q_d with it.
References and q_d are computed on demand a block at a time (affine_nh_core ReferenceGrid): the
node's memory does not grow with run.duration.

mode:=lockstep (default)  on /clock at t_k makes sure the References for t_k ... t_{k+64} are
    published (in bursts of 32), so that the controller already holds the reference when a state comes.
mode:=realtime  a timer at publish_rate_hz publishes the sample t_k = k Ts nearest to now - t0
    (stamped t0 + t_k), where t0 is the stamp of the first state received (so the reference starts
    with the plant; start_on_first_state:=false starts it when the node starts). Until that state
    comes it warns every FIRST_STATE_WARN_S s while a state publisher is on the graph (none is published).
run_nodes (scripts/run_sim.sh sets it): the node names of the run; an endpoint of any other node on
    the suite's topics ends this node with exit 1 (affine_nh_ros.graph_guard.GraphGuard: two runs never mix).
"""
from __future__ import annotations

import time

import numpy as np
from affine_nh_core.config import build_model, build_reference
from affine_nh_core.reference import GRID_BLOCK, ReferenceGrid, ReferenceSample
from affine_nh_msgs.msg import ConstrainedState, Reference
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import Path
from rclpy.node import Node
from rclpy.task import Future
from rosgraph_msgs.msg import Clock

from affine_nh_ros.conversions import (fill_reference_msg, ns_to_stamp, planar_pose_indices, stamp_to_ns,
                                       step_index, step_time_ns, yaw_to_quaternion)
from affine_nh_ros.executor import run_node
from affine_nh_ros.graph_guard import GraphGuard
from affine_nh_ros.parameters import ConfigParameters, declare_node_parameter
from affine_nh_ros.scheduling import apply_scheduling
from affine_nh_ros.topics import (CLOCK_TOPIC, DATA_QOS, DEFAULT_NAMESPACE, DESIRED_PATH_TOPIC, LATCHED_QOS, MODES,
                                  REFERENCE_TOPIC, STATE_TOPIC, output_qos)


class TrajectoryNode(Node):
    NODE_NAME = "trajectory_node"
    #: lockstep: references published this many periods ahead of /clock (below the reference QoS depth)
    LOCKSTEP_LEAD = 64
    #: desired_path: at most this many poses, over at most this many periods of the start of the run
    PATH_MAX_POSES = 5000
    PATH_MAX_SAMPLES = 20 * GRID_BLOCK
    #: realtime: s without a first state, once a state publisher is on the graph, before each warning
    FIRST_STATE_WARN_S = 5.0

    def __init__(self, node_name: str = NODE_NAME, *, namespace: str = DEFAULT_NAMESPACE, **kwargs: object):
        super().__init__(node_name, namespace=namespace, **kwargs)   # kwargs: rclpy Node's (parameter_overrides, ...)
        self.params = ConfigParameters(self)
        config = self.params.config
        # default, meaning, range or choices of each: affine_nh_core/parameters.yaml
        self.mode = declare_node_parameter(self, "mode", choices=MODES)
        apply_scheduling(self)
        self.rate_hz = float(config.run.control_rate_hz)
        self.publish_rate_hz = declare_node_parameter(self, "publish_rate_hz", self.rate_hz)
        self.path_rate_hz = declare_node_parameter(self, "path_rate_hz")
        self.start_on_first_state = declare_node_parameter(self, "start_on_first_state")
        self.frame_id = declare_node_parameter(self, "frame_id")

        self.model = build_model(config)
        self.reference = build_reference(config)
        self.samples = config.samples
        # t_k = k Ts, the blocks of the offline loop (bit-identical values), and q_d on the same grid
        self.grid = ReferenceGrid(self.model, self.reference, config.reference.q_d0, config.control_period,
                                  self.samples)

        self.reference_pub = self.create_publisher(Reference, REFERENCE_TOPIC, output_qos(self.mode))
        self.path_pub = self.create_publisher(Path, DESIRED_PATH_TOPIC, LATCHED_QOS)
        self.msg = Reference()
        self.published_k = -1             # lockstep: highest k sent
        self.last_clock_k = -1
        self.t0_ns = None                 # realtime: stamp of t = 0
        if self.mode == "lockstep":
            self.create_subscription(Clock, CLOCK_TOPIC, self.on_clock, DATA_QOS)
        else:
            if self.start_on_first_state:
                self.state_sub = self.create_subscription(ConstrainedState, STATE_TOPIC, self.on_first_state,
                                                          DATA_QOS)
                self.state_matched_at = None   # monotonic s when the subscription first matched a publisher
                self.first_state_since = None  # monotonic s since a state publisher is on the graph
                self.first_state_warned = 0.0
                self.first_state_timer = self.create_timer(0.1, self.check_first_state)
            else:
                self.t0_ns = self.get_clock().now().nanoseconds
            self.timer = self.create_timer(1.0 / self.publish_rate_hz, self.on_timer)
        self.publish_path()
        run_nodes = declare_node_parameter(self, "run_nodes")
        self.exit_code = 0
        self.done = Future()
        if run_nodes:
            self.guard = GraphGuard(self, [n.strip() for n in run_nodes.split(",") if n.strip()], self.fail)
        self.get_logger().info(f"reference {type(self.reference).__name__} ({config.reference.type}), "
                               f"mode={self.mode}, {self.samples} samples over {config.run.duration:g} s")

    # ---- samples ----------------------------------------------------------------------------
    def sample_k(self, k: int) -> tuple[ReferenceSample, np.ndarray | None]:
        """The reference at t_k = k Ts (from the grid within the run, evaluated beyond it)."""
        if 0 <= k < self.samples:
            return self.grid.row(k)
        return self.reference.sample(k * (1.0 / self.rate_hz)), None

    def publish_k(self, k: int, stamp_ns: int) -> None:
        sample, q_d = self.sample_k(k)
        self.reference_pub.publish(fill_reference_msg(self.msg, sample, stamp_ns, self.frame_id, q_d))

    # ---- lockstep ---------------------------------------------------------------------------
    def on_clock(self, msg: Clock) -> None:
        """Keep the references for t_k ... t_(k+LOCKSTEP_LEAD) published, in bursts of half the lead.

        Off the loop's critical path: the controller holds each reference before its state comes,
        and back-to-back publications cost a fraction of one per period.
        """
        k = step_index(stamp_to_ns(msg.clock), self.rate_hz)
        repeated = k <= self.last_clock_k          # the plant re-published: send the window again
        self.last_clock_k = max(k, self.last_clock_k)
        if not repeated and self.published_k - k >= self.LOCKSTEP_LEAD // 2:
            return
        first = k if repeated else max(k, self.published_k + 1)
        last = min(k + self.LOCKSTEP_LEAD, self.samples - 1)
        for j in range(first, max(last, k) + 1):
            self.publish_k(j, step_time_ns(j, self.rate_hz))
        self.published_k = max(self.published_k, last, k)

    # ---- realtime ---------------------------------------------------------------------------
    def on_first_state(self, msg: ConstrainedState) -> None:
        if self.t0_ns is None:
            self.t0_ns = stamp_to_ns(msg.header.stamp)
            matched = "" if self.state_matched_at is None else \
                f", {time.monotonic() - self.state_matched_at:.3f} s after the subscription matched"
            self.get_logger().info(f"first state received (stamp {self.t0_ns} ns, taken "
                                   f"{(self.get_clock().now().nanoseconds - self.t0_ns) / 1e6:.1f} ms after it{matched}): "
                                   "the reference starts at its stamp")
            self.destroy_timer(self.first_state_timer)
            self.destroy_subscription(self.state_sub)

    def check_first_state(self) -> None:
        """Realtime, before the first state: say when the state subscription matches, and warn while a state
        publisher is on the graph but no state came (the reference starts at the first state: none is published)."""
        now = time.monotonic()
        matched = self.state_sub.get_publisher_count()
        if matched and self.state_matched_at is None:
            self.state_matched_at = now
            self.get_logger().info(f"state subscription matched {matched} publisher(s); waiting for the first state")
        on_graph = self.count_publishers(self.state_sub.topic_name)
        if not (matched or on_graph):
            return                     # no plant yet: nothing to wait for
        self.first_state_since = self.first_state_since or now
        waited = now - self.first_state_since
        if waited < self.FIRST_STATE_WARN_S or now - self.first_state_warned < self.FIRST_STATE_WARN_S:
            return
        self.first_state_warned = now
        self.get_logger().warning(
            f"no state received {waited:.1f} s after a publisher on {self.state_sub.topic_name} appeared on the graph "
            f"({on_graph} there, {matched} matched by this subscription): no reference is published, since it starts "
            "at the first state's stamp (a starved process, or discovery that did not complete?)")

    def on_timer(self) -> None:
        """The sample of the control grid nearest to now (stamped with its own time t0 + k Ts)."""
        if self.t0_ns is None:
            return
        now_ns = self.get_clock().now().nanoseconds
        k = step_index(now_ns - self.t0_ns, self.rate_hz)
        if k < 0:
            return
        self.publish_k(k, self.t0_ns + step_time_ns(k, self.rate_hz))

    def fail(self, message: str) -> None:
        """End the node with exit 1 (GraphGuard: the run's data would mix)."""
        self.get_logger().error(message)
        self.exit_code = 1
        if not self.done.done():
            self.done.set_result(True)

    # ---- path -------------------------------------------------------------------------------
    def publish_path(self) -> None:
        try:
            ix, iy, ih = planar_pose_indices(self.model)
        except Exception as exc:  # noqa: BLE001 - a model without x, y: no path to show
            self.get_logger().warning(f"no desired_path: {exc}")
            return
        end = min(self.samples, self.PATH_MAX_SAMPLES)
        stride = max(1, int(round(self.rate_hz / self.path_rate_hz)), -(-end // self.PATH_MAX_POSES))
        if end < self.samples:
            self.get_logger().info(f"desired_path shows the first {end / self.rate_hz:g} s of the run")
        path = Path()
        path.header.frame_id = self.frame_id
        for k in list(range(0, end, stride)) + ([end - 1] if (end - 1) % stride else []):
            pose = PoseStamped()
            pose.header.frame_id = self.frame_id
            ns_to_stamp(step_time_ns(k, self.rate_hz), pose.header.stamp)
            q = self.grid.row(k)[1]
            pose.pose.position.x = float(q[ix])
            pose.pose.position.y = float(q[iy])
            yaw_to_quaternion(float(q[ih]) if ih is not None else 0.0, pose.pose.orientation)
            path.poses.append(pose)
        self.path_pub.publish(path)


def main(args=None) -> int:
    return run_node(TrajectoryNode, args)


if __name__ == "__main__":
    raise SystemExit(main())

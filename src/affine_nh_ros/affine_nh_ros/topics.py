"""The suite's topics, their message types and QoS: the one table every node and the recorder use.

Topic names are relative, so they live under the node namespace (default /affine_nh, change it
with `--ros-args -r __ns:=/other`); /clock is absolute. QoS follows docs/architecture.md.
"""
from __future__ import annotations

from typing import NamedTuple

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

DEFAULT_NAMESPACE = "/affine_nh"

STATE_TOPIC = "state"
REFERENCE_TOPIC = "reference"
CONTROL_INPUT_TOPIC = "control_input"
CONTROLLER_STATUS_TOPIC = "controller_status"
POSE_TOPIC = "pose"
ODOM_TOPIC = "odom"
DESIRED_PATH_TOPIC = "desired_path"
CLOCK_TOPIC = "/clock"
BRIDGE_STATUS_TOPIC = "bridge_status"
RAW_TELEMETRY_TOPIC = "vehicle/local_ned"
COMMAND_TOPIC = "vehicle/command"
RECORDER_STATUS_TOPIC = "recorder_status"


class TopicType(NamedTuple):
    """What a topic carries: the message type (pkg/msg/Type) and whether it is latched (LATCHED_QOS)."""
    type: str
    latched: bool = False


#: the topics of a run (docs/interfaces.md), in this order: what the recorder subscribes to before the
#: nodes start (suite:=true; the order is the bag's channel order) and what GraphGuard watches for
#: endpoints of other nodes
SUITE_TOPICS: dict[str, TopicType] = {
    STATE_TOPIC: TopicType("affine_nh_msgs/msg/ConstrainedState"),
    REFERENCE_TOPIC: TopicType("affine_nh_msgs/msg/Reference"),
    CONTROL_INPUT_TOPIC: TopicType("affine_nh_msgs/msg/ControlInput"),
    CONTROLLER_STATUS_TOPIC: TopicType("affine_nh_msgs/msg/ControllerStatus"),
    POSE_TOPIC: TopicType("geometry_msgs/msg/PoseStamped"),
    ODOM_TOPIC: TopicType("nav_msgs/msg/Odometry"),
    DESIRED_PATH_TOPIC: TopicType("nav_msgs/msg/Path", latched=True),
    CLOCK_TOPIC: TopicType("rosgraph_msgs/msg/Clock"),
}
#: the vehicle bridge's own topics (it publishes state, pose and odom in the plant's place), DATA_QOS:
#: its status, the raw telemetry in the autopilot's local NED frame, each MAVLink command sent
BRIDGE_TOPICS: dict[str, TopicType] = {
    BRIDGE_STATUS_TOPIC: TopicType("affine_nh_msgs/msg/BridgeStatus"),
    RAW_TELEMETRY_TOPIC: TopicType("nav_msgs/msg/Odometry"),
    COMMAND_TOPIC: TopicType("sensor_msgs/msg/Joy"),
}
#: the recorder's RecorderStatus (keep last 10)
RECORDER_TOPICS: dict[str, TopicType] = {RECORDER_STATUS_TOPIC: TopicType("affine_nh_msgs/msg/RecorderStatus")}
#: every topic of the suite
TOPICS: dict[str, TopicType] = {**SUITE_TOPICS, **BRIDGE_TOPICS, **RECORDER_TOPICS}

# reliable, volatile, keep last 100: the data topics (state, reference, control_input, status, pose, odom,
# /clock). The depth is a 0.1 s buffer at 1 kHz for a subscriber that falls behind (a recorder): a
# reliable writer drops a sample for a reader only once it has left the writer's history.
DATA_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100,
                      reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
# reliable, volatile, keep last 5000: the publishers of a lock-step run. The loop runs faster than real
# time, as fast as plant and controller allow, and a reader in Python that records several topics
# (a recorder, a test probe) can fall behind it under load: 1000 samples lost periods of a run on a
# loaded 2-core machine (one process, 1-3 simulated s per wall s); 5000 (5 s of simulated time at
# 1 kHz, about 1 MB per topic) keep such a reader lossless through seconds of lag. A longer stall loses
# periods, and the analysis then says the run is incomplete (run_sim.sh exit 1). Depth is not matched.
LOCKSTEP_OUTPUT_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=5000,
                                 reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
# reliable, volatile, keep last 1: what a realtime node reads (the newest sample wins; a node that
# fell behind never works through a backlog of old states). Compatible with DATA_QOS publishers.
LATEST_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                        reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.VOLATILE)
# reliable, transient local, keep last 1: the desired path (late joiners such as a viewer get it)
LATCHED_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                         reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)

MODES = ("lockstep", "realtime")


def input_qos(mode: str) -> QoSProfile:
    """Subscriptions to state / reference / control_input: every sample in lockstep, the newest in realtime."""
    return LATEST_QOS if mode == "realtime" else DATA_QOS


def output_qos(mode: str) -> QoSProfile:
    """Publishers of the data topics: keep last 100 in realtime, 5000 in lockstep (see LOCKSTEP_OUTPUT_QOS)."""
    return LOCKSTEP_OUTPUT_QOS if mode == "lockstep" else DATA_QOS


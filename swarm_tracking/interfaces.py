"""The project's interfaces, one home each (docs/architecture.md §2, §5): the topics of a run with
their message types, the launcher's handshake topics, the files of a run directory, and the exit
codes of the command-line tools. Plain constants: no rclpy, importable from every layer.

QoS profiles live in :mod:`swarm_tracking.ros.qos` (they need rclpy).
"""

from __future__ import annotations

# ---------------------------------------------------------------------------------------------
# Topics (§2). Types are ROS 2 type names as the graph and rosbag2 spell them.

#: world_sim's global topics
WORLD_TOPICS: dict[str, str] = {
    "/clock": "rosgraph_msgs/msg/Clock",
    "/world/robots": "geometry_msgs/msg/PoseArray",
    "/world/targets": "geometry_msgs/msg/PoseArray",
    "/world/markers": "visualization_msgs/msg/MarkerArray",
    "/diagnostics": "diagnostic_msgs/msg/DiagnosticArray",
}

#: per-robot topic names, relative to /robot_i (the nodes use these, never a literal)
IR_SWEEP = "ir/sweep"
IR_SCAN = "ir/scan"
CAMERA_IMAGE = "camera/image_raw"
CAMERA_INFO = "camera/camera_info"
CAMERA_FEATURES = "camera/features"
OBSERVATION_NEIGHBORS = "observation/neighbors"
OBSERVATION_TARGETS = "observation/targets"
TRACKING_NEIGHBORS = "tracking/neighbors"
TRACKING_TARGET = "tracking/target"
INTERACTION_GOAL = "interaction/goal"
ODOM = "odom"
TARGET_ESTIMATE = "tracking/target_estimate"
ODOM_EKF = "odom_ekf"  # nekf_estimator's shadow plain EKF (parameter shadow_ekf): odom's form, for comparison
TARGET_ESTIMATE_EKF = "tracking/target_estimate_ekf"  # ... and tracking/target_estimate's
CMD_VEL = "cmd_vel"
WHEEL_STATE = "wheels/state"
WHEEL_COMMAND = "wheels/command"
SERVO_STATUS = "servo/status"

#: per robot, relative to /robot_i
ROBOT_TOPICS: dict[str, str] = {
    IR_SWEEP: "sensor_msgs/msg/LaserScan",
    IR_SCAN: "sensor_msgs/msg/LaserScan",
    CAMERA_IMAGE: "sensor_msgs/msg/Image",
    CAMERA_INFO: "sensor_msgs/msg/CameraInfo",
    CAMERA_FEATURES: "sensor_msgs/msg/PointCloud2",
    OBSERVATION_NEIGHBORS: "geometry_msgs/msg/PoseArray",
    OBSERVATION_TARGETS: "geometry_msgs/msg/PoseArray",
    TRACKING_NEIGHBORS: "geometry_msgs/msg/PoseArray",
    TRACKING_TARGET: "geometry_msgs/msg/PointStamped",
    INTERACTION_GOAL: "geometry_msgs/msg/PointStamped",
    ODOM: "nav_msgs/msg/Odometry",
    TARGET_ESTIMATE: "nav_msgs/msg/Odometry",
    ODOM_EKF: "nav_msgs/msg/Odometry",
    TARGET_ESTIMATE_EKF: "nav_msgs/msg/Odometry",
    CMD_VEL: "geometry_msgs/msg/TwistStamped",
    WHEEL_STATE: "sensor_msgs/msg/JointState",
    WHEEL_COMMAND: "sensor_msgs/msg/JointState",
    SERVO_STATUS: "diagnostic_msgs/msg/DiagnosticArray",
}

#: published by world_sim into each robot's namespace: what a robot's nodes consume
SENSOR_TOPICS = ("ir/sweep", "camera/image_raw", "camera/camera_info", "wheels/state")

#: in the table, but a recorder does not wait for them before it says ready
#: (the shadow EKF's topics: only with filter nekf and shadow_ekf on)
OPTIONAL_TOPICS = ("servo/status", ODOM_EKF, TARGET_ESTIMATE_EKF)

#: world_sim's node, in the root namespace: the reader of every robot's wheels/command
WORLD_SIM_NODE = "/world_sim"

#: swarm_record's node, in the root namespace
RECORDER_NODE = "/swarm_record"

#: the status name of a node's connection report on /diagnostics is its fully qualified name and
#: this (ros.links; swarm_launch reads them, launcher.connection)
CONNECTION_SUFFIX = ": connection"

#: swarm_launch opens world_sim's start gate here once every robot and the recorder are ready
START_GATE = "/swarm_launch/start"
#: the recorder says here that it is subscribed to every expected topic
RECORDER_READY = "/recorder/ready"


def robot_namespace(index: int) -> str:
    """The namespace of robot ``index``: ``/robot_<index>``."""
    return f"/robot_{index}"


# ---------------------------------------------------------------------------------------------
# A run directory (§5): what swarm_launch writes beside the bag.

SCENARIO_FILE = "scenario.yaml"  # the resolved scenario the run used
ROBOT_PARAMS_FILE = "robot_params.yaml"  # the --params-file every robot node got
LAUNCH_FILE = "launch.json"  # children (pid, argv, exit code, CPU, RSS)
SUMMARY_FILE = "summary.json"  # world_sim's summary
LOG_DIR = "logs"  # logs/<child>.log
REPORT_DIR = "report"  # swarm_report's report.json and figures

# ---------------------------------------------------------------------------------------------
# Exit codes of the command-line tools.

EXIT_OK = 0
EXIT_FAILURE = 1  # a child died, a run failed, a check did not hold
EXIT_USAGE = 2  # bad options, a bad scenario, input that cannot be read: one line says which
EXIT_INTERRUPTED = 130  # Ctrl-C / SIGTERM (128 + SIGINT)

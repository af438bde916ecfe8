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

#: per robot, relative to /robot_i
ROBOT_TOPICS: dict[str, str] = {
    "ir/sweep": "sensor_msgs/msg/LaserScan",
    "ir/scan": "sensor_msgs/msg/LaserScan",
    "camera/image_raw": "sensor_msgs/msg/Image",
    "camera/camera_info": "sensor_msgs/msg/CameraInfo",
    "camera/features": "sensor_msgs/msg/PointCloud2",
    "observation/neighbors": "geometry_msgs/msg/PoseArray",
    "observation/targets": "geometry_msgs/msg/PoseArray",
    "tracking/neighbors": "geometry_msgs/msg/PoseArray",
    "tracking/target": "geometry_msgs/msg/PointStamped",
    "interaction/goal": "geometry_msgs/msg/PointStamped",
    "odom": "nav_msgs/msg/Odometry",
    "tracking/target_estimate": "nav_msgs/msg/Odometry",
    "cmd_vel": "geometry_msgs/msg/TwistStamped",
    "wheels/state": "sensor_msgs/msg/JointState",
    "wheels/command": "sensor_msgs/msg/JointState",
    "servo/status": "diagnostic_msgs/msg/DiagnosticArray",
}

#: published by world_sim into each robot's namespace: what a robot's nodes consume
SENSOR_TOPICS = ("ir/sweep", "camera/image_raw", "camera/camera_info", "wheels/state")

#: in the table, but a recorder does not wait for them before it says ready
OPTIONAL_TOPICS = ("servo/status",)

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

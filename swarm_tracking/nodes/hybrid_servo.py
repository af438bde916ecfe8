"""hybrid_servo: the robot's velocity command by hybrid visual servoing.

Paper §5, eq. 2, Algorithm 1; ALGORITHMS D (this version without the target-velocity
feed-forward). Translation by PBVS towards the swarm goal r_ti (interaction/goal); rotation by
IBVS keeping the tracked target's point feature centred; PBVS on the estimator's predicted
target when the feature is lost or at the image margin; search when nothing is known; switching
with hysteresis (core.servo.HybridServo).

Inputs of one tick: interaction/goal, tracking/target (which target), tracking/target_estimate,
camera/features (the feature of that target: same class, nearest to it), odom, and
camera/camera_info (image size and focal length for the interaction matrix).
Publishes ``cmd_vel`` (geometry_msgs/Twist in base_link).

    ros2 run swarm_tracking hybrid_servo --ros-args -r __ns:=/robot_3
"""

from __future__ import annotations

import math

import numpy as np
from geometry_msgs.msg import PointStamped, Twist
from nav_msgs.msg import Odometry
from sensor_msgs.msg import CameraInfo, PointCloud2

from swarm_tracking.core.servo import CameraMount, HybridServo
from swarm_tracking.nodes import run_node
from swarm_tracking.ros import parse
from swarm_tracking.ros.robot_node import RobotNode


def target_estimate(msg: Odometry):
    """(x, y, vx, vy) in base_link, or None when the estimator has no target."""
    if not msg.child_frame_id:
        return None
    values, _ = parse.odometry(msg)
    return np.array([values[0], values[1], values[3], values[4]])


def tracked_feature(features: np.ndarray, target) -> tuple[float, float, float] | None:
    """The feature (u, v, radius) of the followed target: its class, nearest to its position."""
    if target is None or features is None or not len(features):
        return None
    same = features[features["class_id"] == target[2]]
    if not len(same):
        return None
    best = same[int(np.argmin(np.hypot(same["x"] - target[0], same["y"] - target[1])))]
    return float(best["u"]), float(best["v"]), float(best["radius"])


class HybridServoNode(RobotNode):
    def __init__(self, **node_kwargs):
        super().__init__("hybrid_servo", **node_kwargs)
        self.servo: HybridServo | None = None
        self.camera_size: tuple | None = None
        self.last_stamp_ns: int | None = None
        self.cmd_pub = self.create_output(Twist, "cmd_vel")
        keys = ["goal", "target", "estimate", "features", "odom", "info"]
        self.join = self.make_join(keys, self.on_tick, trigger="goal")
        self.subscribe_input(PointStamped, "interaction/goal", parse.point, self.join, "goal")
        self.subscribe_input(PointStamped, "tracking/target", parse.point, self.join, "target")
        self.subscribe_input(Odometry, "tracking/target_estimate", self._parse_estimate, self.join, "estimate")
        self.subscribe_input(PointCloud2, "camera/features", parse.features, self.join, "features")
        self.subscribe_input(Odometry, "odom", parse.odometry, self.join, "odom")
        self.subscribe_input(CameraInfo, "camera/camera_info", parse.camera_intrinsics, self.join, "info")

    @staticmethod
    def _parse_estimate(msg):
        return ("estimate", target_estimate(msg))

    def _servo_for(self, info: CameraInfo) -> HybridServo:
        size = (info.width, info.height, info.k[0])
        if self.servo is None or size != self.camera_size:
            p = self.params
            camera = CameraMount(width=int(info.width), height=int(info.height), hfov=2.0 * math.atan(info.width / 2.0 / info.k[0]),
                                 mount_x=p.camera_mount_x, mount_z=p.camera_mount_z)
            self.servo = HybridServo(
                camera, position_gain=p.position_gain, max_speed=p.max_speed, ibvs_gain=p.ibvs_gain, bearing_gain=p.bearing_gain,
                max_yaw_rate=p.max_yaw_rate, search_yaw_rate=p.search_yaw_rate, margin_enter_px=p.margin_enter_px,
                margin_exit_px=p.margin_exit_px, min_dwell_ticks=p.min_dwell_ticks, lost_after_ticks=p.lost_after_ticks,
                memory_ticks=p.memory_ticks, target_radius=p.target_radius,
            )
            self.camera_size = size
        return self.servo

    def on_tick(self, stamp_ns: int, inputs: dict) -> None:
        if inputs["info"] is None:
            if self.servo is None:  # nothing to servo with yet: stand still this tick
                self.cmd_pub.publish(Twist())
                return
            servo = self.servo
        else:
            servo = self._servo_for(inputs["info"])
        dt = (stamp_ns - self.last_stamp_ns) * 1e-9 if self.last_stamp_ns is not None and stamp_ns > self.last_stamp_ns else 0.05
        self.last_stamp_ns = stamp_ns
        goal = inputs["goal"][:2] if inputs["goal"] is not None else None
        estimate = inputs["estimate"][1] if inputs["estimate"] is not None else None
        feature = tracked_feature(inputs["features"], inputs["target"])
        twist, self.mode_name, self.feature_error = servo.step(goal, feature, estimate, dt)
        cmd = Twist()
        cmd.linear.x, cmd.linear.y, cmd.angular.z = (float(v) for v in twist)
        self.cmd_pub.publish(cmd)


def main(args=None) -> int:
    return run_node(HybridServoNode, args)

"""hybrid_servo: the robot's velocity command by hybrid visual servoing.

Paper §5, eq. 2, Algorithm 1; docs/algorithms.md D (core.servo.HybridServo): translation by PBVS
towards the swarm goal r_ti (interaction/goal); rotation by IBVS keeping the tracked target's
point feature centred, with the target-velocity feed-forward v_p_hat of eq. 2 taken from
tracking/target_estimate; PBVS on the estimator's predicted target when the feature is lost or
at the image margin; search when nothing is known; switching with hysteresis. Parameter
``strategy`` = ibvs / pbvs runs pure eq. 2 or pure PBVS instead (comparison runs).

Inputs of one tick: interaction/goal, tracking/target (which target), tracking/target_estimate,
camera/features (the feature of that target: same class, nearest to it), odom, and
camera/camera_info (image size and focal length for the interaction matrix). A followed target
the camera does not show is one the tracker remembers (docs/algorithms.md C.6): the robot turns to
where tracking/target puts it (core.servo.HybridServo.step's ``target_position``).

Depth Z of the interaction matrix (core.servo.DepthObserver): the IR range when the IR has a
return at the target's bearing, else the apparent size, else the observer's prediction. The
observation function puts the IR range into the target's position when it has one and the
size range otherwise (docs/algorithms.md A.5); the feature carries the size-based position, so (choice)
the tracked target's range differing from the feature's own size range by more than 1e-5 m
means "IR" (the same float32 numbers give the same range to ~1e-7 m otherwise).

Publishes, one of each per input tick, stamped with the tick:
- ``cmd_vel`` (geometry_msgs/TwistStamped, frame robot_i/base_link: twist.linear.x, twist.linear.y,
  twist.angular.z; stamped with the tick, as ros2_controllers take it from jazzy on);
- ``servo/status`` (diagnostic_msgs/DiagnosticArray, reliable): one DiagnosticStatus named
  ``hybrid_servo`` (hardware_id = the robot's namespace, level OK, WARN while searching,
  message = the mode) with KeyValues (numbers as decimal strings, "nan" when unknown):
  mode (ibvs | hybrid | pbvs | search | idle before the first camera_info), strategy,
  feature_u_err_px, feature_v_err_px (measured - desired, v_d = the desired range's row),
  feature_error_px (the servoed error's norm: u and v in ibvs, u alone otherwise), depth_m,
  depth_source (ir | size | estimate | observer | default), gain (lambda used),
  vp_hat_x, vp_hat_y (the target velocity estimate, base_link m/s; the feed-forward when
  feedforward is true), vp_img_u_hat, vp_img_v_hat (the point-feature velocity it causes, px/s),
  feedforward (true/false), cmd_vx, cmd_vy, cmd_wz, switches (mode switches so far), desired_v_px
  (v_d, the desired image row about the principal point: measured v = feature_v_err_px + v_d).
  swarm_report's ``report.servo_figures`` decodes it (Fig. 15, image feature error).

    ros2 run swarm_tracking hybrid_servo --ros-args -r __ns:=/robot_3
"""

from __future__ import annotations

import math

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PointStamped, TwistStamped
from nav_msgs.msg import Odometry
from sensor_msgs.msg import CameraInfo, PointCloud2

from swarm_tracking.core.camera import PinholeCamera
from swarm_tracking.core.servo import STRATEGIES, SURVEY_TURNS, DepthObserver, HybridServo, ServoConfig, ServoOutput
from swarm_tracking.interfaces import (
    CAMERA_FEATURES,
    CAMERA_INFO,
    CMD_VEL,
    INTERACTION_GOAL,
    ODOM,
    SERVO_STATUS,
    TARGET_ESTIMATE,
    TRACKING_TARGET,
)
from swarm_tracking.nodes import run_node
from swarm_tracking.ros import cdr, convert, parse
from swarm_tracking.ros.qos import RELIABLE
from swarm_tracking.ros.robot_node import RobotNode

#: |tracked range - feature size range| above this (m): the observation took the IR range.
IR_RANGE_TOLERANCE = 1e-5

#: KeyValue keys of servo/status, in order (the contract of the report's decoder).
STATUS_KEYS = (
    "mode",
    "strategy",
    "feature_u_err_px",
    "feature_v_err_px",
    "feature_error_px",
    "depth_m",
    "depth_source",
    "gain",
    "vp_hat_x",
    "vp_hat_y",
    "vp_img_u_hat",
    "vp_img_v_hat",
    "feedforward",
    "cmd_vx",
    "cmd_vy",
    "cmd_wz",
    "switches",
    "desired_v_px",
)


def tracked_feature(features: np.ndarray, target):
    """The feature row of the followed target: its class, nearest to its position (or None)."""
    if target is None or features is None or not len(features):
        return None
    same = features[features["class_id"] == target[2]]
    if not len(same):
        return None
    return same[int(np.argmin(np.hypot(same["x"] - target[0], same["y"] - target[1])))]


def ir_depth_of(target, feature_row, mount_x: float) -> float | None:
    """Camera depth of the target from the IR, or None when its range is the size-based one."""
    if target is None or feature_row is None:
        return None
    tracked_range = math.hypot(float(target[0]), float(target[1]))
    size_range = math.hypot(float(feature_row["x"]), float(feature_row["y"]))
    if abs(tracked_range - size_range) <= IR_RANGE_TOLERANCE:
        return None
    return float(target[0]) - mount_x


def _fmt(value) -> str:
    if type(value) is float:  # most of servo/status's values (speed: 18 a tick); the general path's result
        return f"{value:.6g}" if math.isfinite(value) else "nan"
    if isinstance(value, (bool, np.bool_)):
        return "true" if value else "false"
    if isinstance(value, str):
        return value
    value = float(value)
    return "nan" if not math.isfinite(value) else f"{value:.6g}"


def status_fields(
    hardware_id: str,
    out: ServoOutput | None,
    strategy: str,
    switches: int,
    desired_v_px: float = math.nan,
) -> tuple:
    """servo/status's one DiagnosticStatus as ``(level, name, message, hardware_id, [(key, value), ...])``
    (keys: STATUS_KEYS; out None = idle, nothing to servo with)."""
    if out is None:
        values = dict(
            mode="idle",
            strategy=strategy,
            depth_source="default",
            feedforward=False,
            switches=switches,
            desired_v_px=desired_v_px,
        )
    else:
        values = dict(
            mode=out.mode,
            strategy=strategy,
            feature_u_err_px=out.error_u,
            feature_v_err_px=out.error_v,
            feature_error_px=out.error_px,
            depth_m=out.depth,
            depth_source=out.depth_source,
            gain=out.gain,
            vp_hat_x=out.vp_hat[0],
            vp_hat_y=out.vp_hat[1],
            vp_img_u_hat=out.vp_image_hat[0],
            vp_img_v_hat=out.vp_image_hat[1],
            feedforward=out.feedforward,
            cmd_vx=out.twist[0],
            cmd_vy=out.twist[1],
            cmd_wz=out.twist[2],
            switches=switches,
            desired_v_px=desired_v_px,
        )
    pairs = list(zip(STATUS_KEYS, map(_fmt, [values.get(key, math.nan) for key in STATUS_KEYS])))
    level = DiagnosticStatus.OK if values["mode"] in ("ibvs", "hybrid", "pbvs") else DiagnosticStatus.WARN
    return level, "hybrid_servo", values["mode"], hardware_id, pairs


def status_message(
    stamp_ns: int,
    hardware_id: str,
    out: ServoOutput | None,
    strategy: str,
    switches: int,
    desired_v_px: float = math.nan,
) -> DiagnosticArray:
    """servo/status of one tick (keys: STATUS_KEYS; out None = idle, nothing to servo with)."""
    level, name, message, hardware_id, pairs = status_fields(hardware_id, out, strategy, switches, desired_v_px)
    status = DiagnosticStatus(name=name, hardware_id=hardware_id, level=level, message=message)
    status.values = [KeyValue(key=key, value=value) for key, value in pairs]
    msg = DiagnosticArray(status=[status])
    msg.header.stamp = convert.stamp_from_ns(stamp_ns)
    return msg


def status_cdr(stamp_ns: int, *args, **kwargs) -> bytes:
    """status_message serialised, built without the message objects (ros.cdr; nobody in the robot
    subscribes to servo/status: the recorder and tools get these bytes)."""
    return cdr.diagnostic_array(stamp_ns, [status_fields(*args, **kwargs)])


def servo_from_parameters(p, width: int, height: int, fx: float) -> HybridServo:
    """The hybrid servo (its config and depth observer) from the node's parameters p and the camera's
    image size and focal length fx (pixels; camera_info)."""
    camera = PinholeCamera.from_focal_length(width, height, fx, p.camera_mount_x, p.camera_mount_z)
    observer = DepthObserver(
        process_std=p.depth_process_std, ir_std=p.depth_ir_std, radius_std_px=p.depth_radius_std_px
    )
    config = ServoConfig(
        camera,
        position_gain=p.position_gain,
        max_speed=p.max_speed,
        ibvs_gain=p.ibvs_gain,
        bearing_gain=p.bearing_gain,
        max_yaw_rate=p.max_yaw_rate,
        search_yaw_rate=p.search_yaw_rate,
        margin_enter_px=p.margin_enter_px,
        margin_exit_px=p.margin_exit_px,
        min_dwell_ticks=p.min_dwell_ticks,
        lost_after_ticks=p.lost_after_ticks,
        memory_ticks=p.memory_ticks,
        target_radius=p.target_radius,
        strategy=p.strategy,
        feedforward=p.feedforward,
        translation_feedforward=p.translation_feedforward,
        feedforward_velocity_std=p.feedforward_velocity_std,
        initial_survey=p.initial_survey,
        survey_turn=p.survey_turn,
        desired_range=p.desired_range,
        gain_at_infinity=p.ibvs_gain_at_infinity if p.ibvs_gain_at_infinity >= 0.0 else None,
        gain_slope=p.ibvs_gain_slope,
    )
    return HybridServo(config, depth_observer=observer)


class HybridServoNode(RobotNode):
    #: the servo is built from its parameters at the first camera_info: all read_only
    CHOICES = {**RobotNode.CHOICES, "strategy": tuple(STRATEGIES), "survey_turn": SURVEY_TURNS}

    def __init__(self, **node_kwargs):
        super().__init__("hybrid_servo", **node_kwargs)
        self.servo: HybridServo | None = None
        self.camera_size: tuple | None = None
        self.last_stamp_ns: int | None = None
        self.last_output: ServoOutput | None = None
        self.cmd_pub = self.create_output(TwistStamped, CMD_VEL)
        # not part of the robot's chain (nobody inside the robot listens): a plain reliable publisher
        self.status_pub = self.create_record_output(DiagnosticArray, SERVO_STATUS, RELIABLE)
        keys = ["goal", "target", "estimate", "features", "odom", "info"]
        self.join = self.make_join(keys, self.on_tick, trigger="goal")
        # the chain's outputs arrive serialised (ros.cdr; RobotNode.subscribe_input's raw_parse)
        self.subscribe_input(PointStamped, INTERACTION_GOAL, parse.point, self.join, "goal", raw_parse=parse.point_cdr)
        self.subscribe_input(PointStamped, TRACKING_TARGET, parse.point, self.join, "target", raw_parse=parse.point_cdr)
        estimate_parsers = parse.target_estimate_parsers()
        self.subscribe_input(Odometry, TARGET_ESTIMATE, join=self.join, key="estimate", **estimate_parsers)
        self.subscribe_input(
            PointCloud2, CAMERA_FEATURES, parse.features, self.join, "features", raw_parse=parse.features_cdr
        )
        self.subscribe_input(Odometry, ODOM, parse.odometry, self.join, "odom", raw_parse=parse.odometry_cdr)
        self.subscribe_input(CameraInfo, CAMERA_INFO, join=self.join, key="info", **parse.camera_info_parsers())

    def _servo_for(self, info: CameraInfo) -> HybridServo:
        size = (info.width, info.height, info.k[0])
        if self.servo is None or size != self.camera_size:
            self.servo = servo_from_parameters(self.params, info.width, info.height, info.k[0])
            self.camera_size = size
        return self.servo

    def on_tick(self, stamp_ns: int, inputs: dict) -> None:
        hardware_id = self.hardware_id
        if inputs["info"] is None and self.servo is None:  # nothing to servo with yet: stand still this tick
            self.cmd_pub.publish(
                convert.twist_stamped((0.0, 0.0, 0.0), convert.stamp_from_ns(stamp_ns), self.frame("base_link"))
            )
            self.status_pub.publish(status_cdr(stamp_ns, hardware_id, None, self.params.strategy, 0))
            return
        servo = self.servo if inputs["info"] is None else self._servo_for(inputs["info"])
        dt = (
            (stamp_ns - self.last_stamp_ns) * 1e-9
            if self.last_stamp_ns is not None and stamp_ns > self.last_stamp_ns
            else 0.05
        )
        self.last_stamp_ns = stamp_ns
        goal = inputs["goal"][:2] if inputs["goal"] is not None else None
        estimate = inputs["estimate"][1] if inputs["estimate"] is not None else None
        velocity_covariance = inputs["estimate"][2] if inputs["estimate"] is not None else None
        row = tracked_feature(inputs["features"], inputs["target"])
        feature = None if row is None else (float(row["u"]), float(row["v"]), float(row["radius"]))
        ir_depth = ir_depth_of(inputs["target"], row, servo.camera.mount_x)
        yaw_rate = float(inputs["odom"][0][5]) if inputs["odom"] is not None else None  # the survey's own turn
        out = servo.step(
            goal,
            feature,
            estimate,
            dt,
            ir_depth=ir_depth,
            velocity_covariance=velocity_covariance,
            measured_yaw_rate=yaw_rate,
            target_position=None if inputs["target"] is None else inputs["target"][:2],
        )
        self.last_output = out
        self.cmd_pub.publish(convert.twist_stamped(out.twist, convert.stamp_from_ns(stamp_ns), self.frame("base_link")))
        self.status_pub.publish(
            status_cdr(
                stamp_ns, hardware_id, out, servo.strategy, servo.switch_count, servo.camera.fx * servo.desired_y
            )
        )


def main(args=None) -> int:
    return run_node(HybridServoNode, args)

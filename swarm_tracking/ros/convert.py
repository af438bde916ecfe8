"""numpy <-> ROS message conversion, the fast way (NOTES.md: array.array / bytes, never lists
or numpy arrays assigned to sequence fields)."""

from __future__ import annotations

import array
import math

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Pose, PoseArray
from sensor_msgs.msg import CameraInfo, Image, JointState, LaserScan

WHEEL_NAMES = ["wheel_0", "wheel_1", "wheel_2"]


def stamp_from_ns(ns: int) -> Time:
    return Time(sec=int(ns // 1_000_000_000), nanosec=int(ns % 1_000_000_000))


def ns_from_stamp(stamp: Time) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def laser_scan(ranges: np.ndarray, stamp: Time, frame_id: str, range_min: float, range_max: float, scan_time: float) -> LaserScan:
    """A 360 deg sweep, cell k at -pi + k * 2pi/K (sensors.ray_angles); 0 = no return."""
    cells = len(ranges)
    msg = LaserScan()
    msg.header.stamp, msg.header.frame_id = stamp, frame_id
    msg.angle_min = -math.pi
    msg.angle_increment = 2 * math.pi / cells
    msg.angle_max = -math.pi + (cells - 1) * msg.angle_increment
    msg.scan_time = float(scan_time)
    msg.time_increment = float(scan_time) / cells
    msg.range_min, msg.range_max = float(range_min), float(range_max)
    msg.ranges = array.array("f", np.asarray(ranges, np.float32).tobytes())
    return msg


def image_rgb8(pixels: np.ndarray, stamp: Time, frame_id: str) -> Image:
    msg = Image()
    msg.header.stamp, msg.header.frame_id = stamp, frame_id
    msg.height, msg.width = int(pixels.shape[0]), int(pixels.shape[1])
    msg.encoding, msg.is_bigendian, msg.step = "rgb8", 0, int(pixels.shape[1] * 3)
    msg.data = np.ascontiguousarray(pixels, np.uint8).tobytes()
    return msg


def camera_info(camera, stamp: Time, frame_id: str) -> CameraInfo:
    msg = CameraInfo()
    msg.header.stamp, msg.header.frame_id = stamp, frame_id
    msg.width, msg.height = int(camera.width), int(camera.height)
    msg.distortion_model = "plumb_bob"
    msg.d = [0.0] * 5
    msg.k = [float(v) for v in camera.K]
    msg.r = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0]
    msg.p = [float(v) for v in camera.P]
    return msg


def joint_state(stamp: Time, position=None, velocity=None, effort=None, names=WHEEL_NAMES) -> JointState:
    msg = JointState()
    msg.header.stamp = stamp
    msg.name = list(names)
    for field, values in (("position", position), ("velocity", velocity), ("effort", effort)):
        if values is not None:
            setattr(msg, field, array.array("d", np.asarray(values, np.float64).tobytes()))
    return msg


def yaw_quaternion(yaw: float) -> tuple[float, float, float, float]:
    """(x, y, z, w) of a rotation by yaw about z."""
    return 0.0, 0.0, math.sin(yaw / 2.0), math.cos(yaw / 2.0)


def yaw_from_quaternion(q) -> float:
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


def pose_array(xy_yaw: np.ndarray, stamp: Time, frame_id: str) -> PoseArray:
    msg = PoseArray()
    msg.header.stamp, msg.header.frame_id = stamp, frame_id
    for x, y, yaw in np.asarray(xy_yaw, float).reshape(-1, 3):
        pose = Pose()
        pose.position.x, pose.position.y = float(x), float(y)
        pose.orientation.x, pose.orientation.y, pose.orientation.z, pose.orientation.w = yaw_quaternion(float(yaw))
        msg.poses.append(pose)
    return msg


def xy_yaw_from_pose_array(msg: PoseArray) -> np.ndarray:
    return np.array([[p.position.x, p.position.y, yaw_from_quaternion(p.orientation)] for p in msg.poses], float).reshape(-1, 3)

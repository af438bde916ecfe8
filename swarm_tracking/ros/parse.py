"""Parsers of the robots' input messages: each returns what the node needs or raises DropInput
naming what is wrong (NaN, empty, truncated, wrong size or encoding). One place for the checks
shared by several nodes."""

from __future__ import annotations

import math

import numpy as np

from swarm_tracking.ros import convert
from swarm_tracking.ros.robot_node import DropInput


def sweep_ranges(msg):
    """(msg, ranges (K,) float64) of a 360 deg LaserScan; 0 = no return in what it returns.

    No return is +inf on the wire (REP-117; -inf, "too close", also counts as none); 0 is still
    read as no return, as bags recorded before the change carry it. NaN (an erroneous
    measurement) drops the scan."""
    ranges = np.asarray(msg.ranges, dtype=np.float64)
    if ranges.size == 0:
        raise DropInput("empty", "scan has no ranges")
    if np.any(np.isnan(ranges)):
        raise DropInput("not_finite", "scan ranges contain NaN")
    infinite = np.isinf(ranges)
    if infinite.any():
        ranges = np.where(infinite, 0.0, ranges)
    expected = 2 * math.pi / ranges.size
    if not math.isclose(msg.angle_increment, expected, rel_tol=1e-3) or not math.isclose(
        msg.angle_min, -math.pi, abs_tol=1e-3
    ):
        raise DropInput(
            "geometry",
            f"scan of {ranges.size} cells is not a 360 deg sweep from -pi "
            f"(angle_min {msg.angle_min:.4f}, increment {msg.angle_increment:.5f})",
        )
    if not (0 <= msg.range_min < msg.range_max and math.isfinite(msg.range_max)):
        raise DropInput("geometry", f"scan range limits [{msg.range_min}, {msg.range_max}] are not usable")
    return msg, ranges


def rgb_image(msg):
    """(H, W, 3) uint8 view of an rgb8 / bgr8 image (bgr8 converted)."""
    if msg.encoding not in ("rgb8", "bgr8"):
        raise DropInput("encoding", f"image encoding {msg.encoding!r} is not rgb8 or bgr8")
    if msg.width == 0 or msg.height == 0:
        raise DropInput("empty", "image has no pixels")
    if msg.step < msg.width * 3 or len(msg.data) != msg.step * msg.height:
        raise DropInput(
            "size", f"image {msg.width}x{msg.height} step {msg.step} does not match its {len(msg.data)} bytes"
        )
    pixels = (
        np.frombuffer(bytes(msg.data), np.uint8)
        .reshape(msg.height, msg.step)[:, : msg.width * 3]
        .reshape(msg.height, msg.width, 3)
    )
    return pixels[:, :, ::-1] if msg.encoding == "bgr8" else pixels


def camera_intrinsics(msg):
    k = np.asarray(msg.k, float)
    if k.size != 9 or not np.all(np.isfinite(k)) or k[0] <= 0 or k[4] <= 0:
        raise DropInput("camera_info", "camera_info has no usable intrinsics K")
    if msg.width == 0 or msg.height == 0:
        raise DropInput("camera_info", "camera_info has no image size")
    return msg


def features(msg):
    try:
        rows = convert.features_from_cloud(msg)
    except ValueError as err:
        raise DropInput("malformed", str(err)) from None
    finite = np.isfinite(rows.view("<f4").reshape(len(rows), len(convert.FEATURE_FIELDS)))
    if not finite.all():  # x, y too: observation and hybrid_servo use them
        name = convert.FEATURE_FIELDS[int(np.argmin(finite.all(axis=0)))]
        raise DropInput("not_finite", f"feature field {name} contains NaN or inf")
    return rows


def points(msg):
    """(n, 3) x, y, tag of a PoseArray."""
    values = convert.points_from_pose_array(msg)
    if not np.all(np.isfinite(values)):
        raise DropInput("not_finite", "pose array contains NaN or inf")
    return values


def point(msg):
    """(x, y, tag) of a PointStamped, or None for the "nothing" point."""
    values = np.array([msg.point.x, msg.point.y, msg.point.z], float)
    if not np.all(np.isfinite(values)):
        raise DropInput("not_finite", "point contains NaN or inf")
    return None if values[2] == convert.NO_POINT else values


def odometry(msg):
    """(x, y, yaw, vx, vy, wz, pose covariance 3x3)."""
    p, t = msg.pose.pose, msg.twist.twist
    values = np.array(
        [p.position.x, p.position.y, convert.yaw_from_quaternion(p.orientation), t.linear.x, t.linear.y, t.angular.z]
    )
    q = p.orientation  # an inf in the quaternion can still give a finite yaw
    if not np.all(np.isfinite(values)) or not np.all(np.isfinite([q.x, q.y, q.z, q.w])):
        raise DropInput("not_finite", "odometry contains NaN or inf")
    return values, convert.planar_covariance(msg.pose.covariance)


def wheel_state(msg):
    """(positions or None, velocities (3,), efforts or None) of the three wheels."""
    velocity = np.asarray(msg.velocity, float)
    if velocity.shape != (3,):
        raise DropInput("size", f"wheel state has {velocity.size} velocities, expected 3")
    if not np.all(np.isfinite(velocity)):
        raise DropInput("not_finite", "wheel velocities contain NaN or inf")
    position = np.asarray(msg.position, float) if len(msg.position) == 3 else None
    return position, velocity

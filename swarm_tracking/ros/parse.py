"""Parsers of the robots' input messages: each returns what the node needs or raises DropInput
naming what is wrong (NaN, empty, truncated, wrong size or encoding). One place for the checks
shared by several nodes."""

from __future__ import annotations

import math
import struct
from typing import NamedTuple

import numpy as np
from builtin_interfaces.msg import Time
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import CameraInfo, PointCloud2
from std_msgs.msg import Header

from swarm_tracking.ros import cdr, convert
from swarm_tracking.ros.robot_node import DropInput


def sweep_ranges(msg):
    """(msg, ranges (K,) float64) of a 360 deg LaserScan; 0 = no return in what it returns.

    No return is +inf on the wire (REP-117; -inf, "too close", also counts as none); 0 is still
    read as no return, as bags recorded before the change carry it. NaN (an erroneous
    measurement) drops the scan."""
    return _sweep(msg, np.asarray(msg.ranges, dtype=np.float64))


class ScanFields(NamedTuple):
    """What the nodes read of a LaserScan taken raw (sweep_ranges_cdr), by the message's field names."""

    header: Header
    angle_min: float
    angle_max: float
    angle_increment: float
    time_increment: float
    scan_time: float
    range_min: float
    range_max: float


def sweep_ranges_cdr(data: bytes, view: memoryview, pos: int):
    """sweep_ranges of a serialised LaserScan (``pos``: after its header): (ScanFields, ranges), the same numbers."""
    try:
        fields, pos = cdr.read_f32x7(view, pos)
        ranges, _ = cdr.read_array(view, pos, "<f4")
    except ValueError as err:
        raise DropInput("malformed", f"scan: {err}") from None
    stamp_ns, frame_id, _ = cdr.read_header(view)
    stamp = Time(sec=stamp_ns // 1_000_000_000, nanosec=stamp_ns % 1_000_000_000)
    return _sweep(ScanFields(Header(stamp=stamp, frame_id=frame_id), *fields), ranges.astype(np.float64))


def _sweep(msg, ranges: np.ndarray):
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
    return _pixels(msg.encoding, msg.width, msg.height, msg.step, bytes(msg.data))


class ImageSize(NamedTuple):
    """What the camera reads of an Image taken raw (rgb_image_cdr) beside its pixels."""

    width: int
    height: int


def rgb_image_cdr(data: bytes, view: memoryview, pos: int):
    """(ImageSize, pixels) of a serialised Image (``pos``: after its header); the pixels are a view of ``data``."""
    try:
        height, pos = cdr.read_u32(view, pos)
        width, pos = cdr.read_u32(view, pos)
        encoding, pos = cdr.read_string(view, pos)
        _, pos = cdr.read_u8(view, pos)  # is_bigendian: no meaning for 8-bit channels
        step, pos = cdr.read_u32(view, pos)
        pixels, _ = cdr.read_array(view, pos, "u1")
    except ValueError as err:
        raise DropInput("malformed", f"image: {err}") from None
    return ImageSize(width, height), _pixels(encoding, width, height, step, pixels)


def _pixels(encoding: str, width: int, height: int, step: int, data):
    if encoding not in ("rgb8", "bgr8"):
        raise DropInput("encoding", f"image encoding {encoding!r} is not rgb8 or bgr8")
    if width == 0 or height == 0:
        raise DropInput("empty", "image has no pixels")
    if step < width * 3 or len(data) != step * height:
        raise DropInput("size", f"image {width}x{height} step {step} does not match its {len(data)} bytes")
    pixels = np.frombuffer(data, np.uint8).reshape(height, step)[:, : width * 3].reshape(height, width, 3)
    return pixels[:, :, ::-1] if encoding == "bgr8" else pixels


def camera_intrinsics(msg):
    k = np.asarray(msg.k, float)
    if k.size != 9 or not np.all(np.isfinite(k)) or k[0] <= 0 or k[4] <= 0:
        raise DropInput("camera_info", "camera_info has no usable intrinsics K")
    if msg.width == 0 or msg.height == 0:
        raise DropInput("camera_info", "camera_info has no image size")
    return msg


def camera_info_parsers() -> dict:
    """RobotNode.subscribe_input's ``parse`` and ``raw_parse`` of world_sim's camera_info (serialised,
    parsed again only when it changes; a cache of its own for each subscription)."""
    return {"parse": camera_intrinsics, "raw_parse": UnchangedBody(CameraInfo, camera_intrinsics)}


def features(msg):
    try:
        rows = convert.features_from_cloud(msg)
    except ValueError as err:
        raise DropInput("malformed", str(err)) from None
    return _finite_features(rows)


def _finite_features(rows: np.ndarray) -> np.ndarray:
    finite = np.isfinite(rows.view("<f4").reshape(len(rows), len(convert.FEATURE_FIELDS)))
    if not finite.all():  # x, y too: observation and hybrid_servo use them
        name = convert.FEATURE_FIELDS[int(np.argmin(finite.all(axis=0)))]
        raise DropInput("not_finite", f"feature field {name} contains NaN or inf")
    return rows


def features_cdr(data: bytes, view: memoryview, pos: int):
    """features of a serialised PointCloud2: with the camera's own field table (convert.FEATURE_POINT_FIELDS,
    compared as bytes) the points are read straight from the bytes; any other is deserialised and parsed."""
    try:
        height, pos = cdr.read_u32(view, pos)
        width, pos = cdr.read_u32(view, pos)
    except ValueError as err:
        raise DropInput("malformed", f"features cloud: {err}") from None
    table = _feature_fields_cdr()
    if view[pos : pos + len(table)] != table:  # another layout: the plain parser's general path
        return features(deserialize_message(data, PointCloud2))
    try:
        _, pos = cdr.read_u8(view, pos + len(table))  # is_bigendian: the plain parser ignores it too
        point_step, pos = cdr.read_u32(view, pos)
        _, pos = cdr.read_u32(view, pos)  # row_step
        size, pos = cdr.read_u32(view, pos)
        if pos + size > len(view):
            raise ValueError("truncated sequence")
    except ValueError as err:
        raise DropInput("malformed", f"features cloud: {err}") from None
    if point_step != convert.FEATURE_DTYPE.itemsize:
        return features(deserialize_message(data, PointCloud2))
    count = width * height
    if size < count * point_step:
        raise DropInput("malformed", f"features cloud holds {size} bytes, {count} points of {point_step} need more")
    return _finite_features(np.frombuffer(view[pos : pos + size], convert.FEATURE_DTYPE, count).copy())


def _feature_fields_cdr() -> bytes:
    return cdr._point_fields(convert.FEATURE_POINT_FIELDS)


def points(msg):
    """(n, 3) x, y, tag of a PoseArray."""
    values = convert.points_from_pose_array(msg)
    if not np.all(np.isfinite(values)):
        raise DropInput("not_finite", "pose array contains NaN or inf")
    return values


def flagged_points(msg):
    """(n, 4) x, y, tag and occlusion flag of a PoseArray (observation/targets; convert's flagged reader)."""
    values = convert.flagged_points_from_pose_array(msg)
    if not np.all(np.isfinite(values)):
        raise DropInput("not_finite", "pose array contains NaN or inf")
    return values


# ---------------------------------------------------------------------- chain outputs taken as CDR
# The robot's own PoseArray, PointStamped and Odometry outputs are published as serialised bytes (ros.cdr's
# chain section) and handed in-process as they are; these read what points, flagged_points, point and
# odometry read from the objects, the same numbers (test_chain_speed compares each with its plain parser).

#: one geometry_msgs/Pose on the wire: position (x, y, z), orientation (x, y, z, w), float64, no padding
_POSE_ROW = np.dtype([("p", "<f8", 3), ("q", "<f8", 4)])


def _poses_cdr(view: memoryview, pos: int) -> np.ndarray:
    """The poses of a serialised PoseArray (``pos``: after its header), a read-only structured view."""
    try:
        n, pos = cdr.read_u32(view, pos)
        if n:
            pos += -pos % 8
        end = pos + _POSE_ROW.itemsize * n
        if end > len(view):
            raise ValueError("truncated sequence")
    except ValueError as err:
        raise DropInput("malformed", f"pose array: {err}") from None
    return np.frombuffer(view[pos:end], _POSE_ROW)


def points_cdr(data: bytes, view: memoryview, pos: int):
    """points of a serialised PoseArray."""
    values = _poses_cdr(view, pos)["p"].copy()
    if not np.all(np.isfinite(values)):
        raise DropInput("not_finite", "pose array contains NaN or inf")
    return values


def flagged_points_cdr(data: bytes, view: memoryview, pos: int):
    """flagged_points of a serialised PoseArray."""
    rows = _poses_cdr(view, pos)
    values = np.empty((len(rows), 4))
    values[:, :3] = rows["p"]
    values[:, 3] = cdr.occlusion_flags(rows["q"][:, 0])
    if not np.all(np.isfinite(values)):
        raise DropInput("not_finite", "pose array contains NaN or inf")
    return values


_D3 = struct.Struct("<3d")


def point_cdr(data: bytes, view: memoryview, pos: int):
    """point of a serialised PointStamped."""
    pos += -pos % 8
    if pos + 24 > len(view):
        raise DropInput("malformed", "point: truncated message")
    return _point_values(_D3.unpack_from(view, pos))


def point(msg):
    """(x, y, tag) of a PointStamped, or None for the "nothing" point."""
    return _point_values((msg.point.x, msg.point.y, msg.point.z))


def _point_values(xyz):
    values = np.array(xyz, float)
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


class _Quaternion(NamedTuple):
    x: float
    y: float
    z: float
    w: float


#: nav_msgs/Odometry after child_frame_id, float64: pose (7), its covariance (36), twist (6), its covariance (36)
_ODOMETRY_DOUBLES = 85


def odometry_doubles_cdr(view: memoryview, pos: int) -> tuple[str, np.ndarray]:
    """(child_frame_id, the 85 float64 after it: pose, pose covariance [7:43], twist, twist covariance
    [49:85], a read-only view) of a serialised Odometry (``pos``: after its header)."""
    try:
        child, pos = cdr.read_string(view, pos)
    except ValueError as err:
        raise DropInput("malformed", f"odometry: {err}") from None
    pos += -pos % 8
    end = pos + 8 * _ODOMETRY_DOUBLES
    if end > len(view):
        raise DropInput("malformed", "odometry: truncated message")
    return child, np.frombuffer(view[pos:end], "<f8")


def odometry_values(doubles: np.ndarray) -> np.ndarray:
    """odometry's first value (x, y, yaw, vx, vy, wz) from odometry_doubles_cdr's doubles, with its checks."""
    x, y, _, qx, qy, qz, qw = doubles[:7].tolist()
    vx, vy, _, _, _, wz = doubles[43:49].tolist()
    yaw = convert.yaw_from_quaternion(_Quaternion(qx, qy, qz, qw))
    # odometry's two np.isfinite checks on Python floats (the same test; numpy's cost ~10x more on 10 numbers)
    if not all(map(math.isfinite, (x, y, yaw, vx, vy, wz, qx, qy, qz, qw))):
        raise DropInput("not_finite", "odometry contains NaN or inf")
    return np.array([x, y, yaw, vx, vy, wz])


def odometry_cdr(data: bytes, view: memoryview, pos: int):
    """odometry of a serialised Odometry."""
    _, doubles = odometry_doubles_cdr(view, pos)
    return odometry_values(doubles), convert.planar_covariance(doubles[7:43])


def target_estimate(msg):
    """(x, y, vx, vy) of a tracking/target_estimate Odometry in base_link, or None when the estimator
    has no target (empty child_frame_id)."""
    if not msg.child_frame_id:
        return None
    values, _ = odometry(msg)
    return np.array([values[0], values[1], values[3], values[4]])


def target_velocity_covariance(msg):
    """The 2x2 covariance of the estimate's (vx, vy) (m^2/s^2; the servo's feed-forward gate), or None."""
    if not msg.child_frame_id:
        return None
    return convert.planar_covariance(msg.twist.covariance)[:2, :2].copy()


def target_estimate_input(msg):
    """("estimate", (x, y, vx, vy) or None, its velocity covariance (2, 2) or None): the input
    hybrid_servo and local_interaction join from tracking/target_estimate."""
    estimate = target_estimate(msg)
    if estimate is not None and not np.all(np.isfinite(estimate)):
        raise DropInput("not_finite", "target estimate contains NaN or inf")
    return ("estimate", estimate, target_velocity_covariance(msg))


def target_estimate_input_cdr(data: bytes, view: memoryview, pos: int):
    """target_estimate_input of a serialised Odometry (odometry_doubles_cdr), the same numbers."""
    child, doubles = odometry_doubles_cdr(view, pos)
    if not child:  # no target: nothing else is read (target_estimate)
        return ("estimate", None, None)
    values = odometry_values(doubles)
    estimate = np.array([values[0], values[1], values[3], values[4]])
    return ("estimate", estimate, convert.planar_covariance(doubles[49:85])[:2, :2].copy())


def target_estimate_parsers() -> dict:
    """RobotNode.subscribe_input's ``parse`` and ``raw_parse`` of tracking/target_estimate."""
    return {"parse": target_estimate_input, "raw_parse": target_estimate_input_cdr}


def wheel_state(msg):
    """(positions or None, velocities (3,), efforts or None) of the three wheels."""
    return _wheels(np.asarray(msg.position, float), np.asarray(msg.velocity, float))


def wheel_state_cdr(data: bytes, view: memoryview, pos: int):
    """wheel_state of a serialised JointState (``pos``: after its header), the same numbers.

    Speed (issue 9): base_driver and nekf_estimator get the same message object of one take (the
    executor's fan-out, ros.runtime), so the last message's result is kept and handed out again for
    that very object, read-only (a receiver must not change its input, ros.intra). A dropped message is
    parsed, and raises, every time."""
    last = _last_wheel_state
    if last[0] is data:
        return last[1]
    try:
        position, velocity, _ = cdr.read_joint_state(view, pos)
    except ValueError as err:
        raise DropInput("malformed", f"wheel state: {err}") from None
    result = _wheels(position.astype(float), velocity.astype(float))
    for values in result:
        if values is not None:
            values.flags.writeable = False
    last[:] = [data, result]
    return result


#: [the serialised message, its wheel_state_cdr]: the last one parsed (held, so its id is not reused)
_last_wheel_state: list = [None, None]


def _wheels(position: np.ndarray, velocity: np.ndarray):
    if velocity.shape != (3,):
        raise DropInput("size", f"wheel state has {velocity.size} velocities, expected 3")
    if not np.all(np.isfinite(velocity)):
        raise DropInput("not_finite", "wheel velocities contain NaN or inf")
    return (position if len(position) == 3 else None), velocity


class UnchangedBody:
    """A raw parser of a message that is the same but for its stamp tick after tick (camera_info):
    ``parse`` of the deserialised message, run again only when the bytes after the stamp change.
    The value it returns keeps the header of the message it was parsed from (nobody reads it)."""

    def __init__(self, msg_type, parse):
        self.msg_type, self.parse = msg_type, parse
        self._key: bytes | None = None
        self._value = None

    def __call__(self, data: bytes, view: memoryview, pos: int):
        key = data[12:]  # after the encapsulation header and the stamp
        if key != self._key:
            value = self.parse(deserialize_message(data, self.msg_type))  # may raise DropInput: not kept
            self._key, self._value = key, value
        return self._value

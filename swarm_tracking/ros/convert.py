"""numpy <-> ROS message conversion, the fast way (docs/dependency-costs.md: array.array / bytes, never lists
or numpy arrays assigned to sequence fields)."""

from __future__ import annotations

import array
import math

import numpy as np
from builtin_interfaces.msg import Time
from geometry_msgs.msg import Point, PointStamped, Pose, PoseArray, TransformStamped, TwistStamped
from nav_msgs.msg import Odometry
from sensor_msgs.msg import CameraInfo, Image, JointState, LaserScan, PointCloud2, PointField

from swarm_tracking.core.geometry import yaw_from_quaternion, yaw_quaternion
from swarm_tracking.ros import cdr

WHEEL_NAMES = ["wheel_0", "wheel_1", "wheel_2"]


def stamp_from_ns(ns: int) -> Time:
    return Time(sec=int(ns // 1_000_000_000), nanosec=int(ns % 1_000_000_000))


def ns_from_stamp(stamp: Time) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def laser_scan(
    ranges: np.ndarray, stamp: Time, frame_id: str, range_min: float, range_max: float, scan_time: float
) -> LaserScan:
    """A 360 deg sweep, cell k at -pi + k * 2pi/K (sensors.ray_angles).

    ``ranges`` uses 0 (or any value <= 0) for no return, as core.sensors does; the message
    carries +inf there (REP-117). parse.sweep_ranges maps it back to 0."""
    cells = len(ranges)
    msg = LaserScan()
    msg.header.stamp, msg.header.frame_id = stamp, frame_id
    msg.angle_min = -math.pi
    msg.angle_increment = 2 * math.pi / cells
    msg.angle_max = -math.pi + (cells - 1) * msg.angle_increment
    msg.scan_time = float(scan_time)
    msg.time_increment = float(scan_time) / cells
    msg.range_min, msg.range_max = float(range_min), float(range_max)
    ranges = np.asarray(ranges, np.float32)
    msg.ranges = array.array("f", np.where(ranges > 0, ranges, np.float32(np.inf)).astype(np.float32).tobytes())
    return msg


#: base_link -> an optical frame (z forward, x right, y down; REP-103): roll -pi/2, yaw -pi/2
OPTICAL_ROTATION = (-0.5, 0.5, -0.5, 0.5)


def transform_stamped(stamp: Time, parent: str, child: str, xyz, quaternion=(0.0, 0.0, 0.0, 1.0)) -> TransformStamped:
    """parent -> child: the child frame's origin ``xyz`` and orientation (x, y, z, w) in the parent."""
    msg = TransformStamped()
    msg.header.stamp, msg.header.frame_id, msg.child_frame_id = stamp, parent, child
    t, q = msg.transform.translation, msg.transform.rotation
    t.x, t.y, t.z = (float(v) for v in xyz)
    q.x, q.y, q.z, q.w = (float(v) for v in quaternion)
    return msg


def planar_transform(stamp: Time, parent: str, child: str, pose) -> TransformStamped:
    """parent -> child of a planar pose (x, y, yaw): odom -> base_link from the estimator."""
    return transform_stamped(stamp, parent, child, (pose[0], pose[1], 0.0), yaw_quaternion(float(pose[2])))


def twist_stamped(twist, stamp: Time, frame_id: str) -> TwistStamped:
    """cmd_vel: (vx, vy, wz) in ``frame_id`` (the robot's base_link), stamped with its tick."""
    msg = TwistStamped()
    msg.header.stamp, msg.header.frame_id = stamp, frame_id
    msg.twist.linear.x, msg.twist.linear.y, msg.twist.angular.z = (float(v) for v in twist)
    return msg


def twist_from_stamped(msg: TwistStamped) -> np.ndarray:
    """(vx, vy, wz) of a cmd_vel (TwistStamped)."""
    t = msg.twist
    return np.array([t.linear.x, t.linear.y, t.angular.z])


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
    return np.array(
        [[p.position.x, p.position.y, yaw_from_quaternion(p.orientation)] for p in msg.poses], float
    ).reshape(-1, 3)


# ---------------------------------------------------------------------------------------------
# camera/features: one PointCloud2 point per detected target, all fields float32 (docs/architecture.md §2)

#: u, v: pixels about the principal point (right, down); radius: px; class_id: appearance class;
#: area: blob pixels; touches_border, occluded, fit: detection flags (core.vision); xn, yn: normalised
#: image coordinates (u / fx, v / fy); x, y: the target centre in the robot frame from its apparent
#: size (m), for when nothing better is known.
FEATURE_FIELDS = ("u", "v", "radius", "class_id", "area", "touches_border", "occluded", "fit", "xn", "yn", "x", "y")
FEATURE_DTYPE = np.dtype([(name, "<f4") for name in FEATURE_FIELDS])


#: the fields of every features cloud (shared by the messages, never changed; a tuple: cdr.encode_point_cloud2
#: serialises it once, features_from_cloud knows its layout by identity)
FEATURE_POINT_FIELDS = tuple(
    PointField(name=n, offset=4 * i, datatype=PointField.FLOAT32, count=1) for i, n in enumerate(FEATURE_FIELDS)
)


def features_cloud(features: np.ndarray, stamp: Time, frame_id: str) -> PointCloud2:
    """features: structured array with (at least) FEATURE_FIELDS; u, v in pixels about the
    principal point (right, down), radius in pixels, class_id the appearance class."""
    rows = feature_rows(features)
    msg = PointCloud2()
    msg.header.stamp, msg.header.frame_id = stamp, frame_id
    msg.height, msg.width = 1, len(rows)
    msg.fields = FEATURE_POINT_FIELDS
    msg.is_bigendian, msg.point_step = False, FEATURE_DTYPE.itemsize
    msg.row_step, msg.is_dense = FEATURE_DTYPE.itemsize * len(rows), True
    msg.data = rows.tobytes()
    return msg


def feature_rows(features: np.ndarray) -> np.ndarray:
    """The features in the cloud's layout (FEATURE_DTYPE): themselves when they have it (nodes.camera.features_of)."""
    if features.dtype == FEATURE_DTYPE:
        return features
    rows = np.zeros(len(features), FEATURE_DTYPE)
    for name in FEATURE_FIELDS:
        rows[name] = features[name]
    return rows


def features_from_cloud(msg: PointCloud2) -> np.ndarray:
    """Structured array of FEATURE_DTYPE; ValueError if the cloud lacks a field or is truncated."""
    count = msg.width * msg.height
    if msg.fields is FEATURE_POINT_FIELDS and msg.point_step == FEATURE_DTYPE.itemsize:
        # features_cloud's own message (in-process): its layout is known, no field table to read
        if len(msg.data) < count * msg.point_step:
            raise ValueError(
                f"features cloud holds {len(msg.data)} bytes, {count} points of {msg.point_step} need more"
            )
        return np.frombuffer(msg.data, FEATURE_DTYPE, count).copy()
    offsets = {f.name: f.offset for f in msg.fields if f.datatype == PointField.FLOAT32}
    missing = [n for n in ("u", "v", "radius", "class_id") if n not in offsets]
    if missing:
        raise ValueError(f"features cloud lacks float32 field(s) {missing}")
    if msg.point_step <= 0 or len(msg.data) < count * msg.point_step:
        raise ValueError(f"features cloud holds {len(msg.data)} bytes, {count} points of {msg.point_step} need more")
    if msg.point_step == FEATURE_DTYPE.itemsize and all(offsets.get(n) == 4 * i for i, n in enumerate(FEATURE_FIELDS)):
        # our own layout (features_cloud): the points as they are, copied
        return np.frombuffer(msg.data, FEATURE_DTYPE, count).copy()
    raw = np.frombuffer(bytes(msg.data), np.uint8)[: count * msg.point_step].reshape(count, msg.point_step)
    out = np.zeros(count, FEATURE_DTYPE)
    for name in FEATURE_FIELDS:
        if name in offsets:
            out[name] = raw[:, offsets[name] : offsets[name] + 4].copy().view("<f4").ravel()
    return out


# ---------------------------------------------------------------------------------------------
# point sets and points in a robot's own frame


def points_pose_array(
    points: np.ndarray, stamp: Time, frame_id: str, z: np.ndarray | None = None, occluded: np.ndarray | None = None
) -> PoseArray:
    """(n, 2) points as a PoseArray; position.z carries a per-point tag where a topic needs one
    (observation/targets: the appearance class id; tracking/neighbors: 1 = virtual point).
    occluded (n,) bool (observation/targets): a flagged point's orientation is OCCLUDED_ORIENTATION
    instead of the identity."""
    msg = PoseArray()
    msg.header.stamp, msg.header.frame_id = stamp, frame_id
    points = np.asarray(points, float).reshape(-1, 2)
    tags = np.zeros(len(points)) if z is None else np.asarray(z, float)
    poses = msg.poses
    for (x, y), tag in zip(points.tolist(), tags.tolist()):  # Python floats, as float() of each
        pose = Pose()
        position = pose.position
        position.x, position.y, position.z = x, y, tag
        pose.orientation.w = 1.0
        poses.append(pose)
    if occluded is not None:
        for pose, flag in zip(poses, np.asarray(occluded, bool).tolist()):
            if flag:
                pose.orientation.x, pose.orientation.w = OCCLUDED_ORIENTATION
    return msg


#: observation/targets: (orientation.x, orientation.w) of a target flagged partly occluded, a half-turn
#: about x (a unit quaternion; docs/algorithms.md A.5 "Occlusion"); an unflagged one has the identity
OCCLUDED_ORIENTATION = (1.0, 0.0)


def flagged_points_from_pose_array(msg: PoseArray) -> np.ndarray:
    """(n, 4): x, y, the z tag and the occlusion flag (1.0 if the orientation is OCCLUDED_ORIENTATION's
    half-turn, 0.0 for the identity; points_pose_array's ``occluded``)."""
    rows = np.array([(p.position.x, p.position.y, p.position.z, p.orientation.x) for p in msg.poses], float)
    rows = rows.reshape(-1, 4)
    rows[:, 3] = cdr.occlusion_flags(rows[:, 3])
    return rows


def points_from_pose_array(msg: PoseArray) -> np.ndarray:
    """(n, 3): x, y and the z tag."""
    positions = [p.position for p in msg.poses]
    return np.array([(q.x, q.y, q.z) for q in positions], float).reshape(-1, 3)


NO_POINT = -1.0  # PointStamped.point.z of "nothing this tick" (no target chosen, no goal)


def point_stamped(xy, stamp: Time, frame_id: str, tag: float = 0.0) -> PointStamped:
    """A point in the robot frame; xy None -> the "nothing" point (0, 0, NO_POINT)."""
    msg = PointStamped()
    msg.header.stamp, msg.header.frame_id = stamp, frame_id
    x, y, z = point_values(xy, tag)
    msg.point = Point(x=x, y=y, z=z)
    return msg


def point_values(xy, tag: float = 0.0) -> tuple[float, float, float]:
    """(x, y, z) of point_stamped's point: xy and the tag, or the "nothing" point (0, 0, NO_POINT)."""
    if xy is None:
        return 0.0, 0.0, NO_POINT
    return float(xy[0]), float(xy[1]), float(tag)


def odometry(
    stamp: Time,
    frame_id: str,
    child_frame_id: str,
    xy_yaw,
    twist_xyw,
    pose_cov3: np.ndarray | None = None,
    twist_cov3: np.ndarray | None = None,
) -> Odometry:
    """nav_msgs/Odometry of a planar state; 3x3 covariances over (x, y, yaw) spread into the 6x6."""
    msg = Odometry()
    msg.header.stamp, msg.header.frame_id, msg.child_frame_id = stamp, frame_id, child_frame_id
    x, y, yaw = (float(v) for v in xy_yaw)
    msg.pose.pose.position.x, msg.pose.pose.position.y = x, y
    q = yaw_quaternion(yaw)
    (
        msg.pose.pose.orientation.x,
        msg.pose.pose.orientation.y,
        msg.pose.pose.orientation.z,
        msg.pose.pose.orientation.w,
    ) = q
    vx, vy, wz = (float(v) for v in twist_xyw)
    msg.twist.twist.linear.x, msg.twist.twist.linear.y, msg.twist.twist.angular.z = vx, vy, wz
    msg.pose.covariance = _planar_covariance(pose_cov3)
    msg.twist.covariance = _planar_covariance(twist_cov3)
    return msg


def _planar_covariance(cov3: np.ndarray | None) -> array.array:
    return array.array("d", cdr.planar_covariance_bytes(cov3))


def planar_covariance(values) -> np.ndarray:
    """The (x, y, yaw) 3x3 block of a 36-element covariance."""
    return np.asarray(values, float).reshape(36)[cdr.PLANAR_FLAT].reshape(3, 3)

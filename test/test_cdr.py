"""ros.cdr writes what rclpy's own serialisation writes (real rclpy serialize_message, no context needed):
every byte but CDR's alignment padding, which rmw leaves uninitialised (so each message is also
decoded and compared field by field)."""

from __future__ import annotations

import numpy as np
import pytest
from geometry_msgs.msg import PoseArray
from rclpy.serialization import deserialize_message, serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import CameraInfo, Image, JointState, LaserScan

from swarm_tracking.core.camera import PinholeCamera
from swarm_tracking.ros import cdr, convert, markers


def same(ours: bytes, msg) -> bool:
    """``ours`` decodes to what ``msg``'s own serialisation decodes to, and matches that serialisation
    byte for byte outside CDR's padding. rmw may send a few bytes more at the end (its size bound
    aligns an empty float64 sequence), which no reader looks at."""
    theirs = serialize_message(msg)
    if len(ours) > len(theirs) or deserialize_message(ours, type(msg)) != deserialize_message(theirs, type(msg)):
        return False
    differing = [i for i, (a, b) in enumerate(zip(ours, theirs)) if a != b]
    return all(ours[i] == 0 for i in differing)  # only padding may differ, and ours is zeroed


STAMPS = [0, 1, 999_999_999, 1_000_000_000, 12_345_678_901, 2**31 * 1_000_000_000 - 1]
FRAMES = ["", "a", "ab", "abc", "robot_0/ir_link", "robot_12/camera_optical_frame"]


@pytest.mark.parametrize("stamp_ns", STAMPS)
def test_clock(stamp_ns):
    assert same(cdr.clock(stamp_ns), Clock(clock=convert.stamp_from_ns(stamp_ns)))


@pytest.mark.parametrize("frame", FRAMES)
@pytest.mark.parametrize("cells", [1, 7, 360])
def test_laser_scan(frame, cells):
    rng = np.random.default_rng(cells + len(frame))
    ranges = rng.uniform(-0.5, 3.0, cells)  # <= 0: no return (+inf on the wire)
    ranges[0] = 0.0
    stamp = 987_654_321_123
    expected = convert.laser_scan(ranges, convert.stamp_from_ns(stamp), frame, 0.05, 3.0, 0.05)
    assert same(cdr.laser_scan(ranges, stamp, frame, 0.05, 3.0, 0.05), expected)


@pytest.mark.parametrize("frame", FRAMES)
@pytest.mark.parametrize("shape", [(1, 1, 3), (3, 5, 3), (120, 160, 3)])
def test_image(frame, shape):
    pixels = np.random.default_rng(shape[0]).integers(0, 256, shape, dtype=np.uint8)
    stamp = 5_050_000_000
    ours = cdr.image_rgb8(pixels, stamp, frame)
    assert same(ours, convert.image_rgb8(pixels, convert.stamp_from_ns(stamp), frame))
    back = deserialize_message(ours, Image)
    assert np.array_equal(np.frombuffer(back.data, np.uint8).reshape(shape), pixels)


@pytest.mark.parametrize("names", [[], ["w"], convert.WHEEL_NAMES, ["a", "bb", "ccc", "dddd", "eeeee"]])
@pytest.mark.parametrize("present", [(True, True, True), (False, True, True), (True, False, False), (False,) * 3])
def test_joint_state(names, present):
    rng = np.random.default_rng(len(names))
    values = [rng.normal(size=len(names)) if p else None for p in present]
    stamp = 3_000_000_001
    expected = convert.joint_state(convert.stamp_from_ns(stamp), *values, names=names)
    assert same(cdr.joint_state(stamp, names, *values), expected)


@pytest.mark.parametrize("frame", FRAMES)
@pytest.mark.parametrize("count", [0, 1, 7])
def test_pose_array(frame, count):
    poses = np.random.default_rng(count).uniform(-4, 4, (count, 3))
    stamp = 42_000_000_000
    expected = convert.pose_array(poses, convert.stamp_from_ns(stamp), frame)
    assert same(cdr.pose_array(poses, stamp, frame), expected)
    assert isinstance(deserialize_message(cdr.pose_array(poses, stamp, frame), PoseArray), PoseArray)


@pytest.mark.parametrize("frame", FRAMES)
def test_restamped_camera_info(frame):
    camera = PinholeCamera()
    template = serialize_message(convert.camera_info(camera, convert.stamp_from_ns(0), frame))
    for stamp in STAMPS:
        expected = convert.camera_info(camera, convert.stamp_from_ns(stamp), frame)
        assert cdr.restamp(template, stamp)[12:] == template[12:]  # the padding is the template's own
        assert deserialize_message(cdr.restamp(template, stamp), CameraInfo) == expected


def test_laser_scan_round_trip_keeps_the_no_return_cells():
    ranges = np.array([0.0, 1.5, -1.0, 2.25])
    back = deserialize_message(cdr.laser_scan(ranges, 10, "f", 0.05, 3.0, 0.05), LaserScan)
    assert list(back.ranges) == [np.inf, 1.5, np.inf, 2.25]
    assert deserialize_message(cdr.joint_state(10, ["a"], None, [1.0], None), JointState).velocity.tolist() == [1.0]


@pytest.mark.parametrize("robots, targets", [(0, 0), (1, 1), (7, 2), (12, 3)])
def test_world_markers(robots, targets):
    rng = np.random.default_rng(robots)
    scene = (
        (8.0, 6.5),
        rng.uniform(-1, 9, (robots, 3)),
        0.15,
        0.3,
        [f"robot_{i}" for i in range(robots)],
        rng.uniform(0, 8, (targets, 2)),
        list(rng.uniform(0.1, 0.3, targets)),
        [tuple(int(c) for c in rng.integers(0, 256, 3)) for _ in range(targets)],
    )
    stamp = 77_100_000_000
    assert same(markers.world_markers_cdr(stamp, *scene), markers.world_markers(convert.stamp_from_ns(stamp), *scene))


# ---------------------------------------------------------------------- encoders of message objects
# (the DDS copies of a robot's per-tick messages, ros.intra / LeanExecutor.flush_publishes)


def _objects():
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    from geometry_msgs.msg import PointStamped, PoseArray, TwistStamped
    from nav_msgs.msg import Odometry
    from sensor_msgs.msg import LaserScan, PointCloud2

    from swarm_tracking.ros.tf import TFMessage

    rng = np.random.default_rng(7)
    out = []
    for frame in FRAMES:
        stamp = convert.stamp_from_ns(12_345_678_901 + len(frame))
        for n in (0, 1, 12):
            out.append(convert.points_pose_array(rng.normal(size=(n, 2)), stamp, frame, z=rng.normal(size=n)))
            out.append(convert.pose_array(rng.normal(size=(n, 3)), stamp, frame))
            features = np.zeros(n, convert.FEATURE_DTYPE)
            for name in convert.FEATURE_FIELDS:
                features[name] = rng.normal(size=n)
            out.append(convert.features_cloud(features, stamp, frame))
            ranges = rng.uniform(-0.5, 3.0, 360 if n else 1)
            out.append(convert.laser_scan(ranges, stamp, frame, 0.05, 3.0, 0.05))
        out.append(convert.point_stamped(rng.normal(size=2), stamp, frame, tag=1.5))
        out.append(convert.point_stamped(None, stamp, frame))
        out.append(convert.twist_stamped(rng.normal(size=3), stamp, frame))
        out.append(
            convert.odometry(stamp, frame, frame + "/base_link", rng.normal(size=3), rng.normal(size=3), np.eye(3))
        )
        if TFMessage is not None:
            t = convert.planar_transform(stamp, frame, frame + "_child", rng.normal(size=3))
            out.append(TFMessage(transforms=[t] * (len(frame) % 3)))
        status = DiagnosticStatus(name="n" + frame, hardware_id=frame, message=frame * 2, level=DiagnosticStatus.WARN)
        status.values = [KeyValue(key=f"k{i}" * i, value=frame[:i]) for i in range(len(frame) % 4)]
        out.append(DiagnosticArray(header=PointStamped().header, status=[status] * (len(frame) % 3)))
        out.append(DiagnosticArray(status=[DiagnosticStatus()]))
    out += [PoseArray(), PointStamped(), TwistStamped(), Odometry(), LaserScan(), PointCloud2(), DiagnosticArray()]
    return out


@pytest.mark.parametrize("msg", _objects(), ids=lambda m: type(m).__name__)
def test_object_encoders_write_what_rclpy_writes(msg):
    encode = cdr.encoder_for(type(msg))
    assert encode is not None
    assert same(encode(msg), msg)


def test_robot_output_types_have_encoders():
    """Every type a robot publishes every tick has one (a missing one only costs time: rclpy serialises)."""
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import PointStamped, PoseArray, TwistStamped
    from nav_msgs.msg import Odometry
    from sensor_msgs.msg import JointState as _JointState
    from sensor_msgs.msg import LaserScan, PointCloud2

    for t in (PoseArray, PointStamped, TwistStamped, Odometry, DiagnosticArray, LaserScan, PointCloud2):
        assert cdr.encoder_for(t) is not None
    assert cdr.encoder_for(_JointState) is None


@pytest.mark.parametrize("names", [[], ["w"], convert.WHEEL_NAMES, ["a", "bb", "ccc", "dddd", "eeeee"]])
@pytest.mark.parametrize("present", [(0, 0, 0), (1, 0, 1), (0, 1, 1), (1, 1, 1), (1, 1, 0)])
@pytest.mark.parametrize("frame", ["", "a", "abcde"])
def test_joint_state_effort_reads_what_rclpy_writes(names, present, frame):
    """world_sim's raw wheel commands: stamp, frame and effort of rclpy's own serialisation."""
    rng = np.random.default_rng(len(names) + 7 * sum(present))
    values = [rng.normal(size=len(names) or 3) if p else None for p in present]
    msg = convert.joint_state(convert.stamp_from_ns(12_345_678_901), *values, names=names)
    msg.header.frame_id = frame
    stamp, frame_id, effort = cdr.joint_state_effort(serialize_message(msg))
    assert (stamp, frame_id) == (12_345_678_901, frame)
    assert np.array_equal(effort, values[2] if values[2] is not None else np.zeros(0))


def test_joint_state_effort_refuses_what_is_not_one():
    good = cdr.joint_state(1, convert.WHEEL_NAMES, effort=np.ones(3))
    with pytest.raises(ValueError):
        cdr.joint_state_effort(good[:-8])  # truncated
    with pytest.raises(ValueError):
        cdr.joint_state_effort(b"\x00\x00\x00\x00" + good[4:])  # big-endian encapsulation


# ---------------------------------------------------------------------- record outputs built from numbers
# (nekf_estimator's TF and shadow estimates, hybrid_servo's servo/status: serialised with no message object)


@pytest.mark.parametrize("stamp_ns", STAMPS)
@pytest.mark.parametrize("frame", FRAMES)
def test_planar_odometry_and_tf(stamp_ns, frame):
    rng = np.random.default_rng(len(frame) + stamp_ns % 97)
    stamp = convert.stamp_from_ns(stamp_ns)
    pose, twist = rng.normal(size=3), rng.normal(size=3)
    cov_p, cov_t = rng.normal(size=(3, 3)), rng.normal(size=(3, 3))
    for covariances in ((None, None), (cov_p, None), (cov_p, cov_t)):
        ours = cdr.odometry(stamp_ns, frame, frame + "/child", pose, twist, *covariances)
        assert same(ours, convert.odometry(stamp, frame, frame + "/child", pose, twist, *covariances))
    from swarm_tracking.ros.tf import TFMessage

    if TFMessage is not None:
        transform = convert.planar_transform(stamp, frame, frame + "_child", pose)
        assert same(cdr.planar_tf(stamp_ns, frame, frame + "_child", pose), TFMessage(transforms=[transform]))


def test_servo_status_without_objects():
    """hybrid_servo publishes status_cdr: the bytes of status_message (the report decodes that message)."""
    from swarm_tracking.core.servo import ServoOutput
    from swarm_tracking.nodes.hybrid_servo import status_cdr, status_message

    cases = [("robot_0", None, "hybrid", 0, float("nan")), ("", None, "ibvs", 3, 1.5)]
    fields = {f.name: f for f in __import__("dataclasses").fields(ServoOutput)}
    for mode in ("ibvs", "hybrid", "pbvs", "search"):
        values = {name: 0.25 for name in fields}
        values.update(
            mode=mode,
            depth_source="ir",
            feedforward=mode == "ibvs",
            twist=np.array([0.1, -0.2, np.nan]),
            vp_hat=np.array([0.3, 0.0]),
            vp_image_hat=np.array([1.0, -2.0]),
        )
        out = ServoOutput(**{k: v for k, v in values.items() if k in fields})
        cases.append(("robot_12", out, "hybrid", 7, -3.25))
    for stamp_ns in STAMPS:
        for args in cases:
            assert same(status_cdr(stamp_ns, *args), status_message(stamp_ns, *args))


def test_diagnostic_array_of_any_strings_is_rclpys():
    """cdr.diagnostic_array's inline padding and its kept strings (keys, names, hardware ids): rclpy's
    bytes for strings of every length mod 4, non-ASCII text, several statuses, none and empty values."""
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

    texts = ["", "a", "ab", "abc", "abcd", "grüße", "/robot_3/hybrid_servo", "nan", "-1.25e-07"]
    rng = np.random.default_rng(4)
    for stamp_ns in STAMPS:
        for _ in range(12):
            statuses = []
            for _ in range(int(rng.integers(0, 4))):
                pick = lambda: texts[int(rng.integers(len(texts)))]  # noqa: E731
                level = bytes([int(rng.integers(0, 4))])
                values = [(pick(), pick()) for _ in range(int(rng.integers(0, 6)))]
                statuses.append((level, pick(), pick(), pick(), values))
            msg = DiagnosticArray(
                status=[
                    DiagnosticStatus(
                        level=level,
                        name=name,
                        message=message,
                        hardware_id=hardware_id,
                        values=[KeyValue(key=k, value=v) for k, v in values],
                    )
                    for level, name, message, hardware_id, values in statuses
                ]
            )
            msg.header.stamp = convert.stamp_from_ns(stamp_ns)
            ours = cdr.diagnostic_array(stamp_ns, statuses)
            assert same(ours, msg)
            assert ours == cdr.encode_diagnostic_array(msg)  # the object encoder (Writer.string per string)

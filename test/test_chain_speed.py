"""The robot chain's speed paths (issue 9) against the plain forms they replace, bit for bit.

Each fast path here skips or shares work whose result is the same by construction; these tests
compare them with the arithmetic they stand in for on random inputs, exactly (array_equal on the
float64 bits, not approx): the shared cell-angle table of the IR measurement, the cached inverse of
the omni Jacobian, and the EKF's update without filterpy's copies.
"""

from __future__ import annotations

import numpy as np
import pytest
from filterpy.kalman import ExtendedKalmanFilter
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from swarm_tracking.core.ekf import TargetTrackingEkf, _Filter, _measurement_residual
from swarm_tracking.core.observation import cell_angles, measurement_arrays, update_measurement
from swarm_tracking.core.omni import OmniGeometry, twist_from_wheel_speeds

RANGES = st.integers(4, 400).flatmap(
    lambda k: arrays(np.float64, k, elements=st.floats(0.0, 4.0, allow_nan=False) | st.just(np.inf))
)


def _bits_equal(a, b) -> bool:
    a, b = np.asarray(a), np.asarray(b)
    return a.shape == b.shape and a.dtype == b.dtype and a.tobytes() == b.tobytes()


@settings(max_examples=60, deadline=None)
@given(RANGES)
def test_measurement_geometry_from_the_shared_table_is_the_computed_one(ranges):
    measurement = update_measurement(measurement_arrays(ranges, 0.05, 2.5), 0.0, 1.0, 0.05, 2.5)
    angles = cell_angles(len(ranges))  # the plain form: a fresh array, not the shared table
    assert _bits_equal(measurement.angles, angles)
    cos_sin = np.column_stack([np.cos(angles), np.sin(angles)])
    assert _bits_equal(measurement.rays, cos_sin)
    assert _bits_equal(measurement.points, measurement.distances[:, None] * cos_sin)
    assert measurement.uniform_angles
    # given angles (not the table) take the computed path, with the same results
    given_angles = measurement_arrays(ranges, 0.05, 2.5, angles=angles)
    assert given_angles.angles is not measurement.angles
    assert given_angles.uniform_angles
    assert _bits_equal(given_angles.rays, cos_sin)
    assert not measurement_arrays(ranges, 0.05, 2.5, angles=angles + 1e-3).uniform_angles


def test_the_shared_cell_angle_table_is_read_only():
    measurement = measurement_arrays(np.ones(180), 0.05, 2.5)
    with pytest.raises(ValueError):
        measurement.angles[0] = 0.0
    with pytest.raises(ValueError):
        measurement.rays[0, 0] = 0.0
    measurement.points[0, 0] = 0.0  # points are the sweep's own array


@settings(max_examples=60, deadline=None)
@given(
    arrays(np.float64, st.sampled_from([(3,), (5, 3)]), elements=st.floats(-50.0, 50.0, allow_nan=False)),
    st.floats(0.01, 0.2),
    st.floats(0.05, 0.5),
)
def test_forward_kinematics_with_the_cached_inverse_is_the_inverted_one(speeds, radius, distance):
    geometry = OmniGeometry(wheel_radius=radius, wheel_distance=distance)
    plain = geometry.wheel_radius * (speeds @ np.linalg.inv(geometry.jacobian).T)
    assert _bits_equal(twist_from_wheel_speeds(speeds, geometry), plain)
    assert not geometry.inverse_jacobian.flags.writeable


def _random_filter(rng: np.random.Generator, n: int) -> _Filter:
    kf = _Filter(dim_x=n, dim_z=2)
    a = rng.normal(size=(n, n))
    kf.x = rng.normal(size=n)
    kf.P = a @ a.T + np.eye(n) * rng.uniform(0.01, 1.0)
    return kf


@pytest.mark.parametrize("seed", range(40))
def test_ekf_update_with_is_filterpys_update(seed):
    rng = np.random.default_rng(seed)
    n = int(rng.integers(7, 40))
    ours = _random_filter(np.random.default_rng(seed), n)
    theirs = _random_filter(np.random.default_rng(seed), n)
    assert isinstance(theirs, ExtendedKalmanFilter)
    x = ours.x
    H = TargetTrackingEkf.measurement_jacobian(x)
    predicted = TargetTrackingEkf.measurement_model(x)
    z = predicted + rng.normal(scale=[0.05, 0.1])
    b = rng.normal(size=(2, 2))
    R = b @ b.T + np.eye(2) * 1e-3
    ours.update_with(z, H, predicted, R, _measurement_residual)
    ExtendedKalmanFilter.update(
        theirs, z, HJacobian=lambda _x: H, Hx=lambda _x: predicted, R=R, residual=_measurement_residual
    )
    for name in ("x", "P", "S", "SI", "K", "y"):
        assert _bits_equal(getattr(ours, name), getattr(theirs, name)), name


def test_wheel_state_parsed_once_per_message_object():
    from swarm_tracking.ros import cdr, parse
    from swarm_tracking.ros.robot_node import DropInput

    def parsed(data):
        view = cdr.body(data)
        _, _, pos = cdr.read_header(view)
        return parse.wheel_state_cdr(data, view, pos)

    first = cdr.joint_state(10, ["a", "b", "c"], [1.0, 2.0, 3.0], [0.5, -0.25, 4.0], None)
    position, velocity = parsed(first)
    assert position.tolist() == [1.0, 2.0, 3.0] and velocity.tolist() == [0.5, -0.25, 4.0]
    assert parsed(first)[1] is velocity  # the fan-out's second receiver: the same result
    with pytest.raises(ValueError):
        velocity[0] = 0.0  # shared: read-only
    second = cdr.joint_state(20, ["a", "b", "c"], None, [7.0, 8.0, 9.0], None)
    position, velocity = parsed(second)
    assert position is None and velocity.tolist() == [7.0, 8.0, 9.0]
    bad = cdr.joint_state(30, ["a", "b"], None, [1.0, float("nan"), 2.0], None)
    for _ in range(2):  # a dropped message is not kept
        with pytest.raises(DropInput):
            parsed(bad)
    assert parsed(second)[1].tolist() == [7.0, 8.0, 9.0]


@settings(max_examples=80, deadline=None)
@given(st.integers(1, 12).flatmap(lambda n: arrays(np.float64, (n, n + 1), elements=st.floats(-1e3, 1e3))))
def test_solve_vector_is_numpys_solve(ab):
    from swarm_tracking.core.observation.fits import solve_vector

    a, b = np.ascontiguousarray(ab[:, :-1]), np.ascontiguousarray(ab[:, -1])
    try:
        expected = np.linalg.solve(a, b)
    except np.linalg.LinAlgError:
        with pytest.raises(np.linalg.LinAlgError):
            solve_vector(a, b)
        return
    assert _bits_equal(solve_vector(a, b), expected)


def test_solve_vector_raises_on_a_singular_matrix():
    from swarm_tracking.core.observation.fits import solve_vector

    with pytest.raises(np.linalg.LinAlgError):
        solve_vector(np.zeros((2, 2)), np.ones(2))


# ---------------------------------------------------------------------- the chain's outputs as CDR
# observation, target_tracker, local_interaction and nekf_estimator publish their PoseArray,
# PointStamped and Odometry outputs as ros.cdr bytes; their in-process readers parse those bytes
# with ros.parse's *_cdr parsers. Against the plain path: the message object (convert), its
# encoding (cdr.encode_*, what the flush wrote) and rclpy's own serialisation, and the plain
# parser of the object rclpy decodes from the bytes.

FLOATS = st.floats(allow_nan=True, allow_infinity=True, width=64)
STAMP_NS = st.integers(0, 2**31 * 1_000_000_000 - 1)
FRAME = st.sampled_from(["", "a", "robot_0/base_link", "robot_12/odom", "abcdefg"])


def _parse_raw(raw_parse, data: bytes):
    from swarm_tracking.ros import cdr

    view = cdr.body(data)
    _, _, pos = cdr.read_header(view)
    return raw_parse(data, view, pos)


def _both(plain, raw_parse, msg_type, data: bytes):
    """(plain parser's result or its DropInput kind, the raw parser's) of one serialised message."""
    from rclpy.serialization import deserialize_message

    from swarm_tracking.ros.robot_node import DropInput

    results = []
    for parser in (lambda: plain(deserialize_message(data, msg_type)), lambda: _parse_raw(raw_parse, data)):
        try:
            results.append(parser())
        except DropInput as drop:
            results.append(("dropped", drop.kind))
    return results


def _same_result(a, b) -> bool:
    if isinstance(a, tuple) and isinstance(b, tuple):
        return len(a) == len(b) and all(_same_result(x, y) for x, y in zip(a, b))
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        return _bits_equal(a, b)
    return a == b


@settings(max_examples=80, deadline=None)
@given(
    st.integers(0, 20).flatmap(
        lambda n: st.tuples(
            arrays(np.float64, (n, 2), elements=FLOATS),
            st.none() | arrays(np.float64, n, elements=FLOATS),
            st.none() | arrays(np.bool_, n),
        )
    ),
    STAMP_NS,
    FRAME,
)
def test_points_pose_array_is_the_objects_encoding_and_parses_the_same(case, stamp_ns, frame):
    from geometry_msgs.msg import PoseArray
    from rclpy.serialization import serialize_message

    from swarm_tracking.ros import cdr, convert, parse

    points, z, occluded = case
    ours = cdr.points_pose_array(points, stamp_ns, frame, z=z, occluded=occluded)
    msg = convert.points_pose_array(points, convert.stamp_from_ns(stamp_ns), frame, z=z, occluded=occluded)
    assert ours == cdr.encode_pose_array(msg)  # what the flush wrote for the recorder
    assert len(ours) == len(serialize_message(msg)) or not len(points)  # rmw's own (an empty one pads more)
    for plain, raw in ((parse.points, parse.points_cdr), (parse.flagged_points, parse.flagged_points_cdr)):
        a, b = _both(plain, raw, PoseArray, ours)
        assert _same_result(a, b)
    assert cdr.points_pose_array(np.zeros((0, 2)), stamp_ns, frame) == cdr.encode_pose_array(
        convert.points_pose_array(np.zeros((0, 2)), convert.stamp_from_ns(stamp_ns), frame)
    )


def test_points_pose_array_refuses_tags_of_another_length():
    from swarm_tracking.ros import cdr

    with pytest.raises(ValueError, match="2 tags for 3 points"):
        cdr.points_pose_array(np.zeros((3, 2)), 0, "f", z=[1.0, 2.0])
    with pytest.raises(ValueError, match="1 occlusion flags for 3 points"):
        cdr.points_pose_array(np.zeros((3, 2)), 0, "f", occluded=[True])


@settings(max_examples=80, deadline=None)
@given(st.none() | st.tuples(FLOATS, FLOATS), FLOATS, STAMP_NS, FRAME)
def test_point_stamped_is_the_objects_encoding_and_parses_the_same(xy, tag, stamp_ns, frame):
    from geometry_msgs.msg import PointStamped

    from swarm_tracking.ros import cdr, convert, parse

    ours = cdr.point_stamped(stamp_ns, frame, *convert.point_values(xy, tag))
    msg = convert.point_stamped(xy, convert.stamp_from_ns(stamp_ns), frame, tag)
    assert ours == cdr.encode_point_stamped(msg)
    a, b = _both(parse.point, parse.point_cdr, PointStamped, ours)
    assert _same_result(a, b)


@settings(max_examples=80, deadline=None)
@given(
    st.tuples(FLOATS, FLOATS, st.floats(-1e6, 1e6)),  # a yaw neither builder can take (inf, NaN) is not a case
    arrays(np.float64, 3, elements=FLOATS),
    st.none() | arrays(np.float64, (3, 3), elements=FLOATS),
    st.none() | arrays(np.float64, (3, 3), elements=FLOATS),
    STAMP_NS,
    FRAME,
    st.sampled_from(["", "robot_0/base_link", "robot_3/target"]),
)
def test_odometry_bytes_parse_as_the_objects_do(pose, twist, pose_cov, twist_cov, stamp_ns, frame, child):
    from nav_msgs.msg import Odometry

    from swarm_tracking.ros import cdr, convert, parse

    ours = cdr.odometry(stamp_ns, frame, child, pose, twist, pose_cov, twist_cov)
    msg = convert.odometry(convert.stamp_from_ns(stamp_ns), frame, child, pose, twist, pose_cov, twist_cov)
    assert ours == cdr.encode_odometry(msg)  # nekf_estimator's odom and estimate, as the flush wrote them
    a, b = _both(parse.odometry, parse.odometry_cdr, Odometry, ours)
    assert _same_result(a, b)
    a, b = _both(parse.target_estimate_input, parse.target_estimate_input_cdr, Odometry, ours)
    assert _same_result(a, b)


def test_truncated_chain_messages_are_dropped_as_malformed():
    from swarm_tracking.ros import cdr, parse
    from swarm_tracking.ros.robot_node import DropInput

    cases = [
        (parse.points_cdr, cdr.points_pose_array(np.ones((3, 2)), 5, "robot_0/base_link")),
        (parse.flagged_points_cdr, cdr.points_pose_array(np.ones((3, 2)), 5, "robot_0/base_link")),
        (parse.point_cdr, cdr.point_stamped(5, "robot_0/base_link", 1.0, 2.0, 0.0)),
        (parse.odometry_cdr, cdr.odometry(5, "robot_0/odom", "robot_0/base_link", [1, 2, 3], [4, 5, 6])),
    ]
    for raw_parse, data in cases:
        with pytest.raises(DropInput) as dropped:
            _parse_raw(raw_parse, data[:-8])
        assert dropped.value.kind == "malformed"


@settings(max_examples=60, deadline=None)
@given(
    st.integers(4, 400).flatmap(
        lambda k: st.tuples(
            arrays(np.float64, k, elements=st.floats(0.0, 4.0, allow_nan=False)),
            arrays(np.float64, k, elements=st.floats(-8.0, 8.0)),
        )
    ),
    STAMP_NS,
    st.sampled_from(["robot_0/ir_link", "ir_link"]),
)
def test_ir_scan_bytes_are_the_plain_scans_encoding(case, stamp_ns, frame):
    """ir_scanner's ir/scan as ros.cdr bytes: what the LaserScan object it built before encoded to,
    and observation's and local_interaction's reading of it (parse.sweep_ranges_cdr) is the object's."""
    import array

    from rclpy.serialization import deserialize_message
    from sensor_msgs.msg import LaserScan

    from swarm_tracking.core.observation import measurement_arrays
    from swarm_tracking.nodes.ir_scanner import scan_message
    from swarm_tracking.ros import cdr, convert, parse

    distances, gradient = case
    sweep = cdr.laser_scan(distances, stamp_ns, frame, 0.05, 3.0, 0.05)  # world_sim's input
    msg, ranges = _parse_raw(parse.sweep_ranges_cdr, sweep)
    updated = measurement_arrays(ranges, msg.range_min, msg.range_max)
    out = LaserScan(  # the plain form: the message object ir_scanner published before
        header=msg.header,
        angle_min=msg.angle_min,
        angle_max=msg.angle_max,
        angle_increment=msg.angle_increment,
        time_increment=msg.time_increment,
        scan_time=msg.scan_time,
        range_min=msg.range_min,
        range_max=msg.range_max,
    )
    out.ranges = array.array("f", np.where(updated.valid, updated.distances, np.inf).astype(np.float32).tobytes())
    out.intensities = array.array("f", np.abs(gradient).astype(np.float32).tobytes())
    ours = scan_message(msg, updated, gradient)
    assert ours == cdr.encode_laser_scan(out)
    plain_msg, plain_ranges = parse.sweep_ranges(deserialize_message(ours, LaserScan))
    raw_msg, raw_ranges = _parse_raw(parse.sweep_ranges_cdr, ours)
    assert _bits_equal(plain_ranges, raw_ranges)
    for name in ("angle_min", "angle_increment", "range_min", "range_max"):
        assert getattr(plain_msg, name) == getattr(raw_msg, name)
    assert convert.ns_from_stamp(raw_msg.header.stamp) == stamp_ns and raw_msg.header.frame_id == frame


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 12).flatmap(lambda n: arrays(np.float32, (n, 12), elements=st.floats(width=32))), STAMP_NS)
def test_features_cloud_bytes_are_the_objects_encoding_and_parse_the_same(values, stamp_ns):
    """The camera's features as ros.cdr bytes (cdr.cloud): what convert.features_cloud's object encoded to;
    observation's and hybrid_servo's reading (parse.features_cdr) is parse.features of that object."""
    from rclpy.serialization import deserialize_message, serialize_message
    from sensor_msgs.msg import PointCloud2

    from swarm_tracking.ros import cdr, convert, parse

    rows = np.frombuffer(values.tobytes(), convert.FEATURE_DTYPE).copy()
    frame = "robot_0/camera_optical_frame"
    ours = cdr.cloud(stamp_ns, frame, convert.feature_rows(rows), convert.FEATURE_POINT_FIELDS)
    msg = convert.features_cloud(rows, convert.stamp_from_ns(stamp_ns), frame)
    assert ours == cdr.encode_point_cloud2(msg)
    a, b = _both(parse.features, parse.features_cdr, PointCloud2, ours)
    assert _same_result(a, b)
    c, d = _both(parse.features, parse.features_cdr, PointCloud2, serialize_message(msg))  # rmw's own bytes
    assert _same_result(c, a) and _same_result(d, a)
    # another field table (a tool's cloud): the plain parser's general path
    other = deserialize_message(ours, PointCloud2)
    other.fields = list(reversed(convert.FEATURE_POINT_FIELDS))
    a, b = _both(parse.features, parse.features_cdr, PointCloud2, serialize_message(other))
    assert _same_result(a, b)

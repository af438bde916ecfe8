"""swarm_report: the metrics (hand-computed values, properties) and the whole tool on synthetic
bags written by an independent writer (rosbags' MCAP writer and the mcap library's), through the
real command line."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from swarm_tracking.report import metrics as m
from swarm_tracking.report.load import load_run

# ---------------------------------------------------------------------------------------------
# metrics: hand-computed values


def equilateral(side: float, centre=(0.0, 0.0), angle: float = 0.0) -> np.ndarray:
    a = angle + np.array([0.0, 2 * np.pi / 3, 4 * np.pi / 3])
    return np.asarray(centre, float) + side / math.sqrt(3) * np.column_stack([np.cos(a), np.sin(a)])


def test_distance_changes_follow_eq_1():
    # right isosceles triangle, legs 1: sides 1, 1, sqrt 2 against d_u = 1
    tri = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    assert m.distance_changes(tri, 1.0) == pytest.approx((math.sqrt(2) - 1) ** 2)
    errors, counts = m.lattice_errors(tri, d_u=1.0, d_max=2.5)
    assert counts.tolist() == [2, 2, 2]
    assert errors == pytest.approx([math.sqrt((math.sqrt(2) - 1) ** 2 / 3)] * 3)  # 0.2391
    # all sides 1 against d_u = 2: D = 3 (1 - 2)^2 = 3, error sqrt(3/3)/2 = 0.5
    errors, _ = m.lattice_errors(equilateral(1.0), d_u=2.0, d_max=5.0)
    assert errors == pytest.approx([0.5, 0.5, 0.5])


def hexagon(d_u: float = 1.0, centre=(0.0, 0.0), angle: float = 0.0) -> np.ndarray:
    """A perfect triangular-lattice patch: a centre robot and six at d_u around it."""
    a = angle + np.arange(6) * np.pi / 3
    ring = np.asarray(centre, float) + d_u * np.column_stack([np.cos(a), np.sin(a)])
    return np.vstack([np.asarray(centre, float)[None], ring])


def test_triangle_follows_the_papers_s1_s2_rule_within_the_sensing_boundary():
    # s1 = nearest within d_max; s2 = argmin |r_s1 - r_j| + |r_j - r_i| over the others in range
    xy = np.array([[0.0, 0.0], [1.0, 0.0], [0.5, 0.9], [1.3, 0.0], [10.0, 10.0], [11.5, 10.0]])
    nb = m.lattice_neighbours(xy, d_max=2.5)
    assert nb[0].tolist() == [1, 3]  # via 3: 0.3 + 1.3 = 1.6 < via 2: 1.03 + 1.03
    assert nb[2].tolist() == [0, 1]  # s1 = 0 (tie with 1 at 1.03: the lower index), via 1: 1 + 1.03 < via 3: 1.3 + 1.20
    assert nb[3].tolist() == [1, 2]  # s1 = 1 at 0.3; via 2: 1.03 + 1.20 < via 0: 1 + 1.3
    assert nb[4].tolist() == [5, -1] and nb[5].tolist() == [4, -1]
    errors, counts = m.lattice_errors(xy, d_u=1.0, d_max=2.5)
    assert counts.tolist() == [2, 2, 2, 2, 1, 1]
    assert errors[0] == pytest.approx(math.sqrt((0.0 + 0.7**2 + 0.3**2) / 3))  # sides 1, 0.3, 1.3
    assert errors[4] == pytest.approx(0.5) and errors[5] == pytest.approx(0.5)  # single link 1.5 m: |1.5 - 1| / 1

    # beyond d_max nobody is a neighbour: isolated, NaN, left out of the statistics
    errors, counts = m.lattice_errors(np.array([[0.0, 0.0], [3.0, 0.0]]), d_u=1.0, d_max=2.5)
    assert counts.tolist() == [0, 0] and np.isnan(errors).all()
    mean, p95 = m.per_tick_stats(np.array([[np.nan, np.nan], [0.1, np.nan], [0.1, 0.3]]))
    assert np.isnan(mean[0]) and mean[1] == pytest.approx(0.1) and mean[2] == pytest.approx(0.2)
    assert p95[2] == pytest.approx(0.1 + 0.95 * 0.2)


coords = st.floats(-50, 50, allow_nan=False)


@given(st.floats(0.3, 3.0), st.tuples(coords, coords), st.floats(-math.pi, math.pi))
def test_a_perfect_lattice_patch_scores_zero_for_every_robot(d_u, centre, angle):
    """Seven robots of a hexagonal patch: each has two to six neighbours at d_u, and its
    triangle must be one of the lattice's equilateral cells (two nearest taken at random would
    often not be adjacent)."""
    xy = hexagon(d_u, centre, angle)
    errors, counts = m.lattice_errors(xy, d_u=d_u, d_max=1.2 * d_u)
    assert counts.tolist() == [2] * 7
    np.testing.assert_allclose(errors, 0.0, atol=1e-6)


@given(
    st.lists(st.tuples(coords, coords), min_size=3, max_size=8, unique=True),
    st.floats(-math.pi, math.pi),
    st.tuples(coords, coords),
    st.floats(0.2, 5.0),
)
def test_lattice_error_is_invariant_under_rigid_motion_and_scale(points, angle, shift, scale):
    xy = np.array(points, float)
    d = np.linalg.norm(xy[:, None] - xy[None], axis=-1)
    np.fill_diagonal(d, np.inf)
    if np.sort(d, axis=None)[0] < 1e-3:  # (near) coincident points: the neighbour order is ill-posed
        return
    errors, counts = m.lattice_errors(xy, d_u=1.3, d_max=1e9)
    moved = m.rotate(xy, angle) + np.array(shift)
    e2, c2 = m.lattice_errors(moved * scale, d_u=1.3 * scale, d_max=1e9)
    assert (counts == c2).all()
    np.testing.assert_allclose(e2, errors, rtol=1e-6, atol=1e-6)


@given(st.floats(0.3, 3.0), st.tuples(coords, coords), st.floats(-math.pi, math.pi))
def test_lattice_error_of_an_equilateral_triangle_of_side_d_u_is_zero(side, centre, angle):
    errors, _ = m.lattice_errors(equilateral(side, centre, angle), d_u=side, d_max=2 * side)
    np.testing.assert_allclose(errors, 0.0, atol=1e-9)


def test_convergence_time_is_the_first_time_after_which_it_stays_below():
    t = np.arange(6.0)
    assert m.convergence_time(t, np.array([0.3, 0.04, 0.06, 0.04, 0.03, 0.01])) == 3.0
    assert m.convergence_time(t, np.array([0.01, 0.02, 0.03, 0.04, 0.04, 0.049])) == 0.0
    assert m.convergence_time(t, np.array([0.3, 0.04, 0.01, 0.01, 0.01, 0.06])) is None
    assert m.convergence_time(t, np.array([0.3, 0.04, np.nan, 0.01, 0.01, 0.01])) == 3.0  # NaN is not "below"
    mask, label = m.settled_window(t, None, 2.5)
    assert mask.tolist() == [False, False, False, True, True, True] and "never converged" in label


@given(st.lists(st.floats(0, 0.2), min_size=1, max_size=40))
def test_after_convergence_everything_is_below_the_threshold(values):
    values = np.array(values)
    t = np.arange(len(values)) * 0.05
    tc = m.convergence_time(t, values)
    if tc is None:
        assert values[-1] >= m.CONVERGENCE_THRESHOLD
    else:
        assert (values[t >= tc] < m.CONVERGENCE_THRESHOLD).all()
        earlier = t < tc
        if earlier.any():
            assert values[earlier][-1] >= m.CONVERGENCE_THRESHOLD


def test_tracking_assignment_centroid_and_coverage():
    robots = np.array([[[0.0, 0.0], [2.0, 0.0], [9.0, 9.0]]])  # one tick
    targets = np.array([[[1.0, 1.0], [20.0, 20.0]]])
    assign = m.target_assignment(robots, targets, d_max=2.5)
    assert assign.tolist() == [[0, 0, -1]]  # robot 2 is 11.3 m from target 0, 15.6 m from target 1
    dist, count = m.centroid_distances(robots, targets, assign)
    assert dist[0, 0] == pytest.approx(1.0)  # centroid (1, 0)
    assert np.isnan(dist[0, 1]) and count.tolist() == [[2, 0]]
    assert m.coverage(robots, targets, 2.5).tolist() == [[True, False]]
    assert m.coverage(robots, targets, 1.4).tolist() == [[False, False]]  # sqrt 2 > 1.4


def test_the_pair_assignment_gives_a_target_nobody_has_nearest_to_the_nearest_robot_left():
    """report.metrics.pair_assignment (docs/algorithms.md C.6 on ground truth): robots 0 and 1 have target 0
    nearest; robot 1 is nearer to it, so robot 0 is given target 1 (1.4 m off), and robot 2 the far target 2.
    A target farther than ``within`` from every robot is nobody's, and a robot left over keeps its nearest
    target."""
    robots = np.array([[[0.0, 0.0], [0.5, 0.0], [0.3, 0.3]]])
    targets = np.array([[[0.4, 0.0], [-1.4, 0.0], [9.0, 9.0]]])
    assert m.target_assignment(robots, targets, d_max=2.5).tolist() == [[0, 0, 0]]
    assert m.pair_assignment(robots, targets).tolist() == [[1, 0, 2]]  # every target gets a robot
    assert m.pair_assignment(robots, targets, within=2.5).tolist() == [[1, 0, 0]]  # target 2 beyond 2.5 m
    assert m.pair_assignment(robots, targets, within=1.0).tolist() == [[0, 0, 0]]  # target 1 beyond 1 m
    assert m.pair_assignment(robots, np.zeros((1, 0, 2))).tolist() == [[-1, -1, -1]]


def test_clearances_and_collision_counting():
    # two robots (radius 0.2) closing in, overlapping for two ticks, apart, overlapping again
    gaps = np.array([1.0, 0.5, 0.39, 0.3, 0.6, 0.35])
    robots = np.stack(
        [np.column_stack([np.full(6, 2.0), np.full(6, 2.0)]), np.column_stack([2.0 + gaps, np.full(6, 2.0)])], axis=1
    )
    targets = np.array([[[5.0, 2.0]]] * 6)
    cl = m.clearances(robots, targets, 0.2, [0.15], (8.0, 4.0))
    np.testing.assert_allclose(cl["robot_robot"][:, 0], gaps - 0.4)
    np.testing.assert_allclose(cl["robot_wall"][:, 0], 1.8)  # x = 2, y = 2 in an 8 x 4 arena
    assert cl["robot_target"][0, 1, 0] == pytest.approx(3.0 - 1.0 - 0.35)
    assert m.collision_events(cl["robot_robot"]) == (2, 3)
    assert m.collision_events(np.array([[-0.1], [-0.1]])) == (1, 2)
    # world_sim resolves a contact to touching: clearance 0 up to round-off is a contact
    assert m.collision_events(np.array([[0.01], [-3.6e-16], [1e-12], [2e-6], [0.0]])) == (2, 3)


@given(st.tuples(coords, coords, st.floats(-math.pi, math.pi)), st.tuples(coords, coords, st.floats(-math.pi, math.pi)))
def test_relative_pose_inverts_compose(origin, pose):
    o, p = np.array(origin), np.array(pose)
    back = m.compose(o, m.relative_pose(o, p))
    np.testing.assert_allclose(back[:2], p[:2], atol=1e-7)
    assert abs(m.wrap(back[2] - p[2])) < 1e-9


def test_body_twist_of_a_robot_driving_sideways_while_turning():
    # heading +y (yaw pi/2), moving along world +y at 0.5 m/s: body vx = 0.5
    t = np.array([0.0, 0.1, 0.2])
    poses = np.array([[[1.0, 1.0, math.pi / 2]], [[1.0, 1.05, math.pi / 2]], [[1.0, 1.1, math.pi / 2]]])
    np.testing.assert_allclose(m.body_twist(t, poses)[:, 0], [[0.5, 0.0, 0.0]] * 2, atol=1e-12)
    # heading 0 turning at 1 rad/s while moving along world -x: body vx = -0.3 at the mid heading
    poses = np.array([[[0.0, 0.0, 0.0]], [[-0.03, 0.0, 0.1]]])
    tw = m.body_twist(np.array([0.0, 0.1]), poses)[0, 0]
    assert tw[2] == pytest.approx(1.0)
    assert tw[:2] == pytest.approx([-0.3 * math.cos(0.05), 0.3 * math.sin(0.05)])
    # crossing +-pi is a small turn, not a 2 pi jump
    poses = np.array([[[0.0, 0.0, math.pi - 0.01]], [[0.0, 0.0, -math.pi + 0.01]]])
    assert m.body_twist(np.array([0.0, 0.1]), poses)[0, 0, 2] == pytest.approx(0.2)


def test_odom_and_target_estimate_errors_hand_values():
    truth_ns = np.array([0, 50, 100])
    truth = np.array([[1.0, 1.0, math.pi / 2], [1.0, 2.0, math.pi / 2], [0.0, 2.0, math.pi]])
    # the odom frame is the start pose: (1, 1) facing +y; at tick 1 the robot is 1 m ahead
    odom = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 1.0, math.pi / 2]])
    pe, ye = m.odom_errors(truth_ns, truth, truth_ns, odom)
    np.testing.assert_allclose(pe, 0.0, atol=1e-12)
    np.testing.assert_allclose(ye, 0.0, atol=1e-12)
    pe, ye = m.odom_errors(truth_ns, truth, truth_ns[1:], odom[1:] + [0.03, -0.04, 0.0])
    assert m.rmse(pe) == pytest.approx(0.05)
    # robot at (1, 1) facing +y; target at (1, 3) moving +x at 1 m/s: in base_link (2, 0), (0, -1)
    pos_err, vel_err, which = m.target_estimate_errors(
        np.array([[1.0, 1.0, math.pi / 2]]),
        np.array([[2.0, 0.1]]),
        np.array([[0.0, -0.8]]),
        np.array([[[9.0, 9.0], [1.0, 3.0]]]),
        np.array([[[0.0, 0.0], [1.0, 0.0]]]),
    )
    assert which.tolist() == [1]
    np.testing.assert_allclose(pos_err, [[0.0, 0.1]], atol=1e-12)
    np.testing.assert_allclose(vel_err, [[0.0, 0.2]], atol=1e-12)


def test_compute_figures():
    assert m.real_time_factor(np.array([0, 10e9]), np.array([5e9, 9e9])) == pytest.approx(2.5)
    lat = m.latencies(
        np.array([0, 50, 100]), np.array([10, 60, 110]), np.array([50, 100, 150]), np.array([90, 150, 200])
    )
    np.testing.assert_allclose(lat, [30e-9, 40e-9])


# ---------------------------------------------------------------------------------------------
# synthetic bags


TICK = 0.05
DURATION = 10.0
RADIUS = 0.185


def swarm_truth():
    """Three robots at the vertices of an equilateral triangle around target 0, which moves at
    (0.1, 0) m/s. The side shrinks from 1.5 m to d_u = 1 m over the first 5 s, then stays: the
    lattice error of every robot is |side - 1| = 0.5 (1 - t/5), then 0. Target 1 sits in a far
    corner, never sensed. Yaw 0 throughout."""
    t = np.arange(0, DURATION + 1e-9, TICK)
    side = np.where(t < 5.0, 1.0 + 0.5 * (1 - t / 5.0), 1.0)
    centre = np.column_stack([2.0 + 0.1 * t, np.full_like(t, 2.5)])
    unit = equilateral(math.sqrt(3), angle=math.pi / 2)  # circumradius 1 -> scaled by side / sqrt 3
    robots = centre[:, None] + side[:, None, None] / math.sqrt(3) * unit[None]
    robots = np.concatenate([robots, np.zeros(robots.shape[:2] + (1,))], axis=-1)
    targets = np.stack([centre, np.tile([7.6, 7.6], (len(t), 1))], axis=1)
    return t, robots, targets


def _writer_helpers(ts):
    T = ts.types
    Time, Header = T["builtin_interfaces/msg/Time"], T["std_msgs/msg/Header"]
    Point, Quat, Pose, Vec = (
        T["geometry_msgs/msg/Point"],
        T["geometry_msgs/msg/Quaternion"],
        T["geometry_msgs/msg/Pose"],
        T["geometry_msgs/msg/Vector3"],
    )

    def header(ns, frame="world"):
        return Header(stamp=Time(sec=int(ns // 10**9), nanosec=int(ns % 10**9)), frame_id=frame)

    def pose(x, y, yaw, z=0.0):
        return Pose(
            position=Point(x=float(x), y=float(y), z=float(z)),
            orientation=Quat(x=0.0, y=0.0, z=math.sin(yaw / 2), w=math.cos(yaw / 2)),
        )

    def pose_array(ns, rows, frame="world"):
        return T["geometry_msgs/msg/PoseArray"](header=header(ns, frame), poses=[pose(*r) for r in rows])

    def odometry(ns, xyyaw, vel, child):
        twist = T["geometry_msgs/msg/Twist"](
            linear=Vec(x=float(vel[0]), y=float(vel[1]), z=0.0), angular=Vec(x=0.0, y=0.0, z=0.0)
        )
        return T["nav_msgs/msg/Odometry"](
            header=header(ns, "robot/odom"),
            child_frame_id=child,
            pose=T["geometry_msgs/msg/PoseWithCovariance"](pose=pose(*xyyaw), covariance=np.zeros(36)),
            twist=T["geometry_msgs/msg/TwistWithCovariance"](twist=twist, covariance=np.zeros(36)),
        )

    def joint(ns, velocity, effort):
        return T["sensor_msgs/msg/JointState"](
            header=header(ns, ""),
            name=["wheel_0", "wheel_1", "wheel_2"],
            position=np.zeros(3),
            velocity=np.asarray(velocity, float),
            effort=np.asarray(effort, float),
        )

    def twist(v):
        return T["geometry_msgs/msg/Twist"](
            linear=Vec(x=float(v[0]), y=float(v[1]), z=0.0), angular=Vec(x=0.0, y=0.0, z=float(v[2]))
        )

    def diagnostics(ns, rtf):
        KV, DS = T["diagnostic_msgs/msg/KeyValue"], T["diagnostic_msgs/msg/DiagnosticStatus"]
        world = DS(
            level=0,
            name="world_sim",
            message="lockstep",
            hardware_id="world_sim",
            values=[KV(key="tick", value=str(ns // 50_000_000)), KV(key="real_time_factor", value=f"{rtf:.3f}")],
        )
        return T["diagnostic_msgs/msg/DiagnosticArray"](header=header(ns, ""), status=[world])

    def clock(ns):
        return T["rosgraph_msgs/msg/Clock"](clock=Time(sec=int(ns // 10**9), nanosec=int(ns % 10**9)))

    def servo_status(ns, mode, error_px, cmd):
        """hybrid_servo's servo/status (numbers as decimal strings, "nan" when unknown)."""
        KV, DS = T["diagnostic_msgs/msg/KeyValue"], T["diagnostic_msgs/msg/DiagnosticStatus"]
        status = DS(
            level=0,
            name="hybrid_servo",
            message=mode,
            hardware_id="robot_0",
            values=[
                KV(key="mode", value=mode),
                KV(key="feature_error_px", value=error_px),
                KV(key="feedforward", value="true"),
            ]
            + [KV(key=k, value=f"{v:.6g}") for k, v in zip(("cmd_vx", "cmd_vy", "cmd_wz"), cmd)],
        )
        return T["diagnostic_msgs/msg/DiagnosticArray"](header=header(ns, ""), status=[status])

    def features(ns, rows):
        """camera/features: float32 fields u, v, radius, class_id, one point per row."""
        PF = T["sensor_msgs/msg/PointField"]
        names = ("u", "v", "radius", "class_id")
        data = np.asarray(rows, "<f4").reshape(-1, len(names))
        return T["sensor_msgs/msg/PointCloud2"](
            header=header(ns, "camera"),
            height=1,
            width=len(data),
            fields=[PF(name=n, offset=4 * k, datatype=7, count=1) for k, n in enumerate(names)],
            is_bigendian=False,
            point_step=16,
            row_step=16 * len(data),
            data=np.frombuffer(data.tobytes(), np.uint8),
            is_dense=True,
        )

    return dict(
        pose_array=pose_array,
        odometry=odometry,
        joint=joint,
        twist=twist,
        diagnostics=diagnostics,
        clock=clock,
        servo_status=servo_status,
        features=features,
    )


def write_synthetic_bag(path: Path, scenario_yaml: bool = True) -> dict:
    """A rosbag2 directory (rosbags' MCAP writer) of the swarm above with known errors:
    robot 1's odom is off by 0.01 m in x, robot 0's target velocity by 0.02 m/s in x, robot 2's
    cmd_vel by 0.02 m/s in y; robot 2 has no odom topic at all; one odom message carries NaN and
    one cmd_vel message is garbage (both dropped and counted). Log time: stamp + 1 ms for the wheel
    state, + 4 ms for the wheel command (latency 3 ms), /clock at half speed (real-time factor 2
    would come from /diagnostics, which says 2.5)."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_JAZZY)
    h = _writer_helpers(ts)
    t, robots, targets = swarm_truth()
    stamps = np.round(t * 1e9).astype(np.int64)
    ms = 1_000_000
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        conns = {}

        def put(topic, type_name, msg, log_ns, raw: bytes | None = None):
            if topic not in conns:
                conns[topic] = w.add_connection(topic, type_name, typestore=ts)
            w.write(conns[topic], int(log_ns), raw if raw is not None else bytes(ts.serialize_cdr(msg, type_name)))

        for k, ns in enumerate(stamps):
            put("/clock", "rosgraph_msgs/msg/Clock", h["clock"](ns), 7 * 10**9 + 2 * ns)
            put("/world/robots", "geometry_msgs/msg/PoseArray", h["pose_array"](ns, robots[k]), ns)
            put(
                "/world/targets",
                "geometry_msgs/msg/PoseArray",
                h["pose_array"](ns, np.column_stack([targets[k], [0.0, 0.0]])),
                ns,
            )
            if k % 20 == 0:
                put("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray", h["diagnostics"](ns, 2.5), ns)
            if k == len(stamps) - 1:
                break  # the final state has ground truth only, as world_sim publishes it
            for i in range(3):
                p = f"/robot_{i}/"
                phase = 0.3 * i + t[k]
                put(
                    p + "wheels/state",
                    "sensor_msgs/msg/JointState",
                    h["joint"](ns, [math.sin(phase)] * 3, [0.1 * math.cos(phase)] * 3),
                    ns + ms,
                )
                put(
                    p + "wheels/command",
                    "sensor_msgs/msg/JointState",
                    h["joint"](ns, [], [0.1 * math.cos(phase)] * 3),
                    ns + 4 * ms,
                )
                v = (robots[k + 1, i, :2] - robots[k, i, :2]) / TICK
                desired = [v[0], v[1] + (0.02 if i == 2 else 0.0), 0.0]
                if i == 0 and k == 7:
                    put(p + "cmd_vel", "geometry_msgs/msg/Twist", None, ns + 2 * ms, raw=b"\x00\x01")  # truncated CDR
                else:
                    put(p + "cmd_vel", "geometry_msgs/msg/Twist", h["twist"](desired), ns + 2 * ms)
                if i < 2:
                    rel = m.relative_pose(robots[0, i], robots[k, i])  # yaw 0: a plain shift
                    odom = rel + ([0.01, 0.0, 0.0] if i == 1 else 0.0)
                    if i == 0 and k == 11:
                        odom = [np.nan, 0.0, 0.0]
                    put(p + "odom", "nav_msgs/msg/Odometry", h["odometry"](ns, odom, [0, 0], "base_link"), ns + 3 * ms)
                # target 0 relative to the robot (yaw 0) and its true velocity (0.1, 0)
                rel_target = targets[k, 0] - robots[k, i, :2]
                vel = [0.1 + (0.02 if i == 0 else 0.0), 0.0]
                child = "target" if k >= 10 else ""  # no estimate during the first 10 ticks
                put(
                    p + "tracking/target_estimate",
                    "nav_msgs/msg/Odometry",
                    h["odometry"](ns, [*rel_target, 0.0], vel, child),
                    ns + 3 * ms,
                )
                if i == 0:  # the servo's status and the camera features, for the generic decoders
                    mode, err = ("search", "nan") if k < 5 else ("ibvs", f"{10.0 / (k + 1):.6g}")
                    cmd = [
                        desired[0] + (0.1 if k == 20 else 0.0),
                        desired[1],
                        desired[2],
                    ]  # one tick disagrees with cmd_vel
                    put(
                        p + "servo/status",
                        "diagnostic_msgs/msg/DiagnosticArray",
                        h["servo_status"](ns, mode, err, cmd),
                        ns + 2 * ms,
                    )
                    put(
                        p + "camera/features",
                        "sensor_msgs/msg/PointCloud2",
                        h["features"](ns, [[float(k), -2.0, 5.0, 1.0]] * (k % 3)),
                        ns + ms,
                    )
                others = [j for j in range(3) if j != i]
                s1 = robots[k, others[0], :2] - robots[k, i, :2]
                s2 = robots[k, others[1], :2] - robots[k, i, :2]
                put(
                    p + "tracking/neighbors",
                    "geometry_msgs/msg/PoseArray",
                    h["pose_array"](ns, [[*s1, 0.0, 0.0], [*s2, 0.0, 0.0]], "base_link"),
                    ns + 2 * ms,
                )
    if scenario_yaml:
        (path / "scenario.yaml").write_text("name: synthetic\nrobots:\n  count: 3\n")
    return {"t": t, "robots": robots, "targets": targets}


@pytest.fixture(scope="module")
def synthetic_bag(tmp_path_factory):
    path = tmp_path_factory.mktemp("bags") / "run"
    truth = write_synthetic_bag(path)
    return path, truth


def run_cli(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "swarm_tracking.report.cli", *map(str, args)],
        capture_output=True,
        text=True,
        timeout=120,
        cwd=cwd,
    )


def test_loader_reads_ground_truth_and_robot_series(synthetic_bag):
    path, truth = synthetic_bag
    run = load_run(path)
    assert run.robots.shape == (201, 3, 3) and run.targets.shape == (201, 2, 3)
    np.testing.assert_allclose(run.robots, truth["robots"], atol=1e-9)
    np.testing.assert_allclose(run.targets[..., :2], truth["targets"], atol=1e-9)
    assert run.dropped == {"/robot_0/odom": {"not_finite": 1}, "/robot_0/cmd_vel": {"undecodable": 1}}
    assert len(run.robot[0]["odom"]) == 199 and "odom" not in run.robot[2]
    cmd = run.robot[1]["cmd_vel"]
    assert len(cmd) == 200 and (cmd.stamp == run.truth_ns[:-1]).all()  # ticks from the wheel state's log time
    assert not run.truncated and run.recorder_metadata is None


def test_loader_exposes_any_recorded_topic_generically(synthetic_bag):
    """Figures written outside the report (servo_figures) read any recorded topic from
    ``Run.series``: DiagnosticArray KeyValues as columns (numbers as float with NaN, words as
    strings), PointCloud2 points as structured arrays with their named fields."""
    path, _ = synthetic_bag
    run = load_run(path)
    status = run.topic("/robot_0/servo/status")
    assert status is run.robot[0]["servo/status"] and len(status) == 200
    err = status["feature_error_px"]
    assert err.dtype == float and np.isnan(err[:5]).all()
    np.testing.assert_allclose(err[5:], [float(f"{10.0 / (k + 1):.6g}") for k in range(5, 200)])
    assert status["hybrid_servo/feature_error_px"] is err
    assert list(status["mode"][:6]) == ["search"] * 5 + ["ibvs"] and list(status["hybrid_servo/message"][4:6]) == [
        "search",
        "ibvs",
    ]
    assert list(status["feedforward"][:2]) == ["true", "true"]  # booleans stay words
    world = run.topic("/diagnostics")
    np.testing.assert_allclose(world["world_sim/real_time_factor"], 2.5)
    features = run.robot[0]["camera/features"]
    assert [len(p) for p in features["points"][:4]] == [0, 1, 2, 0]
    pts = features["points"][5]
    assert (
        pts.dtype.names == ("u", "v", "radius", "class_id")
        and pts["u"].tolist() == [5.0, 5.0]
        and pts["radius"][0] == 5.0
    )


def test_report_end_to_end_through_the_command_line(synthetic_bag, tmp_path):
    path, truth = synthetic_bag
    out = tmp_path / "out"
    proc = run_cli(path, "--out", out)
    assert proc.returncode == 0, proc.stderr[-3000:]
    report = json.loads((out / "report.json").read_text())
    lat = report["lattice"]
    assert lat["window"] == "after convergence"
    assert abs(lat["convergence_time"] - 4.5) <= TICK + 1e-9  # 0.5 (1 - t/5) < 0.05 from t = 4.5 s
    t = truth["t"]
    per_tick = np.where(t < 5.0, 0.5 * (1 - t / 5.0), 0.0)  # the same for all three robots
    after = per_tick[t >= lat["convergence_time"] - 1e-9]
    assert lat["after"]["p95"] == pytest.approx(np.percentile(np.repeat(after, 3), 95), abs=1e-9)
    assert lat["after"]["p95_max"] == pytest.approx(after.max(), abs=1e-9) and after.max() < 0.05
    assert lat["final"]["p95"] == pytest.approx(0.0, abs=1e-9)
    assert lat["overall"]["max"] == pytest.approx(0.5)
    tr = report["tracking"]["targets"]
    assert tr[0]["coverage"] == 1.0 and tr[1]["coverage"] == 0.0
    assert tr[0]["centroid_distance"]["max"] < 1e-9 and tr[1]["centroid_distance"]["mean"] is None
    sf = report["safety"]
    assert sf["collisions"] == 0 and sf["target_contacts"] == 0
    headline = report["summary"]  # the flat figures the end-to-end test asserts on
    assert headline["lattice_converged"] is True and headline["lattice_p95_after"] == lat["after"]["p95"]
    assert headline["lattice_p95_after_max_per_tick"] == lat["after"]["p95_max"] and headline["collisions"] == 0
    assert headline["target_coverage"] == [1.0, 0.0] and headline["target_coverage_min"] == 0.0
    assert sf["min_clearance"]["robot_robot"] == pytest.approx(1.0 - 2 * RADIUS)
    xy = truth["robots"][..., :2]
    expected_wall = (
        np.min(np.minimum(np.minimum(xy[..., 0], 8 - xy[..., 0]), np.minimum(xy[..., 1], 8 - xy[..., 1]))) - RADIUS
    )
    assert sf["min_clearance"]["robot_wall"] == pytest.approx(expected_wall)
    est = report["estimation"]
    assert est["odom"]["robot_0"]["position_rmse"] < 1e-9 and est["odom"]["robot_1"]["position_rmse"] == pytest.approx(
        0.01
    )
    assert "robot_2" not in est["odom"]
    assert est["target"]["robot_0"]["velocity_rmse"] == pytest.approx(0.02, abs=1e-9)
    assert est["target"]["robot_1"]["velocity_rmse"] < 1e-9  # central differences of a constant velocity
    assert est["target"]["robot_1"]["samples"] == 190
    sv = report["servo"]["velocity_error_rmse"]
    assert sv["robot_2"]["vy"] == pytest.approx(0.02, abs=1e-9) and sv["robot_1"]["vx"] < 1e-9
    assert sv["robot_0"]["samples"] == 199  # the garbage message is not a tick
    # cmd_vel's ticks (from log times) checked against the stamped copy in servo/status
    assert (
        report["servo"]["cmd_vel_tick_check"]["ticks"] == 199
        and report["servo"]["cmd_vel_tick_check"]["mismatched"] == 1
    )
    cp = report["compute"]
    assert cp["real_time_factor"] == 2.5 and "/diagnostics" in cp["real_time_factor_source"]
    assert cp["latency_sensor_to_command_s"]["p50"] == pytest.approx(0.003) and cp["latency_sensor_to_command_s"][
        "max"
    ] == pytest.approx(0.003)
    assert report["scenario"]["source"].endswith("scenario.yaml") and report["scenario"]["name"] == "synthetic"
    assert report["dropped"] == {"/robot_0/cmd_vel": {"undecodable": 1}, "/robot_0/odom": {"not_finite": 1}}
    expected_plots = {
        "trajectories.png",
        "lattice_error.png",
        "tracking.png",
        "fig09_neighbour_distance.png",
        "fig10_wheel_torques.png",
        "fig11_velocity_x.png",
        "fig12_velocity_y.png",
        "fig13_wheel_speeds.png",
        "fig14_velocity_errors.png",
        "fig16_trajectory.png",
    }
    assert expected_plots <= set(report["plots"])
    for name in expected_plots:
        data = (out / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000, name
    # the table names the headline figures
    assert "converged at 4.5" in proc.stdout and "collisions 0" in proc.stdout
    assert "dropped messages" in proc.stdout
    assert report["left_out"]["known"] is False and "not recorded in the bag" in proc.stdout


def write_truth_mcap(
    path: Path, ticks: int, chunk_size: int = 1024 * 1024, metadata: dict | None = None, targets: bool = False
) -> None:
    """A bare .mcap of ground truth written with the mcap library (an independent writer)."""
    from mcap.writer import Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_JAZZY)
    h = _writer_helpers(ts)
    t, robots, target_xy = swarm_truth()
    with open(path, "wb") as f:
        w = Writer(f, chunk_size=chunk_size)
        w.start(profile="ros2", library="test")
        msgdef, _ = ts.generate_msgdef("geometry_msgs/msg/PoseArray", ros_version=2)
        schema = w.register_schema("geometry_msgs/msg/PoseArray", "ros2msg", msgdef.encode())
        chan = w.register_channel("/world/robots", "cdr", schema)
        tchan = w.register_channel("/world/targets", "cdr", schema) if targets else None
        for k in range(ticks):
            ns = int(round(t[k] * 1e9))
            w.add_message(
                chan, ns, bytes(ts.serialize_cdr(h["pose_array"](ns, robots[k]), "geometry_msgs/msg/PoseArray")), ns
            )
            if tchan is not None:
                rows = np.column_stack([target_xy[k], [0.0, 0.0]])
                w.add_message(
                    tchan, ns, bytes(ts.serialize_cdr(h["pose_array"](ns, rows), "geometry_msgs/msg/PoseArray")), ns
                )
        if metadata:
            w.add_metadata("swarm_tracking", metadata)
        w.finish()


def test_missing_topics_degrade_and_say_so(tmp_path):
    """A bag with ground truth of the robots only (plus the recorder's metadata record): the
    metrics that need robot topics are skipped, with the reason, and the default scenario is used."""
    bag = tmp_path / "truth_only.mcap"
    # as swarm_record writes it (swarm_tracking.bag.writer: non-string values JSON-encoded)
    left_out = {"/robot_0/camera/image_raw": 180, "/robot_1/camera/image_raw": 180}
    write_truth_mcap(
        bag,
        40,
        metadata={
            "images": "every:10",
            "left_out": json.dumps(left_out),
            "left_out_total": "360",
            "skipped_topics": "[]",
        },
    )
    proc = run_cli(bag, "--no-plots", "--json-only")
    assert proc.returncode == 0, proc.stderr[-3000:]
    report = json.loads(proc.stdout)
    assert report["recorder"] == {
        "images": "every:10",
        "left_out": left_out,
        "left_out_total": 360,
        "skipped_topics": [],
    }
    assert report["left_out"]["known"] and report["left_out"]["total"] == 360
    assert report["left_out"]["grouped"] == {"/robot_*/camera/image_raw": {"messages": 360, "topics": 2}}
    assert report["scenario"]["source"].startswith("default scenario")
    assert report["lattice"]["overall"]["max"] == pytest.approx(0.5)
    assert any(s.startswith("tracking: no targets") for s in report["skipped"])
    assert any(s.startswith("odom RMSE") for s in report["skipped"])
    assert any(s.startswith("velocity errors") for s in report["skipped"])
    assert report["plots"] == []
    # the table shows the recorder's note
    proc = run_cli(bag, "--no-plots", "--out", tmp_path / "r")
    assert (
        "left out of the bag: images every:10: left out 360 messages: 360 of /robot_*/camera/image_raw (2 topics)"
        in proc.stdout
    )


def test_a_truncated_bag_is_read_up_to_the_cut(tmp_path):
    """A writer killed mid-run leaves chunks without a summary or end magic: the report reads the
    complete chunks and says the bag was cut."""
    whole = tmp_path / "whole.mcap"
    write_truth_mcap(whole, 201, chunk_size=4096, targets=True)
    cut = tmp_path / "cut"
    cut.mkdir()
    data = whole.read_bytes()
    (cut / "cut.mcap").write_bytes(data[: len(data) // 2])
    run = load_run(cut)
    assert run.truncated and any("truncated" in n for n in run.notes)
    assert 40 < len(run.truth_t) < 201
    np.testing.assert_allclose(run.truth_t, np.arange(len(run.truth_t)) * TICK)  # a prefix, in order
    proc = run_cli(cut, "--no-plots")
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert "bag truncated" in proc.stdout


def test_not_a_bag_exits_2_with_one_line(tmp_path):
    proc = run_cli(tmp_path / "nothing")
    assert proc.returncode == 2 and "no such bag" in proc.stderr and "Traceback" not in proc.stderr
    (tmp_path / "empty").mkdir()
    proc = run_cli(tmp_path / "empty")
    assert proc.returncode == 2 and "no .mcap file" in proc.stderr


# ---------------------------------------------------------------------------------------------
# the loader's raw CDR readers against rclpy's deserialiser


def _loader_messages() -> list[tuple[str, object]]:
    """A message of every type report.load decodes, with its edge cases: empty and long sequences,
    a NaN, an empty child_frame_id (an invalid odometry), multi-byte strings, odd string lengths
    (alignment), PointCloud2 fields of every datatype."""
    from builtin_interfaces.msg import Time
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    from geometry_msgs.msg import Point, PointStamped, Pose, PoseArray, Quaternion, Twist, TwistStamped
    from nav_msgs.msg import Odometry
    from rosgraph_msgs.msg import Clock
    from sensor_msgs.msg import JointState, PointCloud2, PointField
    from std_msgs.msg import Header

    def header(ns: int, frame: str = "odom") -> Header:
        return Header(stamp=Time(sec=ns // 10**9, nanosec=ns % 10**9), frame_id=frame)

    def pose(k: float) -> Pose:
        q = Quaternion(x=0.01 * k, y=-0.02 * k, z=math.sin(0.3 * k), w=math.cos(0.3 * k))
        return Pose(position=Point(x=1.5 * k, y=-0.25 * k, z=0.125), orientation=q)

    out: list[tuple[str, object]] = []
    for n, frame in ((0, ""), (1, "w"), (7, "world")):
        out.append(
            (
                "geometry_msgs/msg/PoseArray",
                PoseArray(header=header(5 * 10**7 * n, frame), poses=[pose(k) for k in range(n)]),
            )
        )
    flagged = PoseArray(header=header(10**8, "base_link"), poses=[pose(1), pose(2)])
    flagged.poses[1].orientation = Quaternion(x=1.0, y=0.0, z=0.0, w=0.0)  # observation/targets' occlusion flag
    out.append(("geometry_msgs/msg/PoseArray", flagged))
    bad = PoseArray(header=header(10**9), poses=[pose(1), pose(2)])
    bad.poses[1].position.y = math.nan
    out.append(("geometry_msgs/msg/PoseArray", bad))
    for names in ([], ["w0", "wheel_1", "ö"]):
        k = len(names)
        js = JointState(header=header(123_456_789, "ab"), name=names, position=[0.5] * k, velocity=[-1.25] * k)
        js.effort = [0.1 * i for i in range(k)]
        out.append(("sensor_msgs/msg/JointState", js))
    out.append(("sensor_msgs/msg/JointState", JointState(header=header(1), position=[math.inf])))
    tw = Twist()
    tw.linear.x, tw.linear.y, tw.linear.z, tw.angular.x, tw.angular.y, tw.angular.z = 0.1, -0.2, 0.3, 0.4, 0.5, -0.6
    out.append(("geometry_msgs/msg/Twist", tw))
    for frame in ("", "bas", "base_link"):
        out.append(("geometry_msgs/msg/TwistStamped", TwistStamped(header=header(7 * 10**8, frame), twist=tw)))
    for child in ("", "b", "base_link"):
        odom = Odometry(header=header(2 * 10**9 + 5, "odom"), child_frame_id=child)
        odom.pose.pose = pose(3)
        odom.pose.covariance = [float(i) for i in range(36)]
        odom.twist.twist = tw
        out.append(("nav_msgs/msg/Odometry", odom))
    nan_odom = Odometry(header=header(3), child_frame_id="base_link")
    nan_odom.twist.twist.angular.z = math.nan
    out.append(("nav_msgs/msg/Odometry", nan_odom))
    out.append(
        ("geometry_msgs/msg/PointStamped", PointStamped(header=header(9, "map"), point=Point(x=1.0, y=2.0, z=-3.0)))
    )
    out.append(("geometry_msgs/msg/PointStamped", PointStamped(header=header(9), point=Point(x=math.nan))))
    statuses = [
        DiagnosticStatus(
            level=b"\x01",
            name="hybrid_servo",
            message="ibvs",
            hardware_id="r0",
            values=[KeyValue(key="feature_error_px", value="3.5"), KeyValue(key="mode", value="ibvs")],
        ),
        DiagnosticStatus(level=b"\x00", name="world_sim", message="", hardware_id="", values=[]),
        DiagnosticStatus(
            level=b"\x02", name="hybrid_servo", message="twice: the later wins", values=[KeyValue(key="k", value="é")]
        ),
    ]
    out.append(("diagnostic_msgs/msg/DiagnosticArray", DiagnosticArray(header=header(10**9, "x"), status=statuses)))
    out.append(("diagnostic_msgs/msg/DiagnosticArray", DiagnosticArray(header=header(0))))
    out.append(("rosgraph_msgs/msg/Clock", Clock(clock=Time(sec=12, nanosec=345))))
    fields = [
        PointField(name=name, offset=4 * k, datatype=dt, count=1)
        for k, (name, dt) in enumerate([("u", 7), ("v", 7), ("radius", 7), ("class_id", 6), ("i8", 1), ("u8", 2)])
    ]
    fields.append(PointField(name="vector", offset=24, datatype=7, count=3))  # count 3: left out
    data = np.arange(2 * 40, dtype=np.uint8).tobytes()
    for width, payload in ((2, data), (0, b""), (3, data)):  # the last: short data
        cloud = PointCloud2(
            header=header(4, "cam"),
            height=1,
            width=width,
            fields=fields,
            is_bigendian=False,
            point_step=40,
            row_step=40 * width,
            data=payload,
            is_dense=True,
        )
        out.append(("sensor_msgs/msg/PointCloud2", cloud))
    return out


def _outcome(read, type_name: str, data: bytes):
    from swarm_tracking.report.load import Malformed

    try:
        return read(type_name, data)
    except Malformed:
        return "undecodable"
    except ValueError as err:
        return f"dropped: {err}"


def _same(a, b) -> bool:
    if isinstance(a, str) or isinstance(b, str):
        return a == b
    (stamp_a, values_a), (stamp_b, values_b) = a, b
    if stamp_a != stamp_b or set(values_a) != set(values_b):
        return False
    for key, va in values_a.items():
        vb = values_b[key]
        if isinstance(va, np.ndarray):
            if va.dtype != vb.dtype or va.shape != vb.shape:
                return False
            # field by field: a structured array's gaps (PointCloud2's point_step) hold no value
            if any(va[f].tobytes() != vb[f].tobytes() for f in va.dtype.names or [None]):
                return False
        elif va != vb or type(va) is not type(vb):
            return False
    return True


def test_the_raw_cdr_readers_read_what_rclpys_deserialiser_reads():
    """report.load reads its topics straight from the CDR bytes (RAW_EXTRACTORS). From rclpy's own
    serialisation of each message it must give what rclpy's deserialised message gives through the
    object extractors (EXTRACTORS): the same stamp and values bit for bit, the same drop (not_finite,
    short_data). Every truncation of a message is undecodable (the hard rule: truncated messages are
    dropped and counted); rclpy's deserialiser, where it also refuses the bytes, agrees, but it reads
    some truncated sequences as empty ones ("sequence size exceeds remaining buffer" on stderr) and
    would keep such a message."""
    from rclpy.serialization import deserialize_message, serialize_message

    from swarm_tracking.report import load

    def raw(type_name: str, data: bytes):
        return load.extract(type_name, data, {})

    def reference(type_name: str, data: bytes):
        try:
            msg = deserialize_message(data, load.message_class(type_name))
        except Exception as err:  # noqa: BLE001 - rclpy's failure to deserialise
            raise load.Malformed(str(err)) from err
        return load.EXTRACTORS[type_name](msg)

    messages = _loader_messages()
    assert {t for t, _ in messages} == set(load.EXTRACTORS) == set(load.RAW_EXTRACTORS)
    outcomes, refused_by_both = set(), 0
    for type_name, msg in messages:
        data = serialize_message(msg)
        expected = _outcome(reference, type_name, data)
        assert _same(_outcome(raw, type_name, data), expected), (type_name, msg)
        outcomes.add(expected if isinstance(expected, str) else "read")
        # rclpy's buffer may end in up to 8 bytes of alignment padding that no field needs
        whole = _outcome(raw, type_name, data)
        needed = len(data)
        while needed > len(data) - 8 and _same(_outcome(raw, type_name, data[: needed - 1]), whole):
            needed -= 1
        for cut in range(needed - 1, 3, -1):  # every truncation
            assert _outcome(raw, type_name, data[:cut]) == "undecodable", (type_name, cut, len(data), msg)
            refused_by_both += _outcome(reference, type_name, data[:cut]) == "undecodable"
    # the edge cases reached every outcome, and rclpy refuses most truncations too
    assert outcomes == {"read", "dropped: not_finite", "dropped: short_data"}
    assert refused_by_both > 1000, refused_by_both


def test_metrics_do_not_import_the_controllers():
    """docs/architecture.md §7: the judge does not share the controllers' internals."""
    code = (
        "import sys; import swarm_tracking.report.cli, swarm_tracking.report.compute, swarm_tracking.report.plots; "
        "bad = [n for n in ('interaction', 'tracking', 'observation', 'servo', 'ekf', 'nekf') "
        "if 'swarm_tracking.core.' + n in sys.modules]; print(bad)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "[]"


def test_latency_from_wall_clock_publish_times_and_process_figures_beside_the_bag(tmp_path):
    """A bag whose log time is the header stamp (as swarm_record writes it) but whose publish
    time is a wall clock gives the per-tick latency sensor -> wheels/command from the publish
    times; world_sim's summary.json and per-child resources in launch.json are picked up."""
    from mcap.writer import Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_JAZZY)
    h = _writer_helpers(ts)
    t, robots, _ = swarm_truth()
    bag = tmp_path / "wall"
    bag.mkdir()
    wall0, ms = 1_797_000_000 * 10**9, 1_000_000
    with open(bag / "wall_0.mcap", "wb") as f:
        w = Writer(f)
        w.start(profile="ros2", library="test")
        chans = {}
        for topic, type_name in (
            ("/world/robots", "geometry_msgs/msg/PoseArray"),
            ("/robot_0/wheels/state", "sensor_msgs/msg/JointState"),
            ("/robot_0/wheels/command", "sensor_msgs/msg/JointState"),
        ):
            msgdef, _ = ts.generate_msgdef(type_name, ros_version=2)
            chans[topic] = (
                w.register_channel(topic, "cdr", w.register_schema(type_name, "ros2msg", msgdef.encode())),
                type_name,
            )

        def put(topic, msg, log_ns, pub_ns):
            chan, type_name = chans[topic]
            w.add_message(
                chan, log_time=int(log_ns), data=bytes(ts.serialize_cdr(msg, type_name)), publish_time=int(pub_ns)
            )

        for k in range(20):
            ns = int(round(t[k] * 1e9))
            wall = wall0 + k * 200 * ms  # real-time factor 0.25
            put("/world/robots", h["pose_array"](ns, robots[k]), ns, wall)
            put("/robot_0/wheels/state", h["joint"](ns, [0.0] * 3, [0.0] * 3), ns, wall + ms)
            put("/robot_0/wheels/command", h["joint"](ns, [], [0.0] * 3), ns, wall + ms + (5 + k % 2) * ms)  # 5 or 6 ms
        w.finish()
    (bag / "summary.json").write_text(
        json.dumps(
            {
                "real_time_factor": 0.25,
                "wall_time": 4.0,
                "sim_time": 1.0,
                "ticks": 20,
                "min_clearance": {"robot_robot": 0.6},
                "robots": [{"name": "/robot_0", "contacts": {"robot": 0}, "late_ticks": 0}],
            }
        )
    )
    (bag / "launch.json").write_text(
        json.dumps(
            {
                "wall_time": 6.5,
                "children": [
                    {"name": "world_sim", "role": "world", "cpu_seconds": 2.0, "max_rss_mb": 100.0},
                    {"name": "robot_0", "role": "robot", "cpu_seconds": 3.0, "max_rss_mb": 180.0},
                    {"name": "robot_1", "role": "robot", "cpu_seconds": 5.0, "max_rss_mb": 190.0},
                ],
            }
        )
    )
    proc = run_cli(bag, "--no-plots", "--json-only")
    assert proc.returncode == 0, proc.stderr[-3000:]
    cp = json.loads(proc.stdout)["compute"]
    assert cp["latency_sensor_to_command_s"]["p50"] == pytest.approx(0.0055, abs=5e-4)
    assert cp["latency_sensor_to_command_s"]["max"] == pytest.approx(0.006) and "publish time" in cp["latency_clock"]
    assert cp["world_summary"]["real_time_factor"] == 0.25
    pr = cp["per_robot_process"]
    assert pr["processes"] == 2 and pr["cpu_seconds_mean"] == 4.0 and pr["max_rss_mb_max"] == 190.0
    assert pr["cpu_ms_per_tick_mean"] == pytest.approx(4000.0 / 20)


def test_the_loader_keeps_observation_targets_occlusion_flag():
    """observation/targets marks a target a nearer neighbour partly hides by a half-turn about x
    (docs/algorithms.md A.5), which reads as yaw 0 like the identity: the loader keeps the flag as
    ``occluded`` beside the poses (bench/nekf_replay.py hands it to the estimator as the node did)."""
    from swarm_tracking.report import load
    from swarm_tracking.ros import cdr

    data = cdr.points_pose_array(
        [[1.0, 0.5], [2.0, -0.5], [3.0, 0.0]], 10**8, "base_link", z=[0.0, 1.0, 0.0], occluded=[False, True, True]
    )
    stamp, values = load.extract("geometry_msgs/msg/PoseArray", data, {})
    assert stamp == 10**8
    assert values["occluded"].tolist() == [0.0, 1.0, 1.0]
    np.testing.assert_array_equal(values["poses"][:, :3], [[1.0, 0.5, 0.0], [2.0, -0.5, 1.0], [3.0, 0.0, 0.0]])
    _, empty = load.extract("geometry_msgs/msg/PoseArray", cdr.points_pose_array(np.zeros((0, 2)), 0, "b"), {})
    assert empty["occluded"].shape == (0,)

"""Hybrid visual servo (docs/algorithms.md D, eq. 2): interaction matrix, IBVS convergence, feed-forward,
depth, mode switching; and the hybrid_servo node as a real process (cmd_vel + servo/status)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from swarm_tracking.core.camera import PinholeCamera
from swarm_tracking.core.servo import (
    AdaptiveGain,
    DepthObserver,
    HybridServo,
    ServoConfig,
    desired_feature_y,
    feature_from_point,
    feature_velocity_of_target,
    feedforward_weight,
    point_interaction_matrix,
    project_point,
    robot_interaction_matrix,
)

CAMERA = PinholeCamera()  # config/default.yaml: 160x120, 90 deg, 0.15 m ahead, 0.30 m up
TARGET_HEIGHT = 0.15  # target centre above the floor (radius 0.15)
TARGET_RADIUS = 0.15
TICK = 0.05


def rotation(angle):
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s], [s, c]])


def in_robot_frame(point_world, pose):
    """World point (x, y[, z]) -> base_link of a robot at pose (x, y, theta)."""
    xy = rotation(pose[2]).T @ (np.asarray(point_world[:2]) - pose[:2])
    return np.array([xy[0], xy[1], point_world[2] if len(point_world) > 2 else TARGET_HEIGHT])


def integrate(pose, twist, dt, substeps=10):
    pose = np.array(pose, dtype=float)
    for _ in range(substeps):
        pose[:2] += rotation(pose[2]) @ twist[:2] * (dt / substeps)
        pose[2] += twist[2] * dt / substeps
    return pose


# --- interaction matrix ----------------------------------------------------------------------

points = st.tuples(st.floats(0.5, 6.0), st.floats(-3.0, 3.0), st.floats(0.0, 0.28))
twists = st.tuples(st.floats(-1, 1), st.floats(-1, 1), st.floats(-2, 2))
mounts = st.builds(PinholeCamera, mount_x=st.floats(0.0, 0.4), mount_z=st.floats(0.29, 0.6))


@settings(max_examples=200, deadline=None)
@given(points, twists, mounts)
def test_robot_interaction_matrix_is_the_jacobian_of_the_projection(point, twist, camera):
    """L_r(x, y, Z, a) @ twist = d/dt of the projection of a static point, for random poses
    (the point relative to the robot) and mountings (height, offset)."""
    point, twist = np.array(point), np.array(twist)
    point[0] += camera.mount_x  # in front of the camera
    x, y, depth = project_point(point, camera)
    h = 1e-6

    def moved(sign):
        pose = integrate(np.zeros(3), sign * twist, h, substeps=1)
        return np.array(project_point(in_robot_frame(point, pose), camera)[:2])

    numeric = (moved(1.0) - moved(-1.0)) / (2 * h)
    analytic = robot_interaction_matrix(x, y, depth, camera.mount_x) @ twist
    np.testing.assert_allclose(analytic, numeric, rtol=1e-4, atol=1e-5)


@settings(max_examples=100, deadline=None)
@given(points, twists, st.tuples(st.floats(-0.4, 0.4), st.floats(-0.4, 0.4)))
def test_moving_target_feature_velocity_is_the_jacobian_with_target_motion(point, twist, target_velocity):
    """s_dot = L_r (twist - [v_t; 0]): the target's share is v_p = -L_r[:, :2] v_t (Fig. 15)."""
    point, twist, v_t = np.array(point), np.array(twist), np.array(target_velocity)
    point[0] += CAMERA.mount_x
    x, y, depth = project_point(point, CAMERA)
    h = 1e-6

    def seen(sign):
        pose = integrate(np.zeros(3), sign * twist, h, substeps=1)
        moved_target = np.r_[point[:2] + sign * h * v_t, point[2]]  # v_t in the (initial) robot axes
        return np.array(project_point(in_robot_frame(moved_target, pose), CAMERA)[:2])

    numeric = (seen(1.0) - seen(-1.0)) / (2 * h)
    L = robot_interaction_matrix(x, y, depth, CAMERA.mount_x)
    analytic = L @ twist + feature_velocity_of_target(x, y, depth, CAMERA.mount_x, v_t)
    np.testing.assert_allclose(analytic, numeric, rtol=1e-4, atol=1e-5)


@settings(max_examples=100, deadline=None)
@given(
    st.tuples(st.floats(-2, 2), st.floats(-2, 2), st.floats(0.3, 6)),
    st.tuples(*[st.floats(-1, 1)] * 6),
)
def test_point_interaction_matrix_is_the_jacobian_for_a_free_camera(point_camera, camera_twist):
    """The 6-dof rows of docs/algorithms.md D: a static point seen by a camera moving with (v, w)."""
    p, (v, w) = np.array(point_camera), (np.array(camera_twist[:3]), np.array(camera_twist[3:]))
    h = 1e-6

    def seen(sign):
        q = p - sign * h * (v + np.cross(w, p))  # first order is enough for a central difference
        return q[:2] / q[2]

    numeric = (seen(1.0) - seen(-1.0)) / (2 * h)
    analytic = point_interaction_matrix(p[0] / p[2], p[1] / p[2], p[2]) @ np.r_[v, w]
    np.testing.assert_allclose(analytic, numeric, rtol=1e-4, atol=1e-5)


def test_camera_above_the_target_gives_rank_two():
    x, y, depth = project_point(np.array([1.5, 0.2, TARGET_HEIGHT]), CAMERA)
    assert np.linalg.matrix_rank(robot_interaction_matrix(x, y, depth, CAMERA.mount_x)) == 2
    level = PinholeCamera(mount_z=TARGET_HEIGHT)  # camera at the target's height: the y row vanishes
    x, y, depth = project_point(np.array([1.5, 0.2, TARGET_HEIGHT]), level)
    assert np.linalg.matrix_rank(robot_interaction_matrix(x, y, depth, level.mount_x)) == 1


def test_projection_conventions():
    # Straight ahead, below the camera: centred horizontally, below the image centre.
    x, y, depth = project_point(np.array([2.15, 0.0, TARGET_HEIGHT]), CAMERA)
    assert x == 0.0 and y > 0.0 and math.isclose(depth, 2.0)
    assert math.isclose(y, desired_feature_y(CAMERA, 2.15, TARGET_HEIGHT))
    # To the left of the robot (+y): left of the image centre (x < 0).
    assert project_point(np.array([2.0, 0.5, TARGET_HEIGHT]), CAMERA)[0] < 0.0
    assert feature_from_point(np.array([-1.0, 0.0, 0.1]), CAMERA, TARGET_RADIUS) is None
    assert math.isclose(CAMERA.fx, 80.0)


def test_conventions_agree_with_the_renderer():
    """The servo's project_point gives the pixels of PinholeCamera.project, which the renderer draws with."""
    pinhole = PinholeCamera()
    pts = np.array([[2.0, 0.3, 0.15], [1.0, -0.4, 0.0], [4.0, 1.0, 0.25]])
    u, v, depth = pinhole.project(pts)
    for point, ui, vi, zi in zip(pts, u, v, depth):
        x, y, z = project_point(point, CAMERA)
        np.testing.assert_allclose([CAMERA.fx * x, CAMERA.fx * y, z], [ui - pinhole.cx, vi - pinhole.cy, zi])
    out = HybridServo(ServoConfig(camera=pinhole)).step(None, (5.0, 10.0, 6.0), None, TICK)
    assert out.mode == "hybrid" and out.twist[2] < 0.0


# --- gain and depth ----------------------------------------------------------------------------


def test_adaptive_gain_is_visps():
    gain = AdaptiveGain(4.0, 1.0, 30.0)
    assert gain(0.0) == pytest.approx(4.0) and gain(1e3) == pytest.approx(1.0)
    h = 1e-7
    assert (gain(h) - gain(0.0)) / h == pytest.approx(-30.0, rel=1e-4)  # slope_at_zero, decreasing
    assert AdaptiveGain(2.5)(0.3) == 2.5 and not AdaptiveGain(2.5).adaptive


def test_depth_from_ir_then_size_then_observer():
    observer = DepthObserver()
    twist, still = np.array([0.2, 0.0, 0.0]), np.zeros(2)  # approaching at 0.2 m/s
    depth, source = observer.step(TICK, twist, still, 0.0, ir_depth=2.0, size_depth=2.3, size_radius_px=5.2)
    assert source == "ir" and depth == pytest.approx(2.0, abs=0.02)  # IR wins over the size (std 0.13 m)
    depth, source = observer.step(TICK, twist, still, 0.0, size_depth=1.99, size_radius_px=6.0)
    assert source == "size"
    for _ in range(20):  # 1 s with no measurement: the observer integrates Z_dot = -vx
        depth, source = observer.step(TICK, twist, still, 0.0)
    assert source == "observer" and depth == pytest.approx(2.0 - 0.05 * 0.2 - 1.0 * 0.2, abs=0.03)
    # the target moving away as fast as we approach: the depth stays
    moving = DepthObserver()
    moving.step(TICK, twist, still, 0.0, ir_depth=1.5)
    for _ in range(20):
        depth, _ = moving.step(TICK, twist, np.array([0.2, 0.0]), 0.0)
    assert depth == pytest.approx(1.5, abs=1e-9)
    # a measurement far off restarts the filter on it (another target)
    depth, _ = moving.step(TICK, twist, still, 0.0, ir_depth=3.0)
    assert depth == pytest.approx(3.0)


def test_servo_reports_depth_source_and_prefers_ir():
    servo = HybridServo(ServoConfig(min_dwell_ticks=1))
    out = servo.step(None, (0.0, 12.0, 80 * 0.15 / 1.2), None, TICK, ir_depth=1.0)
    assert out.depth_source == "ir" and out.depth == pytest.approx(1.0, abs=0.02)
    servo = HybridServo(ServoConfig(min_dwell_ticks=1))
    out = servo.step(None, (0.0, 12.0, 80 * 0.15 / 1.2), None, TICK)
    assert out.depth_source == "size" and out.depth == pytest.approx(1.2)
    out = servo.step(None, None, (2.15, 0.0, 0.0, 0.0), TICK)
    assert out.depth_source in ("observer", "estimate")


# --- closed loop on the projection -----------------------------------------------------------


def simulate(
    servo,
    pose,
    target,
    goal_world=None,
    ticks=100,
    pixel_noise=0.0,
    dropout=0.0,
    with_estimate=False,
    seed=0,
    target_velocity=(0.0, 0.0),
    hidden=None,
    goal_from_target=None,
):
    """Kinematic robot (twist applied exactly) looking at a target (static, or moving at a constant
    world velocity); ``hidden(k)`` True hides the feature at tick k; ``goal_from_target`` = d puts
    the goal d short of the (true) target. Returns the history [(mode, true u error, twist, out)]."""
    rng = np.random.default_rng(seed)
    target = np.array(target, dtype=float)
    velocity = np.array(target_velocity, dtype=float)
    history = []
    for k in range(ticks):
        rel = in_robot_frame(target, pose)
        feature = feature_from_point(rel, CAMERA, TARGET_RADIUS)
        if feature is not None and pixel_noise > 0:
            noise = pixel_noise * rng.standard_normal(2)
            feature = (feature[0] + noise[0], feature[1] + noise[1], feature[2])
        if rng.random() < dropout or (hidden is not None and hidden(k)):
            feature = None
        v_robot_axes = rotation(pose[2]).T @ velocity
        estimate = np.r_[rel[:2], v_robot_axes] if with_estimate else None
        goal = None if goal_world is None else in_robot_frame(goal_world, pose)[:2]
        if goal_from_target is not None:
            goal = rel[:2] - goal_from_target * rel[:2] / np.linalg.norm(rel[:2])
        out = servo.step(goal, feature, estimate, TICK)
        true_feature = feature_from_point(rel, CAMERA, TARGET_RADIUS)
        history.append(
            (
                out.mode,
                math.nan if true_feature is None else true_feature[0],
                out.twist,
                out,
                math.nan if true_feature is None else true_feature[1],
            )
        )
        pose = integrate(pose, out.twist, TICK)
        target[:2] += velocity * TICK
    return history, pose


@settings(max_examples=40, deadline=None)
@given(
    st.floats(-0.6, 0.6),  # heading offset: the target starts inside the 90 deg view
    st.floats(1.0, 4.0),
    st.floats(-1.0, 0.3),  # the goal keeps the robot >= 0.7 m from the target
    st.floats(-1.0, 1.0),
)
def test_hybrid_centres_a_static_target_from_random_headings(offset, distance, goal_dx, goal_dy):
    target = np.array([distance, 0.0, TARGET_HEIGHT])
    pose = np.array([0.0, 0.0, offset])
    goal = np.array([goal_dx, goal_dy])  # the robot translates meanwhile (known motion)
    history, _ = simulate(HybridServo(), pose, target, goal_world=goal, ticks=100)
    errors = np.array([h[1] for h in history])
    assert history[-1][0] == "hybrid"
    assert np.all(np.abs(errors[-20:]) < 1.0)  # below 1 px over the last second


@settings(max_examples=40, deadline=None)
@given(
    st.floats(0.8, 3.0),  # distance to the target
    st.floats(-0.6, 0.6),  # bearing of the target
    st.floats(-0.4, 0.4),  # heading offset on top (the target stays in view)
    st.floats(0.7, 1.5),  # desired range
)
def test_ibvs_drives_the_feature_error_below_one_pixel_from_random_poses(distance, bearing, offset, desired):
    """Pure IBVS (eq. 2, pseudo-inverse of the 2x3 L_r): both feature rows, so range too."""
    target = np.array([distance * math.cos(bearing), distance * math.sin(bearing), TARGET_HEIGHT])
    if feature_from_point(in_robot_frame(target, np.array([0.0, 0.0, offset])), CAMERA, TARGET_RADIUS) is None:
        offset = 0.0
    servo = HybridServo(ServoConfig(strategy="ibvs", desired_range=desired))
    history, pose = simulate(servo, np.array([0.0, 0.0, offset]), target, ticks=160)
    assert history[-1][0] == "ibvs"
    u_err = np.array([h[1] for h in history[-20:]])
    v_err = np.array([h[4] for h in history[-20:]]) - CAMERA.fx * servo.desired_y
    assert np.all(np.hypot(u_err, v_err) < 1.0), (u_err[-1], v_err[-1])
    assert np.linalg.norm(in_robot_frame(target, pose)[:2]) == pytest.approx(desired, abs=0.02)


@pytest.mark.parametrize("strategy", ["ibvs", "hybrid"])
def test_feed_forward_removes_the_lag_on_a_moving_target(strategy):
    """Constant-velocity target across the view: without v_p_hat a steady lag of about
    |v_p| / lambda remains; with it the error goes to zero (eq. 2)."""
    lags = {}
    for ff in (False, True):
        servo = HybridServo(ServoConfig(strategy=strategy, feedforward=ff, translation_feedforward=ff))
        history, _ = simulate(
            servo,
            np.zeros(3),
            [1.0, 0.0, TARGET_HEIGHT],
            ticks=300,
            with_estimate=True,
            target_velocity=(0.05, 0.15),
            goal_from_target=1.0 if strategy == "hybrid" else None,
        )
        assert [h[0] for h in history[-100:]] == [strategy] * 100
        lags[ff] = abs(np.mean([h[1] for h in history[-100:]]))
    assert lags[False] > 1.0  # px
    assert lags[True] < 0.05 and lags[False] > 20 * lags[True]


def test_pbvs_then_ibvs_from_any_heading_with_an_estimate():
    for heading in np.linspace(-math.pi, math.pi, 13):
        for distance in (1.0, 2.5, 4.0):
            target = np.array([distance, 0.0, TARGET_HEIGHT])
            history, _ = simulate(HybridServo(), np.array([0.0, 0.0, heading]), target, ticks=120, with_estimate=True)
            errors = np.array([h[1] for h in history])
            assert history[-1][0] == "hybrid"
            assert np.all(np.abs(errors[-20:]) < 1.0)


@pytest.mark.parametrize("seed", range(3))
def test_ibvs_rides_through_dropouts_and_noise(seed):
    """30 % missed detections, 0.5 px noise: the held, propagated feature keeps IBVS smooth."""
    target = np.array([2.5, 0.0, TARGET_HEIGHT])
    history, _ = simulate(
        HybridServo(), np.array([0.0, 0.0, 0.4]), target, ticks=100, pixel_noise=0.5, dropout=0.3, seed=seed
    )
    modes = [h[0] for h in history]
    errors = np.abs([h[1] for h in history])
    yaw_rates = np.array([h[2][2] for h in history])
    assert modes[-1] == "hybrid" and modes[-40:].count("hybrid") >= 30  # 3 misses in a row: pbvs
    assert errors[-20:].mean() < 1.0
    assert np.abs(np.diff(yaw_rates[-40:])).max() < 0.1  # no kicks, even across the switches


def test_search_turns_until_the_target_appears():
    target = np.array([2.0, 0.0, TARGET_HEIGHT])
    history, _ = simulate(HybridServo(), np.array([0.0, 0.0, math.pi]), target, ticks=200)
    modes = [h[0] for h in history]
    assert modes[0] == "search"
    assert modes[-1] == "hybrid"
    assert abs(history[-1][1]) < 1.0


def nearest_in_view(targets, pose):
    """What a tracker hands the servo (C.1): the index, feature and estimate (x, y, 0, 0) of the target of
    largest 1/d^2 among those the camera sees from ``pose``, or (None, None, None)."""
    seen = []
    for k, target in enumerate(targets):
        rel = in_robot_frame(target, pose)
        feature = feature_from_point(rel, CAMERA, TARGET_RADIUS)
        if feature is not None:
            seen.append((1.0 / float(rel[0] ** 2 + rel[1] ** 2), k, rel, feature))
    if not seen:
        return None, None, None
    _, k, rel, feature = max(seen, key=lambda c: c[0])
    return k, feature, np.r_[rel[:2], 0.0, 0.0]


def test_the_initial_survey_finds_the_nearest_target_behind_the_camera():
    """HybridServo ``initial_survey`` (docs/algorithms.md D): a target 4 m ahead is in view at the start,
    a nearer one 1.5 m behind is not. The servo is handed, each tick, the feature and estimate of the
    target a tracker would follow, the largest 1/d^2 among those in view (C.1). Without the survey the
    robot keeps the one ahead; with it, it turns once round (at max_yaw_rate) and ends on the nearer one."""
    targets = [np.array([4.0, 0.2, TARGET_HEIGHT]), np.array([-1.5, -0.3, TARGET_HEIGHT])]

    def run(survey: bool) -> tuple[int, list]:
        servo = HybridServo(ServoConfig(initial_survey=survey))
        pose, followed, rates = np.array([0.0, 0.0, 0.0]), None, []
        for _ in range(200):
            seen, feature, estimate = nearest_in_view(targets, pose)
            followed = followed if seen is None else seen
            out = servo.step(None, feature, estimate, TICK)
            rates.append(out.twist[2])
            pose = integrate(pose, out.twist, TICK)
        return followed, rates

    kept, rates = run(False)
    assert kept == 0 and max(abs(r) for r in rates) < 1.0
    found, rates = run(True)
    assert found == 1
    turn = int(math.ceil(2 * math.pi / (ServoConfig().max_yaw_rate * TICK)))
    assert rates[: turn - 1] == [ServoConfig().max_yaw_rate] * (turn - 1)  # once round, then the laws


def test_the_survey_counted_by_the_odometry_faces_its_target_on_a_robot_that_lags_its_command():
    """HybridServo ``survey_turn: odometry`` turns the survey's held bearing by the odometry's yaw rate
    (``measured_yaw_rate``; docs/algorithms.md D "Initial survey"). The robot's yaw rate follows the command
    with a first-order lag (0.3 s), so it overshoots when the command reverses. Counted by the odometry, the
    survey ends facing the nearer target, behind the robot at the start. Counted by the command (the
    default), it ends off by more than the camera's half-angle, and the robot keeps the far target."""
    targets = [np.array([4.0, 0.2, TARGET_HEIGHT]), np.array([-1.5, -0.3, TARGET_HEIGHT])]
    lag = 0.3

    def run(measured: bool) -> tuple[int, float]:
        servo = HybridServo(ServoConfig(initial_survey=True, survey_turn="odometry" if measured else "command"))
        pose, rate, followed = np.array([0.0, 0.0, 0.0]), 0.0, None
        for _ in range(240):
            seen, feature, estimate = nearest_in_view(targets, pose)
            followed = followed if seen is None else seen
            out = servo.step(None, feature, estimate, TICK, measured_yaw_rate=rate)
            rate += (out.twist[2] - rate) * TICK / lag
            pose = integrate(pose, np.array([0.0, 0.0, rate]), TICK)
        rel = in_robot_frame(targets[1], pose)
        return followed, abs(math.degrees(math.atan2(rel[1], rel[0])))

    found, off = run(measured=True)
    assert found == 1 and off < 5.0
    kept, off = run(measured=False)
    assert kept == 0 and off > math.degrees(CAMERA.hfov / 2)


def test_a_remembered_target_out_of_view_is_turned_to_before_a_stale_estimate():
    """The tracker follows a target it remembers (core.tracking.TargetAssignment, docs/algorithms.md C.6),
    1.3 m behind-left and out of the camera; the estimator still holds another target, 2 m ahead (what
    default seed 3 had: the filter was re-initialised on blue by a one-tick change of the assignment).
    Handed the remembered position, the servo turns left until the camera shows it; without it, the
    estimate keeps the robot facing ahead and the remembered target stays out of view."""
    remembered_world = np.array([-0.4, 1.25, TARGET_HEIGHT])
    ahead_world = np.array([2.0, 0.1])

    def run(hand_over: bool) -> bool:
        servo = HybridServo(ServoConfig(min_dwell_ticks=1))
        pose = np.array([0.0, 0.0, 0.0])
        for _ in range(60):
            rel = in_robot_frame(remembered_world, pose)
            feature = feature_from_point(rel, CAMERA, TARGET_RADIUS)
            if feature is not None:
                return True
            estimate = np.r_[in_robot_frame(np.r_[ahead_world, TARGET_HEIGHT], pose)[:2], 0.0, 0.0]
            out = servo.step(None, None, estimate, TICK, target_position=rel[:2] if hand_over else None)
            pose = integrate(pose, out.twist, TICK)
        return False

    assert run(hand_over=True)
    assert not run(hand_over=False)


def test_mode_selection():
    servo = HybridServo(ServoConfig(min_dwell_ticks=1))
    assert servo.step(None, None, None, TICK).mode == "search"
    assert servo.step(None, None, (2.0, 3.0, 0.0, 0.0), TICK).mode == "pbvs"
    out = servo.step(None, (10.0, 20.0, 6.0), (2.0, 0.1, 0.0, 0.0), TICK)
    assert out.mode == "hybrid" and out.error_u == 10.0 and out.error_px == 10.0
    assert out.twist[2] < 0.0  # feature right of centre -> turn right
    assert (
        HybridServo(ServoConfig(strategy="pbvs", min_dwell_ticks=1)).step(None, (10.0, 20.0, 6.0), None, TICK).mode
        == "pbvs"
    )
    assert (
        HybridServo(ServoConfig(strategy="ibvs", min_dwell_ticks=1)).step(None, (10.0, 20.0, 6.0), None, TICK).mode
        == "ibvs"
    )
    with pytest.raises(ValueError):
        HybridServo(ServoConfig(strategy="visp"))


def test_translation_is_the_saturated_sum_of_the_goal_term_and_the_feed_forward():
    """docs/algorithms.md D 'hybrid': v = sat(k r_ti + v_p_hat), v_p_hat the estimate's velocity in base_link
    (the frame of the goal and of cmd_vel: no rotation), added with its own sign and before the saturation
    (the sum is what the wheels must give); translation_feedforward false: sat(k r_ti). Hand-computed."""
    estimate = (2.0, 0.0, 0.1, -0.05)  # target 2 m ahead moving at (0.1, -0.05) m/s
    ff = HybridServo(ServoConfig(min_dwell_ticks=1, position_gain=1.0, max_speed=0.5))
    assert ff.step((0.2, 0.0), None, estimate, TICK).twist[:2] == pytest.approx([0.3, -0.05])
    plain = HybridServo(ServoConfig(min_dwell_ticks=1, translation_feedforward=False))
    assert plain.step((0.2, 0.0), None, estimate, TICK).twist[:2] == pytest.approx([0.2, 0.0])
    # goal on the target's track: the goal term and v_p_hat cancel where the robot should stand still
    assert ff.step((-0.1, 0.05), None, estimate, TICK).twist[:2] == pytest.approx([0.0, 0.0], abs=1e-12)
    # far goal: (3, 4) + (0.1, -0.05) = (3.1, 3.95), |.| = 5.0212, scaled to 0.5 m/s
    far = ff.step((3.0, 4.0), None, estimate, TICK).twist[:2]
    assert far == pytest.approx(np.array([3.1, 3.95]) * 0.5 / math.hypot(3.1, 3.95))
    gain2 = HybridServo(ServoConfig(min_dwell_ticks=1, position_gain=2.0))
    assert gain2.step((0.1, 0.0), None, estimate, TICK).twist[:2] == pytest.approx([0.3, -0.05])


def test_feedforward_gate_shrinks_v_p_hat_by_the_velocity_covariance():
    """docs/algorithms.md D, the gate (feedforward_velocity_std s): v = sat(k r_ti + w v_p_hat) with
    w = s^2 / (s^2 + trace(P_v) / 2); s = 0 (default) or no covariance: w = 1, eq. 2. Hand-computed."""
    assert feedforward_weight(np.diag([0.01, 0.01]), 0.0) == 1.0
    assert feedforward_weight(None, 0.1) == 1.0
    # sigma^2 = (0.01 + 0.03) / 2 = 0.02; s^2 = 0.01 -> w = 0.01 / 0.03 = 1/3
    assert feedforward_weight(np.array([[0.01, 0.005], [0.005, 0.03]]), 0.1) == pytest.approx(1.0 / 3.0)
    assert feedforward_weight(np.zeros((2, 2)), 0.1) == 1.0  # a certain estimate passes whole
    assert feedforward_weight(np.diag([1e6, 1e6]), 0.1) < 1e-7  # an unknown one is dropped
    estimate = (2.0, 0.0, 0.24, -0.12)
    cov = np.diag([0.02, 0.02])  # sigma^2 = 0.02, s = 0.1: w = 1/3, w v_p_hat = (0.08, -0.04)
    gated = HybridServo(ServoConfig(min_dwell_ticks=1, feedforward_velocity_std=0.1))
    assert gated.step((0.2, 0.0), None, estimate, TICK, velocity_covariance=cov).twist[:2] == pytest.approx(
        [0.28, -0.04]
    )
    # without a covariance, or with the gate off, the whole v_p_hat
    assert gated.step((0.2, 0.0), None, estimate, TICK).twist[:2] == pytest.approx([0.44, -0.12])
    whole = HybridServo(ServoConfig(min_dwell_ticks=1))
    assert whole.step((0.2, 0.0), None, estimate, TICK, velocity_covariance=cov).twist[:2] == pytest.approx(
        [0.44, -0.12]
    )
    with pytest.raises(ValueError):
        ServoConfig(feedforward_velocity_std=-0.1)


def test_node_hands_the_servo_the_estimators_velocity_covariance():
    """What the gate reads in the graph: nekf_estimator's tracking/target_estimate carries P_v in the
    twist covariance (its estimate_message), hybrid_servo takes back the same 2x2 numbers the floor
    passes from the filter (bit for bit), and nothing for "no estimate"."""
    pytest.importorskip("nav_msgs")
    from swarm_tracking.ros import convert
    from swarm_tracking.ros.parse import target_estimate, target_velocity_covariance

    p_v = np.array([[0.0031, -0.0004], [-0.0004, 0.0027]])
    twist_cov = np.zeros((3, 3))
    twist_cov[:2, :2] = p_v
    stamp = convert.stamp_from_ns(50_000_000)
    msg = convert.odometry(stamp, "base_link", "target", [1.0, 0.5, 0.0], [0.1, -0.05, 0.0], np.eye(3), twist_cov)
    assert np.array_equal(target_velocity_covariance(msg), p_v)
    assert target_estimate(msg) == pytest.approx([1.0, 0.5, 0.1, -0.05])
    none = convert.odometry(stamp, "base_link", "", [0.0, 0.0, 0.0], [0.0, 0.0, 0.0])
    assert target_velocity_covariance(none) is None and target_estimate(none) is None


def test_feature_at_the_margin_is_pbvs():
    servo = HybridServo(ServoConfig(min_dwell_ticks=1))
    assert servo.step(None, (78.0, 0.0, 6.0), (2.0, -1.8, 0.0, 0.0), TICK).mode == "pbvs"


def test_status_values_of_a_tick():
    servo = HybridServo(ServoConfig(min_dwell_ticks=1, feedforward=True))
    out = servo.step(None, (10.0, 20.0, 12.0), (1.15, -0.1, 0.1, -0.2), TICK)
    assert out.vp_hat == pytest.approx([0.1, -0.2])
    # depth from the apparent size: fx R / radius = 80 * 0.15 / 12 = 1.0 m
    assert out.depth_source == "size" and out.depth == pytest.approx(1.0)
    # by hand: x = 0.125, y = 0.25, Z = 1; L_r[:, :2] = [[x/Z, 1/Z], [y/Z, 0]] = [[0.125, 1], [0.25, 0]];
    # v_p = -L_r[:, :2] (0.1, -0.2) = (0.1875, -0.025) /s, times fx = 80 px: (15, -2) px/s
    assert out.vp_image_hat == pytest.approx([15.0, -2.0])
    assert out.error_v == pytest.approx(20.0 - 80.0 * servo.desired_y)
    assert out.gain == pytest.approx(2.5)
    lost = servo.step(None, None, None, TICK)
    assert math.isnan(lost.error_u) and math.isnan(lost.error_px)


# --- switching ----------------------------------------------------------------------------------


def sweep_out_and_back(servo, noise_px, seed, dropout=0.1):
    """Feature u: 0 -> 100 px (out of the 80 px half-width) -> 0 over 12 s, with noise and dropouts."""
    rng = np.random.default_rng(seed)
    t = np.arange(0.0, 12.0, TICK)
    u_true = 100.0 * np.sin(np.pi * t / 12.0)
    modes = []
    for u in u_true:
        u_seen = u + noise_px * rng.standard_normal()
        visible = abs(u_seen) <= CAMERA.width / 2.0 and rng.random() > dropout
        feature = (u_seen, 10.0, 6.0) if visible else None
        estimate = np.array([2.0, -2.0 * u / CAMERA.fx, 0.0, 0.0])
        modes.append(servo.step(np.array([0.5, 0.0]), feature, estimate, TICK).mode)
    return modes


def count_switches(modes):
    return sum(a != b for a, b in zip(modes, modes[1:]))


@pytest.mark.parametrize("seed", range(5))
def test_no_chattering_near_the_margin(seed):
    modes = sweep_out_and_back(HybridServo(), noise_px=3.0, seed=seed)
    assert modes[0] == "hybrid" and modes[-1] == "hybrid"
    assert "pbvs" in modes
    assert count_switches(modes) == 2  # out once, back once (10 of 10 seeds measured)


def test_without_hysteresis_the_same_input_chatters():
    """The switching test can see chattering: no band, no dwell, no loss debounce."""
    naive = HybridServo(ServoConfig(margin_enter_px=8.0, margin_exit_px=8.0, min_dwell_ticks=1, lost_after_ticks=1))
    switches = [count_switches(sweep_out_and_back(naive, noise_px=3.0, seed=s)) for s in range(5)]
    assert min(switches) > 10


@pytest.mark.parametrize("seed", range(4))
def test_lost_target_switches_to_pbvs_on_the_estimate_and_back(seed):
    """Closed loop, moving target hidden for 2 s (occluded) with flickering detections around
    the occlusion: PBVS on the estimate holds the bearing, IBVS resumes, two switches only."""
    rng = np.random.default_rng(100 + seed)
    flicker = {int(k) for k in 70 + 3 * np.arange(20) + rng.integers(0, 2, 20) if not 78 <= k < 122}  # isolated misses
    hidden = lambda k: 80 <= k < 120 or k in flicker  # noqa: E731
    servo = HybridServo()
    history, _ = simulate(
        servo,
        np.zeros(3),
        [1.2, 0.2, TARGET_HEIGHT],
        ticks=220,
        with_estimate=True,
        pixel_noise=0.5,
        seed=seed,
        target_velocity=(0.03, 0.12),
        hidden=hidden,
        goal_from_target=1.0,
    )
    modes = [h[0] for h in history]
    assert modes[60] == "hybrid" and modes[-1] == "hybrid"
    assert set(modes[85:120]) == {"pbvs"}
    assert count_switches(modes[40:]) == 2 and servo.switch_count <= 3  # search -> (pbvs) -> hybrid at the start
    true_u = np.array([h[1] for h in history[80:120]])
    assert np.all(np.abs(true_u) < 10.0)  # the estimate kept the target near the centre meanwhile


@settings(max_examples=200, deadline=None)
@given(
    st.one_of(st.none(), st.tuples(st.floats(-100, 100), st.floats(-100, 100))),
    st.one_of(st.none(), st.tuples(st.floats(-80, 80), st.floats(-60, 60), st.floats(0, 50))),
    st.one_of(st.none(), st.tuples(st.floats(-10, 10), st.floats(-10, 10), st.floats(-1, 1), st.floats(-1, 1))),
    st.sampled_from(["hybrid", "ibvs", "pbvs"]),
    st.one_of(st.none(), st.floats(-1.0, 8.0)),
)
def test_output_is_saturated_and_finite(goal, feature, estimate, strategy, ir_depth):
    servo = HybridServo(ServoConfig(strategy=strategy, translation_feedforward=True))
    for _ in range(3):
        out = servo.step(goal, feature, estimate, TICK, ir_depth=ir_depth)
        assert out.mode in ("ibvs", "hybrid", "pbvs", "search")
        assert np.all(np.isfinite(out.twist)) and math.isfinite(out.depth)
        assert np.hypot(out.twist[0], out.twist[1]) <= servo.max_speed + 1e-9
        assert abs(out.twist[2]) <= servo.max_yaw_rate + 1e-9


# --- the hybrid_servo node: a real process, real messages -----------------------------------------

NODE_NS = "/robot_41"
NODE_TICK_NS = 50_000_000


@pytest.fixture(scope="module")
def servo_node(ros_env):
    """hybrid_servo in its own process (what `ros2 run` starts) and a harness node in this one. Without the
    default initial survey, whose first ticks turn at max_yaw_rate whatever the law says (its own test is
    test_the_initial_survey_finds_the_nearest_target_behind_the_camera): these tests judge the laws."""
    import threading
    import time

    rclpy = pytest.importorskip("rclpy")
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import PointStamped, TwistStamped
    from nav_msgs.msg import Odometry
    from rclpy.executors import SingleThreadedExecutor
    from rosgraph_msgs.msg import Clock
    from rosproc import executable, start, stop
    from sensor_msgs.msg import CameraInfo, PointCloud2

    from swarm_tracking.ros.qos import RELIABLE

    proc = start(
        [executable("hybrid_servo"), "--ros-args", "-r", f"__ns:={NODE_NS}", "-p", "initial_survey:=false"], env=ros_env
    )
    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node("servo_test_harness", context=context)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    received = {"cmd_vel": [], "servo/status": []}
    node.create_subscription(TwistStamped, f"{NODE_NS}/cmd_vel", received["cmd_vel"].append, RELIABLE)
    node.create_subscription(DiagnosticArray, f"{NODE_NS}/servo/status", received["servo/status"].append, RELIABLE)
    types = {
        "interaction/goal": PointStamped,
        "tracking/target": PointStamped,
        "tracking/target_estimate": Odometry,
        "camera/features": PointCloud2,
        "odom": Odometry,
        "camera/camera_info": CameraInfo,
    }
    pubs = {topic: node.create_publisher(t, f"{NODE_NS}/{topic}", RELIABLE) for topic, t in types.items()}
    clock = node.create_publisher(Clock, "/clock", RELIABLE)
    running = True

    def spin():
        while running:
            executor.spin_once(timeout_sec=0.02)

    thread = threading.Thread(target=spin, daemon=True)
    thread.start()

    def wait(predicate, timeout=30.0):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if predicate():
                return True
            time.sleep(0.02)
        return False

    connected = wait(
        lambda: (
            all(p.get_subscription_count() > 0 for p in pubs.values())
            and node.count_publishers(f"{NODE_NS}/cmd_vel") > 0
            and node.count_publishers(f"{NODE_NS}/servo/status") > 0
        )
    )
    assert connected, "hybrid_servo did not connect"
    harness = dict(proc=proc, pubs=pubs, clock=clock, received=received, wait=wait, Clock=Clock, logs={})
    yield harness
    running = False
    thread.join(timeout=5)
    node.destroy_node()
    rclpy.shutdown(context=context)
    if proc.poll() is None:
        harness["logs"]["stderr"] = stop(proc)[1]


def _node_messages(tick, feature_u=20.0, target_xy=(1.6, -0.2), ir=True, velocity=(0.1, -0.05), radius=8.0):
    from swarm_tracking.ros import convert

    stamp = convert.stamp_from_ns(tick * NODE_TICK_NS)
    features = np.zeros(1, convert.FEATURE_DTYPE)
    size_xy = np.array(target_xy) if not ir else np.array(target_xy) * 1.04  # IR range 4 % off the size range
    features["u"], features["v"], features["radius"], features["class_id"] = feature_u, 12.0, radius, 0
    features["x"], features["y"] = size_xy
    return {
        "interaction/goal": convert.point_stamped([0.3, 0.0], stamp, "base_link"),
        "tracking/target": convert.point_stamped(list(target_xy), stamp, "base_link", tag=0.0),
        "tracking/target_estimate": convert.odometry(
            stamp, "base_link", f"{NODE_NS}/target", [*target_xy, 0.0], [*velocity, 0.0]
        ),
        "camera/features": convert.features_cloud(features, stamp, "camera_optical_frame"),
        "odom": convert.odometry(stamp, "odom", "base_link", [0, 0, 0], [0, 0, 0]),
        "camera/camera_info": convert.camera_info(PinholeCamera(), stamp, "camera_optical_frame"),
    }


def _send_tick(h, tick, messages):
    from swarm_tracking.ros import convert

    h["clock"].publish(h["Clock"](clock=convert.stamp_from_ns(tick * NODE_TICK_NS)))
    for topic, msg in messages.items():
        h["pubs"][topic].publish(msg)
    ok = h["wait"](
        lambda: any(convert.ns_from_stamp(m.header.stamp) == tick * NODE_TICK_NS for m in h["received"]["servo/status"])
    )
    assert ok, f"no servo/status for tick {tick}"
    (status,) = [
        m for m in h["received"]["servo/status"] if convert.ns_from_stamp(m.header.stamp) == tick * NODE_TICK_NS
    ]
    assert len(status.status) == 1 and status.status[0].name == "hybrid_servo"
    return {kv.key: kv.value for kv in status.status[0].values}


def test_node_answers_every_tick_with_one_command_and_one_status(servo_node):
    h = servo_node
    first = _send_tick(h, 1, _node_messages(1))
    assert first["mode"] == "hybrid" and first["strategy"] == "hybrid"
    assert float(first["feature_u_err_px"]) == pytest.approx(20.0)
    assert float(first["feature_error_px"]) == pytest.approx(20.0)
    assert float(first["vp_hat_x"]) == pytest.approx(0.1) and float(first["vp_hat_y"]) == pytest.approx(-0.05)
    assert first["depth_source"] == "ir" and float(first["depth_m"]) == pytest.approx(1.6 - 0.15, abs=1e-3)
    assert first["feedforward"] == "true" and math.isfinite(float(first["vp_img_u_hat"]))
    assert float(first["cmd_wz"]) < 0.0 and float(first["cmd_vx"]) > 0.1  # turn right to the feature, go to the goal
    sized = _send_tick(h, 2, _node_messages(2, ir=False))
    assert sized["depth_source"] == "size"  # no IR return at the bearing: the apparent size
    for tick in range(3, 7):
        _send_tick(h, tick, _node_messages(tick))
    assert h["wait"](lambda: len(h["received"]["cmd_vel"]) >= 6)
    stamps = [m.header.stamp.sec * 10**9 + m.header.stamp.nanosec for m in h["received"]["servo/status"]]
    assert sorted(stamps) == [t * NODE_TICK_NS for t in range(1, 7)]  # one status per tick
    assert len(h["received"]["cmd_vel"]) == 6  # one command per tick
    cmd = h["received"]["cmd_vel"][-1].twist
    assert cmd.angular.z < 0.0 and cmd.linear.x > 0.1


def test_node_drops_bad_input_counts_it_and_still_answers_the_tick(servo_node):
    h = servo_node
    bad = _node_messages(10)
    bad["tracking/target_estimate"].twist.twist.linear.x = math.nan  # NaN: dropped, the tick has no estimate
    status = _send_tick(h, 10, bad)
    assert status["vp_hat_x"] == "0" and status["mode"] == "hybrid"
    truncated = _node_messages(11)
    truncated["camera/features"].data = bytes(truncated["camera/features"].data[:10])  # truncated cloud
    status = _send_tick(h, 11, truncated)
    assert status["mode"] == "hybrid" and status["feature_u_err_px"] == "nan"  # the held feature carries the tick
    nan_feature = _node_messages(12, feature_u=math.nan)
    status = _send_tick(h, 12, nan_feature)
    assert status["feature_u_err_px"] == "nan"
    status = _send_tick(h, 13, _node_messages(13))
    assert float(status["feature_u_err_px"]) == pytest.approx(20.0)
    assert h["proc"].poll() is None, "hybrid_servo died"
    from rosproc import stop

    _, err = stop(h["proc"])
    assert "Traceback" not in err, err[-2000:]
    assert err.count("kind 'not_finite'") == 1 and err.count("kind 'malformed'") == 1


# --- the report's servo figures (Fig. 15, image feature error) from a real mcap bag ----------------


def write_servo_bag(path, with_status=True):
    """A rosbag2 directory (rosbags' MCAP writer, independent of ours): robot 0 still at the origin
    facing +x; target 0 at (2.15, -0.2) moving +y at 0.1 m/s (camera depth 2 m: u = -40 y px,
    v_p = (-4, 0) px/s exactly); target 1 far behind the robot. servo/status: search for 10
    ticks, then hybrid with the true feature and a v_p estimate 0.5 px/s off in u."""
    from rosbags.rosbag2 import StoragePlugin, Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_JAZZY)
    T = ts.types
    Time, Header = T["builtin_interfaces/msg/Time"], T["std_msgs/msg/Header"]
    KV, DS = T["diagnostic_msgs/msg/KeyValue"], T["diagnostic_msgs/msg/DiagnosticStatus"]

    def header(ns):
        return Header(stamp=Time(sec=int(ns // 10**9), nanosec=int(ns % 10**9)), frame_id="world")

    def poses(rows):
        Point, Quat, Pose = T["geometry_msgs/msg/Point"], T["geometry_msgs/msg/Quaternion"], T["geometry_msgs/msg/Pose"]
        return [
            Pose(position=Point(x=float(x), y=float(y), z=0.0), orientation=Quat(x=0.0, y=0.0, z=0.0, w=1.0))
            for x, y in rows
        ]

    ticks, v_d = 100, 80.0 * 0.15 / 2.0
    with Writer(path, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        robots = w.add_connection("/world/robots", "geometry_msgs/msg/PoseArray", typestore=ts)
        targets = w.add_connection("/world/targets", "geometry_msgs/msg/PoseArray", typestore=ts)
        status = (
            w.add_connection("/robot_0/servo/status", "diagnostic_msgs/msg/DiagnosticArray", typestore=ts)
            if with_status
            else None
        )
        for k in range(ticks):
            ns = k * 50_000_000
            y = -0.2 + 0.1 * k * TICK
            w.write(
                robots,
                ns,
                ts.serialize_cdr(
                    T["geometry_msgs/msg/PoseArray"](header=header(ns), poses=poses([(0.0, 0.0)])),
                    "geometry_msgs/msg/PoseArray",
                ),
            )
            w.write(
                targets,
                ns,
                ts.serialize_cdr(
                    T["geometry_msgs/msg/PoseArray"](header=header(ns), poses=poses([(2.15, y), (-3.0, 1.0)])),
                    "geometry_msgs/msg/PoseArray",
                ),
            )
            if status is None:
                continue
            u = -40.0 * y
            values = dict(
                mode="search",
                feature_u_err_px="nan",
                feature_v_err_px="nan",
                feature_error_px="nan",
                vp_img_u_hat="nan",
                vp_img_v_hat="nan",
                vp_hat_x="0",
                vp_hat_y="0",
                switches="0",
                desired_v_px=f"{v_d}",
            )
            if k >= 10:
                values.update(
                    mode="hybrid",
                    feature_u_err_px=f"{u:.6g}",
                    feature_v_err_px="0",
                    feature_error_px=f"{abs(u):.6g}",
                    vp_img_u_hat="-3.5",
                    vp_img_v_hat="0",
                    vp_hat_x="0",
                    vp_hat_y="0.1",
                    switches="1",
                )
            msg = T["diagnostic_msgs/msg/DiagnosticArray"](
                header=header(ns),
                status=[
                    DS(
                        level=0,
                        name="hybrid_servo",
                        message=values["mode"],
                        hardware_id="robot_0",
                        values=[KV(key=key, value=value) for key, value in values.items()],
                    )
                ],
            )
            w.write(status, ns + 1_000_000, ts.serialize_cdr(msg, "diagnostic_msgs/msg/DiagnosticArray"))
    return {"u": [-40.0 * (-0.2 + 0.1 * k * TICK) for k in range(10, ticks)]}


def test_report_draws_fig_15_and_the_feature_error_from_servo_status(tmp_path):
    from swarm_tracking.report.cli import make_report

    bag = tmp_path / "run"
    truth = write_servo_bag(bag)
    report = make_report(bag, tmp_path / "out")
    assert {"fig15_feature_velocity.png", "servo_feature_error.png"} <= set(report["plots"])
    for name in ("fig15_feature_velocity.png", "servo_feature_error.png"):
        assert (tmp_path / "out" / name).stat().st_size > 10_000
    servo = report["servo"]
    velocity = servo["feature_velocity"]["robots"]["robot_0"]
    assert velocity["rmse_u_px_s"] == pytest.approx(0.5, abs=1e-3)  # estimate -3.5 against the true -4 px/s
    assert velocity["rmse_v_px_s"] == pytest.approx(0.0, abs=1e-3)
    assert velocity["samples"] == 100 - 10 - 1  # the last tick has no central difference
    error = servo["image_feature_error"]["robots"]["robot_0"]
    assert error["samples"] == 90 and error["mean"] == pytest.approx(np.mean(np.abs(truth["u"])), rel=1e-4)
    assert error["mode_fraction"] == {"hybrid": 0.9, "search": 0.1} and error["switches"] == 1
    assert error["true"]["samples"] == 89 and error["true"]["mean"] == pytest.approx(
        np.mean(np.abs(truth["u"][:-1])), rel=1e-4
    )
    saved = json.loads((tmp_path / "out" / "report.json").read_text())
    assert saved["servo"]["image_feature_error"]["robots"]["robot_0"]["samples"] == 90


def test_report_without_servo_status_says_so(tmp_path):
    from swarm_tracking.report.load import load_run
    from swarm_tracking.report.servo_figures import plot

    bag = tmp_path / "run"
    write_servo_bag(bag, with_status=False)
    report = {"skipped": []}
    assert plot(load_run(bag), None, report, tmp_path / "out") == []
    assert any("servo/status" in s for s in report["skipped"])


def test_bench_chain_feed_forward_cuts_the_steady_lag_tenfold():
    """bench/bench_servo.py's closed loop (rendered camera, detection, IR, EKF estimate, servo,
    wheel PID, Table 1 dynamics), IBVS on the constant-velocity target, short runs: the issue's
    figure (lag without feed-forward / with >= 10) and the target kept at the desired range."""
    import importlib.util
    from pathlib import Path

    spec = importlib.util.spec_from_file_location("bench_servo", Path(__file__).parents[1] / "bench" / "bench_servo.py")
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)
    results = {
        ff: bench.metrics(bench.run("line", "ibvs", ff, duration=15.0), desired_range=1.0, steady=5.0)
        for ff in (False, True)
    }
    assert results[False]["lag_px"] > 10 * results[True]["lag_px"], results
    assert results[True]["lag_px"] < 0.1 and abs(results[True]["range_err_m"]) < 0.01
    assert results[True]["main_mode"] == "ibvs" and results[True]["seen"] == 1.0

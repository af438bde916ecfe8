"""Hybrid visual servo (ALGORITHMS D): interaction matrix, IBVS convergence, mode switching."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from swarm_tracking.core.servo import (
    CameraMount,
    HybridServo,
    feature_from_point,
    point_interaction_matrix,
    project_point,
    robot_interaction_matrix,
)

CAMERA = CameraMount()  # config/default.yaml: 160x120, 90 deg, 0.15 m ahead, 0.30 m up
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


@settings(max_examples=200, deadline=None)
@given(points, twists)
def test_robot_interaction_matrix_is_the_jacobian_of_the_projection(point, twist):
    point, twist = np.array(point), np.array(twist)
    x, y, depth = project_point(point, CAMERA)
    h = 1e-6

    def moved(sign):
        pose = integrate(np.zeros(3), sign * twist, h, substeps=1)
        return np.array(project_point(in_robot_frame(point, pose), CAMERA)[:2])

    numeric = (moved(1.0) - moved(-1.0)) / (2 * h)
    analytic = robot_interaction_matrix(x, y, depth, CAMERA.mount_x) @ twist
    np.testing.assert_allclose(analytic, numeric, rtol=1e-4, atol=1e-5)


@settings(max_examples=100, deadline=None)
@given(
    st.tuples(st.floats(-2, 2), st.floats(-2, 2), st.floats(0.3, 6)),
    st.tuples(*[st.floats(-1, 1)] * 6),
)
def test_point_interaction_matrix_is_the_jacobian_for_a_free_camera(point_camera, camera_twist):
    """The 6-dof rows of ALGORITHMS D: a static point seen by a camera moving with (v, w)."""
    p, (v, w) = np.array(point_camera), (np.array(camera_twist[:3]), np.array(camera_twist[3:]))
    h = 1e-6

    def seen(sign):
        q = p - sign * h * (v + np.cross(w, p))  # first order is enough for a central difference
        return q[:2] / q[2]

    numeric = (seen(1.0) - seen(-1.0)) / (2 * h)
    analytic = point_interaction_matrix(p[0] / p[2], p[1] / p[2], p[2]) @ np.r_[v, w]
    np.testing.assert_allclose(analytic, numeric, rtol=1e-4, atol=1e-5)


def test_projection_conventions():
    # Straight ahead, below the camera: centred horizontally, below the image centre.
    x, y, depth = project_point(np.array([2.15, 0.0, TARGET_HEIGHT]), CAMERA)
    assert x == 0.0 and y > 0.0 and math.isclose(depth, 2.0)
    # To the left of the robot (+y): left of the image centre (x < 0).
    assert project_point(np.array([2.0, 0.5, TARGET_HEIGHT]), CAMERA)[0] < 0.0
    assert feature_from_point(np.array([-1.0, 0.0, 0.1]), CAMERA, TARGET_RADIUS) is None
    assert math.isclose(CAMERA.fx, 80.0)


def test_conventions_agree_with_the_renderer():
    """Same pixels as core.camera_render.PinholeCamera, which the servo also accepts."""
    camera_render = pytest.importorskip("swarm_tracking.core.camera_render")
    pinhole = camera_render.PinholeCamera()
    points = np.array([[2.0, 0.3, 0.15], [1.0, -0.4, 0.0], [4.0, 1.0, 0.25]])
    u, v, depth = pinhole.project(points)
    for point, ui, vi, zi in zip(points, u, v, depth):
        x, y, z = project_point(point, CAMERA)
        np.testing.assert_allclose([CAMERA.fx * x, CAMERA.fx * y, z], [ui - pinhole.cx, vi - pinhole.cy, zi])
    twist, mode, _ = HybridServo(camera=pinhole).step(None, (5.0, 10.0, 6.0), None, TICK)
    assert mode == "hybrid" and twist[2] < 0.0


# --- closed loop on the projection -----------------------------------------------------------


def simulate(
    servo, pose, target, goal_world=None, ticks=100, pixel_noise=0.0, dropout=0.0, with_estimate=False, seed=0
):
    """Kinematic robot (twist applied exactly) looking at a static target; returns the history."""
    rng = np.random.default_rng(seed)
    history = []
    for _ in range(ticks):
        rel = in_robot_frame(target, pose)
        feature = feature_from_point(rel, CAMERA, TARGET_RADIUS)
        if feature is not None and pixel_noise > 0:
            noise = pixel_noise * rng.standard_normal(2)
            feature = (feature[0] + noise[0], feature[1] + noise[1], feature[2])
        if rng.random() < dropout:
            feature = None
        estimate = np.r_[rel[:2], 0.0, 0.0] if with_estimate else None
        goal = None if goal_world is None else in_robot_frame(goal_world, pose)[:2]
        twist, mode, error = servo.step(goal, feature, estimate, TICK)
        true_feature = feature_from_point(rel, CAMERA, TARGET_RADIUS)
        history.append((mode, math.nan if true_feature is None else true_feature[0], twist))
        pose = integrate(pose, twist, TICK)
    return history, pose


@settings(max_examples=40, deadline=None)
@given(
    st.floats(-0.6, 0.6),  # heading offset: the target starts inside the 90 deg view
    st.floats(1.0, 4.0),
    st.floats(-1.0, 0.3),  # the goal keeps the robot >= 0.7 m from the target
    st.floats(-1.0, 1.0),
)
def test_ibvs_centres_a_static_target_from_random_headings(offset, distance, goal_dx, goal_dy):
    target = np.array([distance, 0.0, TARGET_HEIGHT])
    pose = np.array([0.0, 0.0, offset])
    goal = np.array([goal_dx, goal_dy])  # the robot translates meanwhile (known motion)
    history, _ = simulate(HybridServo(), pose, target, goal_world=goal, ticks=100)
    errors = np.array([h[1] for h in history])
    assert history[-1][0] == "hybrid"
    assert np.all(np.abs(errors[-20:]) < 1.0)  # below 1 px over the last second


@settings(max_examples=30, deadline=None)
@given(st.floats(-math.pi, math.pi), st.floats(1.0, 4.0))
def test_pbvs_then_ibvs_from_any_heading_with_an_estimate(heading, distance):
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


def test_mode_selection():
    servo = HybridServo(min_dwell_ticks=1)
    assert servo.step(None, None, None, TICK)[1] == "search"
    assert servo.step(None, None, (2.0, 3.0, 0.0, 0.0), TICK)[1] == "pbvs"
    twist, mode, error = servo.step(None, (10.0, 20.0, 6.0), (2.0, 0.1, 0.0, 0.0), TICK)
    assert mode == "hybrid" and error == 10.0
    assert twist[2] < 0.0  # feature right of centre -> turn right


def test_feature_at_the_margin_is_pbvs():
    servo = HybridServo(min_dwell_ticks=1)
    _, mode, _ = servo.step(None, (78.0, 0.0, 6.0), (2.0, -1.8, 0.0, 0.0), TICK)
    assert mode == "pbvs"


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
        modes.append(servo.step(np.array([0.5, 0.0]), feature, estimate, TICK)[1])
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
    naive = HybridServo(margin_enter_px=8.0, margin_exit_px=8.0, min_dwell_ticks=1, lost_after_ticks=1)
    switches = [count_switches(sweep_out_and_back(naive, noise_px=3.0, seed=s)) for s in range(5)]
    assert min(switches) > 10


@settings(max_examples=200, deadline=None)
@given(
    st.one_of(st.none(), st.tuples(st.floats(-100, 100), st.floats(-100, 100))),
    st.one_of(st.none(), st.tuples(st.floats(-80, 80), st.floats(-60, 60), st.floats(0, 50))),
    st.one_of(st.none(), st.tuples(st.floats(-10, 10), st.floats(-10, 10), st.floats(-1, 1), st.floats(-1, 1))),
)
def test_output_is_saturated_and_finite(goal, feature, estimate):
    servo = HybridServo()
    for _ in range(3):
        twist, mode, _ = servo.step(goal, feature, estimate, TICK)
        assert mode in ("hybrid", "pbvs", "search")
        assert np.all(np.isfinite(twist))
        assert np.hypot(twist[0], twist[1]) <= servo.max_speed + 1e-9
        assert abs(twist[2]) <= servo.max_yaw_rate + 1e-9

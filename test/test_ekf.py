"""Plain EKF of pose + tracked target (docs/algorithms.md E without the NN)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from swarm_tracking.core import omni
from swarm_tracking.core.ekf import EkfNoise, TargetTrackingEkf, range_bearing
from swarm_tracking.core.geometry import wrap_angle

GEOMETRY = omni.OmniGeometry()
TICK = 0.05
ENCODER_STD = 0.02  # config encoders.speed_noise_std
RANGE_STD, BEARING_STD = 0.05, 0.02


def rotation(angle):
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s], [s, c]])


def advance(pose, twist, dt, substeps=10):
    pose = np.array(pose, dtype=float)
    for _ in range(substeps):
        pose[:2] += rotation(pose[2]) @ twist[:2] * (dt / substeps)
        pose[2] += twist[2] * dt / substeps
    return pose


def measure(pose, target_xy, rng):
    rel = rotation(pose[2]).T @ (np.asarray(target_xy) - pose[:2])
    rho, bearing = range_bearing(rel)
    return rho + RANGE_STD * rng.standard_normal(), wrap_angle(bearing + BEARING_STD * rng.standard_normal())


def run(twist_of_time, target_of_time, seconds, seed=0, start_pose=(0.0, 0.0, 0.0), ekf=None):
    """Truth and filter side by side: a list of (true pose, pose, true target, target, P) per tick."""
    rng = np.random.default_rng(seed)
    ekf = ekf or TargetTrackingEkf(initial_pose=start_pose)
    pose = np.array(start_pose, dtype=float)
    log = []
    for k in range(int(round(seconds / TICK))):
        t = k * TICK
        target, target_velocity = target_of_time(t)
        ekf.update_target(*measure(pose, target, rng))
        log.append((pose.copy(), ekf.pose, np.r_[target, target_velocity], ekf.target_odom, ekf.P))
        twist = np.asarray(twist_of_time(t))
        wheels = omni.wheel_speeds_from_twist(twist, GEOMETRY)
        ekf.predict(wheels + ENCODER_STD * rng.standard_normal(3), TICK)
        pose = advance(pose, twist, TICK)
    return log


def constant_velocity(start, velocity):
    start, velocity = np.asarray(start, float), np.asarray(velocity, float)
    return lambda t: (start + velocity * t, velocity)


def assert_symmetric_pd(P):
    np.testing.assert_allclose(P, P.T, atol=1e-12)
    assert np.linalg.eigvalsh(P).min() > 0.0


@pytest.mark.parametrize("seed", range(3))
def test_stationary_robot_constant_velocity_target_converges(seed):
    log = run(lambda t: (0.0, 0.0, 0.0), constant_velocity((3.0, 1.0), (0.1, -0.05)), seconds=30.0, seed=seed)
    late = log[-200:]  # last 10 s
    velocity_error = np.array([e[3][2:] - e[2][2:] for e in late])
    position_error = np.array([e[3][:2] - e[2][:2] for e in late])
    assert np.sqrt(np.mean(np.sum(velocity_error**2, axis=1))) < 0.02  # m/s
    assert np.sqrt(np.mean(np.sum(position_error**2, axis=1))) < 0.05  # m
    assert_symmetric_pd(log[-1][4])


def test_pose_follows_encoders_with_noisy_wheel_speeds():
    def twist(t):
        return (0.3, 0.1, 0.4) if t < 10.0 else (0.2, -0.2, -0.6)

    log = run(twist, constant_velocity((2.0, 2.0), (0.0, 0.0)), seconds=20.0, seed=1)
    for truth, estimate, *_, P in log[::20]:
        error = np.r_[estimate[:2] - truth[:2], wrap_angle(estimate[2] - truth[2])]
        assert np.abs(error[:2]).max() < 0.05 and abs(error[2]) < 0.03
        # The filter knows how uncertain it is: error within 4 sigma (with target updates it
        # can only be more certain, never less than what it reports).
        assert np.all(np.abs(error) <= 4.0 * np.sqrt(np.diag(P)[:3]) + 1e-3)
        assert_symmetric_pd(P)


def test_dead_reckoning_matches_forward_kinematics_without_noise():
    ekf = TargetTrackingEkf()
    pose = np.zeros(3)
    twist = np.array([0.4, -0.2, 0.7])
    for _ in range(100):
        ekf.predict(omni.wheel_speeds_from_twist(twist, GEOMETRY), TICK)
        pose = advance(pose, twist, TICK, substeps=50)
    np.testing.assert_allclose(ekf.pose[:2], pose[:2], atol=2e-3)
    assert abs(wrap_angle(ekf.pose[2] - pose[2])) < 1e-9


def test_angle_wrap_at_pi():
    """Target behind the robot (bearing ~ +-pi) while the heading itself crosses +-pi."""
    target = constant_velocity((-3.0, 0.2), (0.05, 0.0))
    log = run(lambda t: (0.0, 0.0, 0.3), target, seconds=12.0, start_pose=(0.0, 0.0, 2.9))
    headings = np.array([e[1][2] for e in log])
    assert np.all((headings >= -math.pi) & (headings < math.pi))
    assert headings.max() > 3.0 and headings.min() < -3.0  # it did cross
    errors = np.array([np.linalg.norm(e[3][:2] - e[2][:2]) for e in log[20:]])
    assert errors.max() < 0.25  # no jump when bearing or heading wraps
    assert np.abs([wrap_angle(e[1][2] - e[0][2]) for e in log]).max() < 0.05


def test_estimate_in_robot_frame():
    filt = TargetTrackingEkf(initial_pose=(1.0, -0.5, 0.8))
    target = constant_velocity((3.0, 2.0), (0.1, 0.05))
    log = run(lambda t: (0.2, 0.0, 0.2), target, seconds=15.0, start_pose=(1.0, -0.5, 0.8), ekf=filt)
    truth_pose, _, truth_target, *_ = log[-1]
    value, covariance = filt.target_in_robot_frame()
    # The filter has predicted one more tick than the log's truth: compare with that tick.
    pose = advance(truth_pose, np.array([0.2, 0.0, 0.2]), TICK)
    target = truth_target[:2] + truth_target[2:] * TICK
    r_t = rotation(pose[2]).T
    np.testing.assert_allclose(value[:2], r_t @ (target - pose[:2]), atol=0.08)
    np.testing.assert_allclose(value[2:], r_t @ truth_target[2:], atol=0.04)
    assert_symmetric_pd(covariance)


def test_reinitialisation_on_new_target_id_and_after_long_loss():
    rng = np.random.default_rng(3)
    ekf = TargetTrackingEkf()
    for _ in range(100):
        ekf.update_target(*measure(np.zeros(3), (2.0, 0.0), rng), target_id="red")
        ekf.predict(np.zeros(3), TICK)
    assert np.linalg.norm(ekf.target_odom[:2] - (2.0, 0.0)) < 0.05
    ekf.update_target(*range_bearing((0.0, 3.0)), target_id="blue")
    # Re-initialised exactly at the measurement (relative to the pose the filter holds).
    np.testing.assert_allclose(ekf.target_in_robot_frame()[0], [0.0, 3.0, 0.0, 0.0], atol=1e-9)
    assert ekf.target_id == "blue"
    for _ in range(int(4.0 / TICK)):  # lost for 4 s > reinit_after
        ekf.predict(np.zeros(3), TICK)
    ekf.update_target(*range_bearing((-1.0, 0.0)))
    np.testing.assert_allclose(ekf.target_in_robot_frame()[0], [-1.0, 0.0, 0.0, 0.0], atol=1e-9)


def test_gate_rejects_outliers_then_reinitialises_on_a_persistent_jump():
    rng = np.random.default_rng(4)
    ekf = TargetTrackingEkf(noise=EkfNoise(), gate_misses_to_reinit=5)
    for _ in range(100):
        ekf.update_target(*measure(np.zeros(3), (2.0, 1.0), rng))
        ekf.predict(np.zeros(3), TICK)
    before = ekf.target_odom
    assert not ekf.update_target(*range_bearing((-2.0, -2.0)))  # single outlier: ignored
    np.testing.assert_allclose(ekf.target_odom, before)
    accepted = [ekf.update_target(*range_bearing((-2.0, -2.0))) for _ in range(4)]
    assert accepted == [False, False, False, True]
    np.testing.assert_allclose(ekf.target_in_robot_frame()[0][:2], [-2.0, -2.0], atol=1e-9)


states = st.tuples(
    st.floats(-5, 5),
    st.floats(-5, 5),
    st.floats(-math.pi, math.pi),
    st.floats(-5, 5),
    st.floats(-5, 5),
    st.floats(-1, 1),
    st.floats(-1, 1),
).map(np.array)
wheels = st.tuples(*[st.floats(-20, 20)] * 3).map(np.array)


@settings(max_examples=100, deadline=None)
@given(states, wheels)
def test_jacobians_match_finite_differences(x, u):
    ekf = TargetTrackingEkf()
    if np.hypot(x[3], x[4]) < 0.2:  # the target relative to the robot: away from the singularity
        x[3] += 1.0
    h = 1e-6
    _, F, G = ekf.motion_model(x, u, TICK)
    H = ekf.measurement_jacobian(x)
    for i in range(7):
        step = np.zeros(7)
        step[i] = h
        up, down = ekf.motion_model(x + step, u, TICK)[0], ekf.motion_model(x - step, u, TICK)[0]
        diff = up - down
        diff[2] = wrap_angle(diff[2])
        np.testing.assert_allclose(F[:, i], diff / (2 * h), atol=1e-5)
        dz = ekf.measurement_model(x + step) - ekf.measurement_model(x - step)
        dz[1] = wrap_angle(dz[1])
        np.testing.assert_allclose(H[:, i], dz / (2 * h), atol=1e-4)
    for j in range(3):
        step = np.zeros(3)
        step[j] = h
        diff = ekf.motion_model(x, u + step, TICK)[0] - ekf.motion_model(x, u - step, TICK)[0]
        diff[2] = wrap_angle(diff[2])
        np.testing.assert_allclose(G[:, j], diff / (2 * h), atol=1e-5)


@settings(max_examples=60, deadline=None)
@given(
    st.lists(
        st.tuples(wheels, st.floats(0.3, 8.0), st.floats(-4, 4), st.booleans(), st.floats(0.01, 0.2)),
        min_size=1,
        max_size=40,
    )
)
def test_covariance_stays_symmetric_positive_definite(sequence):
    ekf = TargetTrackingEkf()
    for wheel_speeds, rho, bearing, observe, dt in sequence:
        ekf.predict(wheel_speeds, dt)
        if observe:
            ekf.update_target(rho, bearing)
        assert np.all(np.isfinite(ekf.x))
        assert -math.pi <= ekf.pose[2] < math.pi
        assert_symmetric_pd(ekf.P)


def test_prediction_correction_hook_is_applied():
    """The NEKF's place in eq. 3: whatever the hook returns is added to f_true."""

    class Shifted(TargetTrackingEkf):
        def prediction_correction(self, x, wheel_speeds, dt):
            delta = np.zeros(len(x))
            delta[0] = 0.01
            return delta, np.zeros((len(x), len(x)))

    plain, shifted = TargetTrackingEkf(), Shifted()
    plain.predict(np.zeros(3), TICK)
    shifted.predict(np.zeros(3), TICK)
    assert math.isclose(shifted.pose[0] - plain.pose[0], 0.01)

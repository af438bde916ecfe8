"""Wheel PID and inverse kinematics (docs/algorithms.md F) on a Table 1 plant at the scenario's rates.

The plant below does what the world does (swarm_tracking/core/world.py): torques clipped and
held over a 50 ms tick, 10 semi-implicit Euler substeps, body wrench from omni.py, m dv/dt =
R(theta) F in the world frame, I dw/dt = M_z, wheel speeds by rigid rolling, body twist scaled so
no wheel exceeds the speed limit.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from swarm_tracking.core import omni
from swarm_tracking.core.base_control import WheelPid, wheel_inertia_matrix, wheel_setpoints

GEOMETRY = omni.OmniGeometry()
TICK = 0.05
MAX_TORQUE = 0.5
MAX_WHEEL_SPEED = 20.0


class OmniPlant:
    """One Table 1 robot: torque in, wheel speeds out (world.py dynamics, no contacts)."""

    def __init__(self, mass=11.0, inertia=0.0176, friction=0.002, slip=0.0, substeps=10):
        self.mass, self.inertia, self.friction, self.slip, self.substeps = mass, inertia, friction, slip, substeps
        self.velocity = np.zeros(2)  # world frame
        self.yaw_rate = 0.0
        self.heading = 0.0
        self.position = np.zeros(2)

    def _rotation(self):
        c, s = np.cos(self.heading), np.sin(self.heading)
        return np.array([[c, -s], [s, c]])

    def body_twist(self):
        return np.r_[self._rotation().T @ self.velocity, self.yaw_rate]

    def wheel_speeds(self):
        return omni.wheel_speeds_from_twist(self.body_twist(), GEOMETRY)

    def tick(self, torque, dt=TICK):
        commanded = np.clip(torque, -MAX_TORQUE, MAX_TORQUE) * (1.0 - self.slip)
        h = dt / self.substeps
        for _ in range(self.substeps):
            wrench = omni.body_wrench_from_torques(commanded - self.friction * self.wheel_speeds(), GEOMETRY)
            self.velocity = self.velocity + h * self._rotation() @ wrench[:2] / self.mass
            self.yaw_rate = self.yaw_rate + h * wrench[2] / self.inertia
            twist = self.body_twist()
            busiest = np.abs(omni.wheel_speeds_from_twist(twist, GEOMETRY)).max()
            if busiest > MAX_WHEEL_SPEED:
                twist = twist * MAX_WHEEL_SPEED / busiest
                self.velocity, self.yaw_rate = self._rotation() @ twist[:2], twist[2]
            self.position = self.position + h * self.velocity
            self.heading += h * self.yaw_rate
        return self.wheel_speeds()

    def stop(self):
        self.velocity = np.zeros(2)
        self.yaw_rate = 0.0


def run_closed_loop(pid, plant, setpoint, ticks, noise_std=0.02, seed=0, stall=None):
    """Wheel speeds (ticks, 3) and torques (ticks, 3); ``stall`` = (first, last) blocked ticks."""
    rng = np.random.default_rng(seed)
    speeds, torques = [], []
    measured = plant.wheel_speeds()
    for k in range(ticks):
        sp = setpoint(k) if callable(setpoint) else setpoint
        torque = pid.step(sp, measured + noise_std * rng.standard_normal(3), TICK)
        measured = plant.tick(torque)
        if stall is not None and stall[0] <= k < stall[1]:
            plant.stop()  # against a wall: the contact removes the motion
            measured = plant.wheel_speeds()
        speeds.append(measured)
        torques.append(torque)
    return np.array(speeds), np.array(torques)


def settling_time(speeds, setpoint, band):
    """Seconds until every wheel stays within ``band`` of the setpoint for the rest of the run."""
    outside = np.where(np.abs(speeds - setpoint).max(axis=1) > band)[0]
    return 0.0 if len(outside) == 0 else (outside[-1] + 1) * TICK


def overshoot(speeds, setpoint):
    """Largest excursion past the setpoint along its direction, as a fraction of its size."""
    size = np.linalg.norm(setpoint)
    return float((speeds @ (setpoint / size)).max() - size) / size


STEPS = [
    np.array([10.0, 0.0, 0.0]),  # one wheel: both modes at once
    np.array([10.0, 10.0, 10.0]),  # pure rotation (the light mode)
    np.array([15.0, -7.5, -7.5]),  # pure translation (the heavy mode)
    np.array([5.0, -3.0, 8.0]),
    np.array([-12.0, 4.0, 0.0]),
]


@pytest.mark.parametrize("setpoint", STEPS, ids=lambda s: np.array2string(s, precision=1))
def test_step_response_settles_on_the_nominal_plant(setpoint):
    speeds, torques = run_closed_loop(WheelPid(), OmniPlant(), setpoint, ticks=60)
    band = 0.02 * np.abs(setpoint).max()
    assert settling_time(speeds, setpoint, band) <= 0.5
    assert overshoot(speeds, setpoint) < 0.03
    assert np.ptp(speeds[-20:], axis=0).max() < 0.15  # no sustained oscillation
    assert np.abs(torques).max() <= MAX_TORQUE


@pytest.mark.parametrize(
    "plant_kwargs",
    [dict(mass=14.3, inertia=0.0229, slip=0.1), dict(mass=8.8, inertia=0.0141)],
    ids=["30%-heavier+10%-slip", "20%-lighter"],
)
@pytest.mark.parametrize("setpoint", STEPS, ids=lambda s: np.array2string(s, precision=1))
def test_step_response_settles_under_model_mismatch(setpoint, plant_kwargs):
    speeds, torques = run_closed_loop(WheelPid(), OmniPlant(**plant_kwargs), setpoint, ticks=100)
    band = 0.05 * np.abs(setpoint).max()
    assert settling_time(speeds, setpoint, band) <= 2.0
    assert overshoot(speeds, setpoint) < 0.25  # the light rotation mode overshoots by 24 %
    assert np.ptp(speeds[-20:], axis=0).max() < 0.3
    assert np.abs(torques).max() <= MAX_TORQUE


def test_moving_while_turning_holds_the_twist():
    """The centripetal feed-forward: body-frame velocity must not sag while the robot turns."""
    setpoint = wheel_setpoints(np.array([0.4, 0.1, 1.5]), GEOMETRY, MAX_WHEEL_SPEED)
    plant = OmniPlant()
    speeds, _ = run_closed_loop(WheelPid(), plant, setpoint, ticks=80)
    assert np.abs(speeds[20:] - setpoint).max() < 0.25
    np.testing.assert_allclose(plant.body_twist(), [0.4, 0.1, 1.5], atol=0.01)


def test_literal_table1_reading_is_unstable():
    """Kp = 500 N m s/rad at a 50 ms hold: bang-bang between the torque limits (why gain_scale)."""
    literal = WheelPid(gain_scale=1.0, wheel_inertia=np.eye(3), feedforward=False)
    speeds, torques = run_closed_loop(literal, OmniPlant(), np.array([10.0, 0.0, 0.0]), ticks=60)
    assert np.all(np.abs(torques[10:]) >= MAX_TORQUE - 1e-9)
    assert np.ptp(speeds[-20:, 0]) > 10.0


def test_feedback_alone_is_stable_but_slow():
    """Without feed-forward the Table 1 ratios (derivative on measurement) still converge."""
    setpoint = np.array([10.0, 0.0, 0.0])
    speeds, _ = run_closed_loop(WheelPid(feedforward=False), OmniPlant(), setpoint, ticks=200)
    assert np.abs(speeds[-20:] - setpoint).max() < 0.2
    assert settling_time(speeds, setpoint, 0.5) > 1.0  # the reason for the feed-forward


@pytest.mark.parametrize("stall_ticks", [40, 80])
def test_recovers_quickly_after_a_stall(stall_ticks):
    """Blocked for 2 or 4 s, then free: no integrator wind-up, back on speed in a few ticks."""
    setpoint = np.array([10.0, -5.0, -5.0])
    stall = (10, 10 + stall_ticks)
    recovery = {}
    for anti_windup in (True, False):
        pid = WheelPid(anti_windup=anti_windup)
        speeds, torques = run_closed_loop(pid, OmniPlant(), setpoint, ticks=stall[1] + 60, stall=stall)
        after = speeds[stall[1] :]
        recovery[anti_windup] = settling_time(after, setpoint, 0.5)
        assert np.abs(torques).max() <= MAX_TORQUE
        if anti_windup:
            assert overshoot(after, setpoint) < 0.03
            assert recovery[True] <= 0.5
    assert recovery[False] > 3 * recovery[True]


def test_conditional_integration_stops_windup_at_the_torque_limit():
    """Measured speed pinned at 0 with a saturating demand: the integrator must not run away."""
    integral = {}
    for anti_windup in (True, False):
        pid = WheelPid(feedforward=False, anti_windup=anti_windup)
        for _ in range(60):
            torque = pid.step(np.array([10.0, -5.0, -5.0]), np.zeros(3), TICK)
            assert np.abs(torque).max() <= MAX_TORQUE
        integral[anti_windup] = np.abs(pid.integral).max()
    assert integral[True] < 0.2 * integral[False]


@settings(max_examples=200, deadline=None)
@given(
    st.lists(st.tuples(*[st.floats(-40, 40)] * 6), min_size=1, max_size=30),
    st.booleans(),
)
def test_torque_never_exceeds_the_limit(samples, feedforward):
    pid = WheelPid(feedforward=feedforward)
    for sample in samples:
        torque = pid.step(np.array(sample[:3]), np.array(sample[3:]), TICK)
        assert np.all(np.isfinite(torque))
        assert np.abs(torque).max() <= MAX_TORQUE


def test_reset_and_bad_dt():
    pid = WheelPid()
    pid.step(np.array([5.0, 0.0, 0.0]), np.zeros(3), TICK)
    pid.reset()
    assert pid.reference is None and not pid.integral.any()
    with pytest.raises(ValueError):
        pid.step(np.zeros(3), np.zeros(3), 0.0)


def test_wheel_inertia_matches_the_plant():
    """tau = M_w @ wheel acceleration, checked against one short plant step from rest."""
    inertia = wheel_inertia_matrix(11.0, 0.0176, GEOMETRY)
    torque = np.array([0.1, -0.05, 0.02])
    plant = OmniPlant(friction=0.0, substeps=1)
    speeds = plant.tick(torque, dt=1e-4)
    np.testing.assert_allclose(inertia @ (speeds / 1e-4), torque, rtol=1e-3, atol=1e-6)
    np.testing.assert_allclose(inertia, inertia.T, atol=1e-12)


twists = st.tuples(st.floats(-3, 3), st.floats(-3, 3), st.floats(-20, 20)).map(np.array)


@settings(max_examples=300, deadline=None)
@given(twists)
def test_wheel_setpoints_respect_limits_and_keep_direction(twist):
    speeds = wheel_setpoints(twist, GEOMETRY, MAX_WHEEL_SPEED)
    assert np.abs(speeds).max() <= MAX_WHEEL_SPEED + 1e-9
    achieved = omni.twist_from_wheel_speeds(speeds, GEOMETRY)
    raw = omni.wheel_speeds_from_twist(twist, GEOMETRY)
    if np.abs(raw).max() <= MAX_WHEEL_SPEED:
        np.testing.assert_allclose(achieved, twist, atol=1e-9)
    else:
        scale = MAX_WHEEL_SPEED / np.abs(raw).max()
        np.testing.assert_allclose(achieved, scale * twist, atol=1e-9)  # same direction, shorter
        assert np.isclose(np.abs(speeds).max(), MAX_WHEEL_SPEED)


def test_wheel_setpoints_rejects_non_finite():
    with pytest.raises(ValueError):
        wheel_setpoints(np.array([np.nan, 0.0, 0.0]), GEOMETRY, MAX_WHEEL_SPEED)


def test_from_robot_config_matches_the_defaults():
    robot = dict(
        mass=11.0, inertia=0.0176, wheel_radius=0.04, wheel_distance=0.135, max_torque=0.5, wheel_friction=0.002
    )
    built, default = WheelPid.from_robot_config(robot), WheelPid()
    np.testing.assert_allclose(built.wheel_inertia, default.wheel_inertia)
    assert built.max_torque == default.max_torque and built.gain_scale == default.gain_scale
    assert WheelPid.from_robot_config(robot, gain_scale=0.003).gain_scale == 0.003

"""Seeded estimation runs for the NEKF benchmark and tests (docs/algorithms.md E: "the point of the NN").

A small, self-contained simulator, simpler than core.world on purpose: only what the estimator
sees matters here (wheel encoder speeds and the tracked target's range and bearing), and the
model mismatches of the issue must be *visible to odometry*, which the world's torque-loss
``robot.wheel_slip`` is not (its wheels roll without slipping). No torch, no ROS.

- Robot: omni kinematics (core.omni) driven by a smooth controller on the *true* state (it
  orbits the target at 1-2 m with a wandering radius, heading turned towards the target plus a
  wobble), so every filter sees the same inputs whatever it estimates.
- Encoders: the true wheel speeds of the true geometry (the twist is held over a tick), plus
  ``encoder_std`` white noise on each of the two readings whose mean the filter gets (as
  nekf_estimator averages the readings at both ends of a tick).
- Target: a straight line at constant velocity, or a circle (the manoeuvre).
- Measurement: range and bearing of the target centre from the robot centre, in base_link,
  with white noise; one per tick.

Cases (choice, the issue names them):
  ``none``          nominal geometry, straight-line target;
  ``wheel_radius``  the true wheel radius is 10 % larger than the nominal 0.04 m;
  ``slip``          wheels slip on the floor, more the faster they turn: the floor sees
                    ``w * (1 - s(w))`` of a wheel speed ``w`` the encoder reads,
                    ``s(w) = slip_max * |w| / (|w| + slip_half)`` (nonlinear on purpose);
  ``manoeuvre``     nominal robot, target on a circle of 0.8 m at 0.3 m/s (0.11 m/s^2
                    centripetal, the CV model's blind spot);
  ``per_wheel``     the swarm world's mismatch (core.world, scenario ``mismatch``, its default
                    stds): each wheel its own true radius ``r (1 + e_j)``, e_j ~ N(0, 0.03^2), and
                    encoder scale ``1 + k_j``, k_j ~ N(0, 0.02^2), both clipped at 3 std: three
                    different linear errors, which one function shared by the wheels cannot fit.
Ground truth is expressed in the robot's odom frame: the world pose relative to the start pose.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from swarm_tracking.core.geometry import rotation, wrap_angle
from swarm_tracking.core.omni import OmniGeometry, wheel_speeds_from_twist

CASES = ("none", "wheel_radius", "slip", "manoeuvre", "per_wheel")


@dataclass(frozen=True)
class CaseSettings:
    tick: float = 0.05  # s (20 Hz, the system's tick)
    duration: float = 60.0  # s
    encoder_std: float = 0.02  # rad/s, config/default.yaml encoders.speed_noise_std
    range_std: float = 0.05  # m
    bearing_std: float = 0.02  # rad
    nominal_wheel_radius: float = 0.04
    wheel_radius_error: float = 0.10  # the wheel_radius case: true = (1 + this) * nominal
    slip_max: float = 0.25  # the slip case
    slip_half: float = 8.0  # rad/s at which half of slip_max is reached
    per_wheel_radius_error: float = 0.03  # the per_wheel case (config/default.yaml mismatch.wheel_radius_error)
    per_wheel_encoder_error: float = 0.02  # ... mismatch.encoder_scale_error
    line_speed: float = 0.15  # m/s, straight target
    circle_radius: float = 0.8  # m
    circle_speed: float = 0.3  # m/s
    max_speed: float = 0.5  # m/s, robot
    max_yaw_rate: float = 1.5  # rad/s
    substeps: int = 10


@dataclass
class CaseRun:
    """One run: per tick k (time k * tick) the filter inputs and the truth in odom."""

    case: str
    seed: int
    tick: float
    wheel_speeds: np.ndarray  # (K, 3) rad/s: mean encoder reading over (t_k-1, t_k]; row 0 unused
    measurements: np.ndarray  # (K, 2) range (m), bearing (rad) at t_k
    true_pose: np.ndarray  # (K, 3) x, y, theta in odom (world relative to the start pose)
    true_target: np.ndarray  # (K, 4) target x, y, vx, vy in odom axes
    true_target_base: np.ndarray  # (K, 4) target relative position and velocity in base_link axes


def _target_trajectory(case: str, settings: CaseSettings, rng: np.random.Generator):
    """t -> (position, velocity) in the world (the robot starts at the origin facing +x)."""
    if case == "manoeuvre":
        centre = np.array([2.0, 0.0]) + rng.uniform(-0.3, 0.3, 2)
        omega = settings.circle_speed / settings.circle_radius * (1.0 if rng.random() < 0.5 else -1.0)
        phase = rng.uniform(-math.pi, math.pi)

        def at(t):
            a = phase + omega * t
            position = centre + settings.circle_radius * np.array([math.cos(a), math.sin(a)])
            velocity = settings.circle_radius * omega * np.array([-math.sin(a), math.cos(a)])
            return position, velocity

        return at
    start = np.array([1.8, 0.0]) + rng.uniform(-0.3, 0.3, 2)
    heading = rng.uniform(-math.pi, math.pi)
    velocity = settings.line_speed * np.array([math.cos(heading), math.sin(heading)])
    return lambda t: (start + velocity * t, velocity.copy())


def _controller(pose, target_xy, t, params):
    """Body twist on the true state: orbit the target at a wandering distance, face it, wobble."""
    dist0, dist_amp, orbit_rate, wobble_amp, wobble_rate, phase = params
    offset = pose[:2] - target_xy
    distance = max(float(np.linalg.norm(offset)), 1e-6)
    radial = offset / distance
    tangential = np.array([-radial[1], radial[0]])
    desired_distance = dist0 + dist_amp * math.sin(0.31 * t + phase)
    velocity_world = (
        -0.8 * (distance - desired_distance) * radial + orbit_rate * math.sin(0.13 * t + phase) * tangential
    )
    speed = float(np.linalg.norm(velocity_world))
    return velocity_world, speed, math.atan2(-offset[1], -offset[0]) + wobble_amp * math.sin(wobble_rate * t + phase)


def simulate(case: str, seed: int, settings: CaseSettings | None = None) -> CaseRun:
    """One seeded run of ``case`` (see the module docstring); a pure function of its arguments."""
    if case not in CASES:
        raise ValueError(f"unknown case {case!r}, expected one of {CASES}")
    settings = settings or CaseSettings()
    rng = np.random.default_rng([seed, CASES.index(case)])
    nominal = OmniGeometry(settings.nominal_wheel_radius)
    true_radius = settings.nominal_wheel_radius * (
        1.0 + (settings.wheel_radius_error if case == "wheel_radius" else 0.0)
    )
    truth = OmniGeometry(true_radius, nominal.wheel_distance, nominal.wheel_angles)
    target_at = _target_trajectory(case, settings, rng)
    wheel_factor = np.ones(3)  # per_wheel: encoder reading per nominal rolling speed
    if case == "per_wheel":
        e = np.clip(rng.standard_normal(3), -3.0, 3.0) * settings.per_wheel_radius_error
        k = np.clip(rng.standard_normal(3), -3.0, 3.0) * settings.per_wheel_encoder_error
        wheel_factor = (1.0 + k) / (1.0 + e)
    params = (
        rng.uniform(1.2, 1.6),
        rng.uniform(0.2, 0.5),
        rng.uniform(0.15, 0.35),
        rng.uniform(0.3, 0.6),
        rng.uniform(0.4, 0.9),
        rng.uniform(0, 2 * math.pi),
    )

    ticks = int(round(settings.duration / settings.tick)) + 1
    pose = np.zeros(3)  # world = odom at the start (the start pose is the origin)
    wheel_means = np.zeros((ticks, 3))
    measurements = np.zeros((ticks, 2))
    true_pose = np.zeros((ticks, 3))
    true_target = np.zeros((ticks, 4))
    true_base = np.zeros((ticks, 4))
    h = settings.tick / settings.substeps
    for k in range(ticks):
        t = k * settings.tick
        target_xy, target_v = target_at(t)
        true_pose[k] = pose
        true_target[k] = np.r_[target_xy, target_v]
        r_t = rotation(pose[2]).T
        rel, rel_v = r_t @ (target_xy - pose[:2]), r_t @ target_v
        true_base[k] = np.r_[rel, rel_v]
        measurements[k] = (
            math.hypot(*rel) + settings.range_std * rng.standard_normal(),
            float(wrap_angle(math.atan2(rel[1], rel[0]) + settings.bearing_std * rng.standard_normal())),
        )
        if k == ticks - 1:
            break
        # twist held over the tick (zero-order hold, as the base driver's command)
        velocity_world, speed, heading_goal = _controller(pose, target_xy, t, params)
        if speed > settings.max_speed:
            velocity_world = velocity_world * settings.max_speed / speed
        body_v = rotation(pose[2]).T @ velocity_world
        yaw_rate = float(
            np.clip(2.0 * wrap_angle(heading_goal - pose[2]), -settings.max_yaw_rate, settings.max_yaw_rate)
        )
        twist = np.array([body_v[0], body_v[1], yaw_rate])
        rolling = wheel_speeds_from_twist(twist, truth)  # what the floor sees
        if case == "slip":
            encoder_true = _slipping_wheel_speeds(rolling, settings)
        else:
            encoder_true = rolling * wheel_factor
        for _ in range(settings.substeps):
            pose[:2] += rotation(pose[2] + 0.5 * yaw_rate * h) @ body_v * h
            pose[2] = float(wrap_angle(pose[2] + yaw_rate * h))
        # the mean of two encoder readings of the speed held over the tick
        wheel_means[k + 1] = encoder_true + settings.encoder_std / math.sqrt(2.0) * rng.standard_normal(3)
    return CaseRun(case, seed, settings.tick, wheel_means, measurements, true_pose, true_target, true_base)


def _slipping_wheel_speeds(rolling: np.ndarray, settings: CaseSettings) -> np.ndarray:
    """Encoder speeds w whose floor part w * (1 - s(w)) equals the rolling speed (solved by
    fixed point; s grows with |w|)."""
    w = rolling.copy()
    for _ in range(30):
        s = settings.slip_max * np.abs(w) / (np.abs(w) + settings.slip_half)
        w = rolling / (1.0 - s)
    return w

"""Wheel-speed control of the 3-wheel omni base: inverse kinematics and the per-wheel PID.

docs/algorithms.md F (paper §7-8, Table 1: Kp = 500, Ki = 900, Kd = 100, output = wheel torque).
Kinematics and the torque -> wrench map come from :mod:`swarm_tracking.core.omni`.

Why the Table 1 gains cannot be used as N m per rad/s here
----------------------------------------------------------
One N m on one wheel accelerates that wheel by ~700 rad/s^2 (m = 11 kg, I = 0.0176 kg m^2,
r = 0.04 m, L = 0.135 m). In wheel space the base has two very different modes: rotation
(all wheels alike) at 1942 rad/s^2 per N m and translation at 85 rad/s^2 per N m. Held for a
50 ms tick, Kp = 500 N m s/rad is a loop gain of ~50,000 per tick where a sampled integrator
plant is stable only below 2: the literal reading just bangs between +-max_torque.

Scaling all three gains by one factor keeps the ratios but not the loop: a backward-difference
derivative on measurement adds Kd' = scale*Kd of "virtual inertia" and is only stable for
scale*b*T*(Kp + 2 Kd / T) < 2 (b = mode acceleration per N m). The rotation mode then caps the
scale so low that translation has a time constant of ~5 s. Even in the best case the Table 1
ratios with derivative on measurement give slow dominant poles: the high-gain continuous
limit is s^2 + (Kp/Kd) s + Ki/Kd = s^2 + 5 s + 9 (w_n = 3 rad/s, zeta = 0.83), at 20 Hz about
-0.9 +- 1.5j rad/s. (In the paper's continuous Simulink model the derivative acted on the
error, and huge gains then make T(s) ~ 1; at a 50 ms hold that is not available.)

What this module does instead (choice, to be carried into docs/algorithms.md F):

1. Explicit units. The PID with the Table 1 gains, times a dimensionless ``gain_scale``,
   produces a wheel *angular acceleration* demand in rad/s^2 (Kp' = gain_scale*Kp in 1/s,
   Ki' in 1/s^2, Kd' dimensionless). The wheel-space inertia matrix ``M_w`` (kg m^2, from the
   robot model through omni.py: tau = M_w @ wheel_acceleration) turns it into torques, so the
   rotation and translation modes see the same loop. Default ``gain_scale = 0.005``
   (Kp' = 2.5 /s, Ki' = 4.5 /s^2, Kd' = 0.5): closed-loop poles at -0.87 +- 1.51j rad/s plus a
   fast one at z = -0.55 (from the derivative). The scale's stability limit is 0.0089, a gain
   margin of ~1.8 against inertia / wheel-radius errors (slip only lowers the gain). Passing
   ``wheel_inertia = np.eye(3)`` and ``gain_scale = 1`` gives the literal paper reading.
2. Feed-forward from the inverse dynamics, so the setpoint response does not depend on the
   slow feedback (alone, the feedback above takes ~2.5 s to settle within 0.5 rad/s of a
   10 rad/s step, 12 % overshoot). A reference ``w_ref`` walks to the setpoint as fast as
   ``ff_torque_fraction`` (0.8) of the torque limit allows, along the straight line to the
   setpoint in wheel space (one factor for all three wheels: accelerating from rest, the body
   twist keeps the commanded direction), and the torque to follow it on the nominal model is
   fed forward: M_w (w_ref_next - w_ref) / dt + viscous friction + the centripetal term of
   moving while turning (body-frame velocities rotate with the robot).
   The PID acts on ``w_ref - w_measured`` and only removes model error (mass, slip, encoder
   noise). ``w_ref`` is never more than ``max_tracking_error`` (0.5 rad/s) ahead of the
   wheels, so after a stall the feed-forward ramps them up again instead of a wound-up loop.
3. Derivative on measurement, relative to ``w_ref`` when the feed-forward is on (``w_ref`` is
   rate-limited, so no kick; the D term must not brake the acceleration the feed-forward asks
   for). Anti-windup by conditional integration: no wheel integrates while a clipped torque
   would be pushed further into its limit (the wheels are coupled through M_w), nor while the
   wheels lag a reference that is still ramping (blocked).

Measured (test/test_base_control.py: Table 1 plant, 20 Hz hold, 10 substeps, encoder noise
0.02 rad/s), steps of 10-15 rad/s from rest: nominal plant settles within 2 % in 0.15-0.4 s
(the torque-limited ramp), overshoot < 1 %; plant 30 % heavier with 10 % wheel slip: within 5 %
in 0.4-1.75 s, 2 % in <= 2.6 s, overshoot ~1 %; plant 20 % lighter: within 5 % in <= 0.35 s,
overshoot up to 23 % in the light rotation mode (the feed-forward over-accelerates it). After a
2-4 s stall: back within 0.5 rad/s in 0.25 s, overshoot < 2 % (7-12x slower without
anti-windup). Open: a persistent torque disturbance in the rotation mode (e.g. unmodelled
friction) is rejected slowly, because at 20 Hz that mode's stable feedback (~0.0013 N m per
rad/s) is weaker than the friction itself (0.002 N m s/rad); model it in the feed-forward.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from swarm_tracking.core.omni import (
    OmniGeometry,
    body_wrench_from_torques,
    twist_from_wheel_speeds,
    wheel_speeds_from_twist,
)

#: Table 1 gains (paper §7): proportional, integral, derivative.
TABLE1_KP = 500.0
TABLE1_KI = 900.0
TABLE1_KD = 100.0


def wheel_setpoints(cmd_twist: np.ndarray, geometry: OmniGeometry, max_wheel_speed: float) -> np.ndarray:
    """Wheel speed setpoints (rad/s, (3,)) for a body twist (vx, vy, wz) (docs/algorithms.md F).

    Inverse kinematics through omni.py; if any wheel would exceed ``max_wheel_speed`` all three
    are scaled by the same factor, so the robot still moves in the commanded direction (and
    turns in the same proportion), only slower.
    """
    twist = np.asarray(cmd_twist, dtype=float).reshape(3)
    if not np.all(np.isfinite(twist)):
        raise ValueError(f"non-finite twist command {twist}")
    speeds = wheel_speeds_from_twist(twist, geometry)
    busiest = float(np.abs(speeds).max())
    if busiest > max_wheel_speed:
        speeds = speeds * (max_wheel_speed / busiest)
    return speeds


def wheel_inertia_matrix(mass: float, yaw_inertia: float, geometry: OmniGeometry) -> np.ndarray:
    """Wheel-space inertia M_w (3x3, kg m^2) with tau = M_w @ d(wheel speeds)/dt (rigid rolling).

    Built from omni.py's maps: unit torque on wheel j -> body wrench -> body acceleration
    (m for force, I for moment) -> wheel accelerations; M_w is the inverse of that matrix.
    """
    wrenches = body_wrench_from_torques(np.eye(3), geometry)  # row j: wrench of unit torque j
    body_accel = wrenches / np.array([mass, mass, yaw_inertia])
    wheel_accel_per_torque = wheel_speeds_from_twist(body_accel, geometry).T  # column j
    return np.linalg.inv(wheel_accel_per_torque)


class WheelPid:
    """Per-wheel speed PID -> torque, vectorised over the 3 wheels (docs/algorithms.md F, Table 1).

    See the module docstring for why the gains act on wheel acceleration through ``M_w`` with
    ``gain_scale`` and why a feed-forward is added. Call :meth:`step` once per control tick.
    """

    def __init__(
        self,
        kp: float = TABLE1_KP,
        ki: float = TABLE1_KI,
        kd: float = TABLE1_KD,
        gain_scale: float = 0.005,
        max_torque: float = 0.5,
        wheel_friction: float = 0.002,
        wheel_inertia: np.ndarray | None = None,
        geometry: OmniGeometry | None = None,
        feedforward: bool = True,
        ff_torque_fraction: float = 0.8,
        max_tracking_error: float = 0.5,
        anti_windup: bool = True,
    ) -> None:
        self.geometry = geometry if geometry is not None else OmniGeometry()
        if wheel_inertia is None:
            wheel_inertia = wheel_inertia_matrix(11.0, 0.0176, self.geometry)  # Table 1 robot
        self.wheel_inertia = np.asarray(wheel_inertia, dtype=float).reshape(3, 3)
        self.kp, self.ki, self.kd = float(kp), float(ki), float(kd)
        self.gain_scale = float(gain_scale)
        self.max_torque = float(max_torque)
        self.wheel_friction = float(wheel_friction)
        self.feedforward = bool(feedforward)
        self.ff_torque_fraction = float(ff_torque_fraction)
        self.max_tracking_error = float(max_tracking_error)
        self.anti_windup = bool(anti_windup)
        self.reset()

    @classmethod
    def from_robot_config(cls, robot: dict, geometry: OmniGeometry | None = None, **overrides) -> WheelPid:
        """Build from the scenario's ``robot`` section (mass, inertia, max_torque, wheel_friction)."""
        geometry = (
            geometry
            if geometry is not None
            else OmniGeometry(
                wheel_radius=float(robot.get("wheel_radius", 0.04)),
                wheel_distance=float(robot.get("wheel_distance", 0.135)),
            )
        )
        kwargs: dict[str, Any] = dict(
            max_torque=float(robot.get("max_torque", 0.5)),
            wheel_friction=float(robot.get("wheel_friction", 0.002)),
            wheel_inertia=wheel_inertia_matrix(
                float(robot.get("mass", 11.0)), float(robot.get("inertia", 0.0176)), geometry
            ),
            geometry=geometry,
        )
        kwargs.update(overrides)
        return cls(**kwargs)

    def reset(self) -> None:
        """Forget integrator, derivative memory and reference (next step starts from the measurement)."""
        self.integral = np.zeros(3)  # integral of the speed error, rad
        self.reference: np.ndarray | None = None  # w_ref (3,) at the current tick, rad/s
        self._previous_deviation: np.ndarray | None = None
        self.last_feedforward = np.zeros(3)
        self.last_feedback = np.zeros(3)
        self.saturated = np.zeros(3, dtype=bool)

    def step(self, setpoint: np.ndarray, measured: np.ndarray, dt: float) -> np.ndarray:
        """Torques (N m, (3,), within +-max_torque) to hold over the next ``dt`` seconds."""
        setpoint = np.asarray(setpoint, dtype=float).reshape(3)
        measured = np.asarray(measured, dtype=float).reshape(3)
        if not dt > 0.0:
            raise ValueError(f"dt must be positive, got {dt}")
        if self.reference is None:
            self.reference = measured.copy()  # bumpless start
        if not self.feedforward:
            self.reference = setpoint.copy()
        # Keep the reference within reach of the wheels (a stall, a wall, model error): it never
        # runs more than max_tracking_error ahead of them, so after a blockage the feed-forward,
        # not the slow integrator, brings the wheels back up to speed.
        lead = self.reference - measured
        worst = float(np.abs(lead).max())
        held = self.feedforward and worst > self.max_tracking_error
        blocked = held and not np.allclose(self.reference, setpoint)  # still ramping, wheels lag
        if held:
            self.reference = measured + lead * (self.max_tracking_error / worst)

        # Feedback on the reference of *this* tick (the speed the last feed-forward aimed at).
        error = self.reference - measured
        # Derivative on measurement, taken relative to the reference trajectory when the
        # feed-forward is on: w_ref is rate-limited by construction, so there is no kick, and
        # the D term does not brake the acceleration the feed-forward asks for.
        deviation = measured - self.reference if self.feedforward else measured
        previous = deviation if self._previous_deviation is None else self._previous_deviation
        rate = (deviation - previous) / dt
        self._previous_deviation = deviation
        acceleration_demand = self.gain_scale * (self.kp * error + self.ki * self.integral - self.kd * rate)
        feedback = self.wheel_inertia @ acceleration_demand

        feedforward = np.zeros(3)
        if self.feedforward:
            feedforward, self.reference = self._feedforward(setpoint, dt)

        unclipped = feedforward + feedback
        torque = np.clip(unclipped, -self.max_torque, self.max_torque)
        self.saturated = torque != unclipped

        # Conditional integration: freeze if integrating would push a clipped wheel further out.
        integral_push = self.wheel_inertia @ (self.gain_scale * self.ki * error * dt)
        winding = self.saturated & (np.sign(integral_push) == np.sign(unclipped)) & (integral_push != 0.0)
        # Also while the wheels cannot follow a reference that is still ramping (blocked): the
        # ramp resumes by feed-forward once they are free, so there is nothing to integrate.
        if not (self.anti_windup and (winding.any() or blocked)):
            self.integral = self.integral + error * dt

        self.last_feedforward, self.last_feedback = feedforward, feedback
        return torque

    def _feedforward(self, setpoint: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """Inverse-dynamics torque for moving w_ref towards the setpoint within the torque budget.

        Returns (feed-forward torque, w_ref for the next tick).
        """
        reference = self.reference
        assert reference is not None  # step() sets it before asking for the feed-forward
        # Torque needed to *hold* the reference: viscous friction and, because body-frame
        # velocities rotate with the robot (d v_body/dt = F/m - w x v), the centripetal term.
        vx, vy, wz = twist_from_wheel_speeds(reference, self.geometry)
        free_drift = wheel_speeds_from_twist(np.array([wz * vy, -wz * vx, 0.0]), self.geometry)
        hold = self.wheel_friction * reference - self.wheel_inertia @ free_drift
        # Largest common fraction of the step the remaining budget allows (one for all wheels).
        step_torque = self.wheel_inertia @ (setpoint - reference) / dt
        budget = self.ff_torque_fraction * self.max_torque
        room = np.where(step_torque > 0.0, budget - hold, budget + hold)
        with np.errstate(divide="ignore", invalid="ignore"):
            limits = np.where(np.abs(step_torque) > 1e-12, np.maximum(room, 0.0) / np.abs(step_torque), np.inf)
        fraction = float(min(1.0, limits.min()))
        next_reference = reference + fraction * (setpoint - reference)
        # (+ friction of the speed gained during the tick, at its mean)
        feedforward = hold + fraction * step_torque + 0.5 * self.wheel_friction * (next_reference - reference)
        return feedforward, next_reference

"""EKF of the robot's own pose and the tracked target (plain form of docs/algorithms.md E).

Paper §6, eqs. 3 and 5, without the neural network (core.nekf adds it; see
:meth:`TargetTrackingEkf.prediction_correction`, the term eq. 3 adds to f_true).

State (7, choice): ``[x, y, theta, qx, qy, vx, vy]``: the robot pose in its own odom frame,
and the tracked target *relative to the robot* as docs/algorithms.md E says: ``q`` its centre in
base_link, ``v`` its velocity over the floor in base_link axes (what the servo's feed-forward
needs). Why robot-centric: the measurement (range and bearing) is then a function of ``q`` alone
and never touches the pose, which nothing here observes. An earlier version kept the target in
odom coordinates; there the pose's heading and position enter h(x), and the EKF, linearising at
its own changing estimates, gained spurious information about them (the EKF-SLAM
inconsistency). Measured on bench/estimation_cases.py (seed 0, 60 s): pose RMSE 0.048 m without
any model mismatch and 0.37 m on the manoeuvring target in odom coordinates, 0.014 m and
0.048 m robot-centric (dead reckoning: ~0.011 m and ~0.006 m); the NEKF's weights had learnt
from that spurious information. The constant-velocity
model stays exact in base_link: over a tick with a constant twist the old frame sees the target
move by ``v dt``, the robot by ``d``, and the new frame is turned by ``wz dt`` (see
:meth:`TargetTrackingEkf.twist_motion_model`).

- Prediction (f_true): wheel encoder speeds -> body twist by omni forward kinematics, pose
  advanced with the midpoint heading; target: constant velocity. Q = wheel-speed noise mapped
  through d f / d u, plus a small pose drift floor, plus filterpy's discrete white-noise
  acceleration block for the target.
- Update (eq. 5): z = (range, bearing) of the target centre from the robot centre in base_link
  (from the observation function), bearing residual wrapped to [-pi, pi). filterpy's
  ``ExtendedKalmanFilter.update`` (Joseph form), then P symmetrised.
- Re-initialisation (choice): from the first measurement, when the caller reports a different
  target id, after ``reinit_after`` s without an update, or after ``gate_misses_to_reinit``
  consecutive measurements outside the chi-square gate (a new target with no id). The new
  target block is set from the inverse measurement (uncorrelated with the pose: the
  measurement is relative); velocity 0 with ``init_target_velocity_std``.
- Partly occluded measurements (choice, issue 10; docs/algorithms.md E "Occluded measurements"):
  the caller flags a measurement taken with a neighbour on the target's line of sight
  (core.observation.partly_occluded). ``occluded_measurement``: ``gate`` treats it as any other
  (the behaviour before the flag: a miss counts towards the gate-miss re-initialisation);
  ``coast`` fuses it if it passes the gate and otherwise skips it without counting a miss, so the
  track coasts on its prediction (and is still re-initialised after ``reinit_after`` s without
  an update); ``skip`` never fuses it; ``inflate`` fuses and gates it with R scaled by
  ``occluded_noise_scale`` squared.

The pose is only dead-reckoned (range and bearing to a moving target carry no absolute
information), so its covariance grows like odometry's; what the measurements pin down is the
target relative to the robot (and, in the NEKF, the model errors of both; core.nekf).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache

import numpy as np
import scipy.linalg
from filterpy.common import Q_discrete_white_noise
from filterpy.kalman import ExtendedKalmanFilter

from swarm_tracking.core.geometry import rotation, rotation_derivative, wrap_angle
from swarm_tracking.core.observation.fits import solve_vector
from swarm_tracking.core.omni import OmniGeometry, twist_from_wheel_speeds

POSE = slice(0, 3)
TARGET_POSITION = slice(3, 5)
TARGET_VELOCITY = slice(5, 7)
TARGET = slice(3, 7)
STATE_DIM = 7
#: what update_target does with a measurement flagged partly occluded (module docstring)
OCCLUDED_MEASUREMENT = ("gate", "coast", "skip", "inflate")
#: the causes of a re-initialisation of the target block, as counted in ``reinit_causes``
REINIT_CAUSES = ("first", "new_id", "lost", "gate", "degenerate")


def range_bearing(target_xy_robot) -> tuple[float, float]:
    """Range and bearing of a base_link point (the measurement this filter takes)."""
    x, y = float(target_xy_robot[0]), float(target_xy_robot[1])
    return math.hypot(x, y), math.atan2(y, x)


def _measurement_residual(z: np.ndarray, predicted: np.ndarray) -> np.ndarray:
    residual = np.asarray(z, dtype=float) - predicted
    residual[1] = wrap_angle(residual[1])
    return residual


@dataclass(frozen=True)
class EkfNoise:
    """Noise parameters (standard deviations). Defaults: config/default.yaml where it says
    (encoders), otherwise first guesses for the observation function, to be tuned on the world."""

    wheel_speed_std: float = 0.05  # rad/s per wheel: encoder noise (0.02) plus unmodelled slip
    pose_drift_std: tuple[float, float, float] = (0.005, 0.005, 0.005)  # m, m, rad per sqrt(s)
    target_accel_std: float = 0.05  # m/s^2, white acceleration of the CV model
    range_std: float = 0.05  # m
    bearing_std: float = 0.02  # rad
    init_target_velocity_std: float = 0.3  # m/s (targets are slower than robots)


@lru_cache(maxsize=64)
def _identity(n: int) -> np.ndarray:
    eye = np.eye(n)
    eye.flags.writeable = False
    return eye


def _with_identity(block: np.ndarray, n: int) -> np.ndarray:
    """The (n, n) identity with ``block`` as its top-left corner (F of the full state)."""
    F = _identity(n).copy()
    F[: len(block), : len(block)] = block
    return F


@lru_cache(maxsize=64)
def _white_noise_acceleration(dt: float, var: float) -> np.ndarray:
    """filterpy's Q_discrete_white_noise(2, dt, var, block_size=2, order_by_dim=False), read-only:
    the same matrix for the same (dt, var), built once (lockstep's dt is always the tick)."""
    Q = Q_discrete_white_noise(2, dt, var, block_size=2, order_by_dim=False)
    Q.flags.writeable = False
    return Q


class _Filter(ExtendedKalmanFilter):
    """filterpy EKF whose state prediction is computed by the owner (with its Jacobian)."""

    next_x: np.ndarray | None = None

    def predict_x(self, u=0):
        self.x = self.next_x

    def predict(self, u=0):
        """filterpy's predict (the same ``F P F^T + Q``) without its x_prior / P_prior copies,
        which nothing here reads (issue 9)."""
        self.predict_x(u)
        self.P = np.dot(self.F, self.P).dot(self.F.T) + self.Q

    def update_with(self, z: np.ndarray, H: np.ndarray, hx: np.ndarray, R: np.ndarray, residual) -> None:
        """filterpy's ``update(z, HJacobian, Hx, R, residual=...)`` for an H and h(x) already evaluated at
        this (prior) state: the same products in the same order (``P H^T``, ``S``, scipy's ``inv(S)``,
        ``K``, ``x + K y``, Joseph form), without its copies of z, x and P into ``z``, ``x_post`` and
        ``P_post`` and its likelihood resets, which nothing here reads (issue 9; test_chain_ekf checks it
        against filterpy's update bit for bit)."""
        PHT = np.dot(self.P, H.T)
        self.S = np.dot(H, PHT) + R
        self.SI = scipy.linalg.inv(self.S)
        self.K = PHT.dot(self.SI)
        self.y = residual(z, hx)
        self.x = self.x + np.dot(self.K, self.y)
        I_KH = self._I - np.dot(self.K, H)
        self.P = np.dot(I_KH, self.P).dot(I_KH.T) + np.dot(self.K, R).dot(self.K.T)


class TargetTrackingEkf:
    """Robot pose + tracked target EKF (docs/algorithms.md E without the NN; paper §6, eqs. 3, 5).

    Subclasses may append states after the first seven (the NEKF's network weights): they set
    :attr:`extra_states`, override :meth:`prediction_correction` (full-state delta and Jacobian)
    and :meth:`process_noise`, and initialise their block in :meth:`reset_extra_states`.
    """

    #: states appended after the seven of the pose and the target (the NEKF's weights)
    extra_states = 0

    def __init__(
        self,
        geometry: OmniGeometry | None = None,
        noise: EkfNoise | None = None,
        initial_pose=(0.0, 0.0, 0.0),
        initial_pose_std=(1e-3, 1e-3, 1e-3),  # m, m, rad: odom starts where the robot is
        reinit_after: float = 3.0,  # s without an update
        gate_chi2: float = 13.8,  # 2 dof, 99.9 %
        gate_misses_to_reinit: int = 5,
        occluded_measurement: str = "gate",
        occluded_noise_scale: float = 3.0,
    ) -> None:
        self.geometry = geometry if geometry is not None else OmniGeometry()
        self.noise = noise if noise is not None else EkfNoise()
        self.reinit_after = float(reinit_after)
        if occluded_measurement not in OCCLUDED_MEASUREMENT:
            raise ValueError(f"occluded_measurement: one of {OCCLUDED_MEASUREMENT}, got {occluded_measurement!r}")
        if not occluded_noise_scale > 0.0:
            raise ValueError(f"occluded_noise_scale must be positive, got {occluded_noise_scale}")
        self.occluded_measurement = occluded_measurement
        self.occluded_noise_scale = float(occluded_noise_scale)
        self.gate_chi2 = float(gate_chi2)
        self.gate_misses_to_reinit = int(gate_misses_to_reinit)
        self.initial_pose_std = tuple(float(v) for v in initial_pose_std)
        # twist = twist_per_wheel_speed @ wheel_speeds (omni forward kinematics, linear)
        self._twist_per_wheel_speed = twist_from_wheel_speeds(np.eye(3), self.geometry).T
        self._kf = _Filter(dim_x=self.state_dim, dim_z=2)
        self._kf.R = np.diag([self.noise.range_std**2, self.noise.bearing_std**2])
        self.reset(initial_pose)

    @property
    def state_dim(self) -> int:
        return STATE_DIM + self.extra_states

    def reset(self, pose=(0.0, 0.0, 0.0)) -> None:
        self._plain_motion: tuple | None = None
        self._kf.x = np.zeros(self.state_dim)
        self._kf.x[POSE] = np.asarray(pose, dtype=float)
        self._kf.P = np.zeros((self.state_dim, self.state_dim))
        self._kf.P[POSE, POSE] = np.diag(np.square(self.initial_pose_std))
        self._kf.P[TARGET, TARGET] = np.eye(4) * 1e4  # unknown until first seen
        self.reset_extra_states()
        self.has_target = False
        self.target_id = None
        self.time_since_target_update = math.inf
        self.gate_misses = 0
        self.last_innovation: np.ndarray | None = None  # (2,) range, bearing of the last fused measurement
        self.initialisations = 0  # of the target block since the reset (the first acquisition included)
        self.reinit_causes = dict.fromkeys(REINIT_CAUSES, 0)  # the initialisations by cause
        self.occluded_measurements = 0  # flagged measurements handed to update_target
        self.occluded_coasted = 0  # of them, skipped without counting a gate miss (coast, skip)

    def reset_extra_states(self) -> None:
        """Initial value and covariance of the appended states (none here)."""

    # -- state access -------------------------------------------------------------------------

    @property
    def x(self) -> np.ndarray:
        return self._kf.x.copy()

    @property
    def P(self) -> np.ndarray:
        return self._kf.P.copy()

    @property
    def pose(self) -> np.ndarray:
        """(x, y, theta) in odom."""
        return self._kf.x[POSE].copy()

    @property
    def pose_covariance(self) -> np.ndarray:
        return self._kf.P[POSE, POSE].copy()

    @property
    def target_odom(self) -> np.ndarray:
        """(tx, ty, tvx, tvy) in odom (from the pose and the relative target)."""
        x = self._kf.x
        r = rotation(x[2])
        return np.r_[x[0:2] + r @ x[TARGET_POSITION], r @ x[TARGET_VELOCITY]]

    @property
    def target_covariance(self) -> np.ndarray:
        """Covariance of the relative target state (x, y, vx, vy in base_link)."""
        return self._kf.P[TARGET, TARGET].copy()

    def target_in_robot_frame(self) -> tuple[np.ndarray, np.ndarray]:
        """Target (x, y, vx, vy) in base_link axes and its 4x4 covariance: the state itself.

        Position relative to the robot centre; velocity is the target's velocity over the floor
        expressed in base_link axes (what the servo's feed-forward needs), not relative to the
        moving robot.
        """
        return self._kf.x[TARGET].copy(), self._kf.P[TARGET, TARGET].copy()

    # -- prediction ---------------------------------------------------------------------------

    def motion_model(self, x: np.ndarray, wheel_speeds: np.ndarray, dt: float):
        """f_true (eq. 3): (x_next, F = df/dx, G = df/du) for wheel speeds held over ``dt``."""
        twist = self._twist_per_wheel_speed @ np.asarray(wheel_speeds, dtype=float)
        x_next, F_block, G_twist = self._twist_motion(x, twist, dt)
        # kept for a prediction_correction at the same point (the NEKF's plain term, issue 9)
        self._plain_motion = (x.copy(), twist, dt, x_next, F_block)
        return x_next, _with_identity(F_block, len(x)), G_twist @ self._twist_per_wheel_speed

    def plain_motion(self, x: np.ndarray, twist: np.ndarray, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """(x_next, F[:7, :7]) of :meth:`twist_motion_model`: the last :meth:`motion_model`'s when
        it was at this very point (equal state, twist and dt: the same result), else computed."""
        memo = self._plain_motion
        if memo is not None and memo[2] == dt and np.array_equal(memo[1], twist) and np.array_equal(memo[0], x):
            return memo[3], memo[4]
        x_next, F_block, _ = self._twist_motion(x, twist, dt)
        return x_next, F_block

    @staticmethod
    def twist_motion_model(x: np.ndarray, twist: np.ndarray, dt: float):
        """f_true for a body twist (vx, vy, wz) held over ``dt``: (x_next, F, d x_next / d twist).

        Robot: the pose advanced with the midpoint heading. Target (in base_link): the old frame
        sees the target move by ``v dt`` and the robot by ``d = R(wz dt / 2) (vx, vy) dt``; the
        new frame is turned by ``phi = wz dt``, so ``q' = R(phi)^T (q + v dt - d)`` and
        ``v' = R(phi)^T v`` (constant velocity over the floor, exact for a constant twist).
        """
        x_next, F_block, G = TargetTrackingEkf._twist_motion(x, twist, dt)
        return x_next, _with_identity(F_block, len(x)), G

    @staticmethod
    def _twist_motion(x: np.ndarray, twist: np.ndarray, dt: float):
        """:meth:`twist_motion_model` with F's first seven rows and columns only (the appended
        states' block of F is the identity and their rows and columns zero elsewhere)."""
        vx, vy, wz = float(twist[0]), float(twist[1]), float(twist[2])
        phi = wz * dt
        theta_mid = x[2] + 0.5 * phi
        r_mid, d_r_mid = rotation(theta_mid), rotation_derivative(theta_mid)
        v_body = np.array([vx, vy])
        r_half, d_r_half = rotation(0.5 * phi), rotation_derivative(0.5 * phi)
        r_phi_t, d_r_phi_t = rotation(phi).T, rotation_derivative(phi).T
        q, v = x[TARGET_POSITION], x[TARGET_VELOCITY]
        d = r_half @ v_body * dt
        moved = q + v * dt - d

        x_next = x.copy()  # appended states: identity
        x_next[0:2] = x[0:2] + r_mid @ v_body * dt
        x_next[2] = wrap_angle(x[2] + phi)
        x_next[TARGET_POSITION] = r_phi_t @ moved
        x_next[TARGET_VELOCITY] = r_phi_t @ v

        F = _identity(STATE_DIM).copy()
        F[0:2, 2] = d_r_mid @ v_body * dt
        F[TARGET_POSITION, TARGET_POSITION] = r_phi_t
        F[TARGET_POSITION, TARGET_VELOCITY] = r_phi_t * dt
        F[TARGET_VELOCITY, TARGET_VELOCITY] = r_phi_t

        G = np.zeros((len(x), 3))
        G[0:2, 0:2] = r_mid * dt
        G[0:2, 2] = d_r_mid @ v_body * (0.5 * dt * dt)
        G[2, 2] = dt
        G[TARGET_POSITION, 0:2] = -r_phi_t @ r_half * dt
        G[TARGET_POSITION, 2] = d_r_phi_t @ moved * dt - r_phi_t @ d_r_half @ v_body * (0.5 * dt * dt)
        G[TARGET_VELOCITY, 2] = d_r_phi_t @ v * dt
        return x_next, F, G

    def prediction_correction(self, x: np.ndarray, wheel_speeds: np.ndarray, dt: float):
        """Learned correction added to f_true (eq. 3, x_uNet): (delta_x, d delta_x / d x).

        Zero here. The NEKF (core.nekf) overrides this with its MLP's output and
        autograd Jacobian; its weights then become extra states with identity dynamics.
        """
        return np.zeros(len(x)), np.zeros((len(x), len(x)))

    def process_noise(self, G: np.ndarray, dt: float) -> np.ndarray:
        n = self.noise
        Q = G @ (np.eye(3) * n.wheel_speed_std**2) @ G.T
        Q[POSE, POSE] += np.diag(np.square(n.pose_drift_std)) * dt
        Q[TARGET, TARGET] += _white_noise_acceleration(dt, n.target_accel_std**2)
        return Q

    def predict(self, wheel_speeds, dt: float) -> None:
        """Advance by ``dt`` with the wheel speeds (rad/s, (3,)) measured over that interval."""
        if not dt > 0.0:
            raise ValueError(f"dt must be positive, got {dt}")
        u = np.asarray(wheel_speeds, dtype=float).reshape(3)
        x = self._kf.x
        x_next, F, G = self.motion_model(x, u, dt)
        delta, d_delta = self.prediction_correction(x, u, dt)
        self._kf.next_x = x_next + delta
        self._kf.F = F + d_delta
        self._kf.Q = self.process_noise(G, dt)
        self._kf.predict()
        self._kf.x[2] = wrap_angle(self._kf.x[2])
        self._symmetrise()
        self.time_since_target_update += dt

    # -- update -------------------------------------------------------------------------------

    @staticmethod
    def measurement_model(x: np.ndarray) -> np.ndarray:
        """h(x) = (range, bearing) of the target from the robot centre in base_link."""
        return np.array([math.hypot(x[3], x[4]), math.atan2(x[4], x[3])])

    @staticmethod
    def measurement_jacobian(x: np.ndarray) -> np.ndarray:
        qx, qy = x[3], x[4]
        q = max(qx * qx + qy * qy, 1e-12)
        rho = math.sqrt(q)
        H = np.zeros((2, len(x)))
        H[0, [3, 4]] = [qx / rho, qy / rho]
        H[1, [3, 4]] = [-qy / q, qx / q]
        return H

    def update_target(self, range_m: float, bearing: float, target_id=None, R=None, occluded: bool = False) -> bool:
        """Fuse one target measurement; returns False if gated out or skipped (state unchanged).

        occluded: the observation function flagged it partly occluded (module docstring,
        ``occluded_measurement``). A first, new-id or lost-track measurement initialises the
        target block whatever the flag."""
        z = np.array([float(range_m), float(wrap_angle(bearing))])
        R = self._kf.R if R is None else np.asarray(R, dtype=float)
        new_id = target_id is not None and self.target_id is not None and target_id != self.target_id
        lost = self.time_since_target_update > self.reinit_after
        if not self.has_target or new_id or lost:
            cause = "first" if not self.has_target else ("new_id" if new_id else "lost")
            self._initialise_target(z, R, target_id, cause)
            return True
        policy = self.occluded_measurement if occluded else "gate"
        if occluded:
            self.occluded_measurements += 1
            if policy == "skip":
                self.occluded_coasted += 1
                return False
            if policy == "inflate":
                R = R * self.occluded_noise_scale**2

        H = self.measurement_jacobian(self._kf.x)
        predicted = self.measurement_model(self._kf.x)
        innovation = _measurement_residual(z, predicted)
        S = H @ self._kf.P @ H.T + R
        self.last_innovation = innovation
        try:
            nis = float(innovation @ solve_vector(S, innovation)) if np.isfinite(S).all() else math.nan
        except np.linalg.LinAlgError:
            nis = math.nan
        if not math.isfinite(nis):  # a degenerate covariance (found by test_fuzz_nodes): the track is lost
            self._initialise_target(z, R, target_id, "degenerate")
            return True
        if nis > self.gate_chi2:
            if policy == "coast":  # a partly hidden target: not evidence that the track is wrong
                self.occluded_coasted += 1
                return False
            self.gate_misses += 1
            if self.gate_misses >= self.gate_misses_to_reinit:
                self._initialise_target(z, R, target_id, "gate")
                return True
            return False
        self.gate_misses = 0
        # filterpy's update with H and h at this same (prior) state, the ones computed above
        self._kf.update_with(z, H, predicted, R, _measurement_residual)
        self._kf.x[2] = wrap_angle(self._kf.x[2])
        self._symmetrise()
        self.time_since_target_update = 0.0
        if target_id is not None:
            self.target_id = target_id
        return True

    def _initialise_target(self, z: np.ndarray, R: np.ndarray, target_id, cause: str = "first") -> None:
        """Target block from the inverse measurement; uncorrelated with everything else (the
        measurement is relative: it says nothing about the pose or the appended states). cause:
        one of REINIT_CAUSES, counted in ``reinit_causes``."""
        x, P = self._kf.x, self._kf.P
        rho, bearing = z
        direction = np.array([math.cos(bearing), math.sin(bearing)])
        normal = np.array([-math.sin(bearing), math.cos(bearing)])
        d_t_d_z = np.column_stack([direction, rho * normal])  # (2x2)
        x[TARGET_POSITION] = rho * direction
        x[TARGET_VELOCITY] = 0.0
        P[TARGET, :] = 0.0
        P[:, TARGET] = 0.0
        P[TARGET_POSITION, TARGET_POSITION] = d_t_d_z @ R @ d_t_d_z.T
        P[TARGET_VELOCITY, TARGET_VELOCITY] = np.eye(2) * self.noise.init_target_velocity_std**2
        self._symmetrise()
        self.has_target = True
        self.target_id = target_id
        self.time_since_target_update = 0.0
        self.gate_misses = 0
        self.initialisations += 1
        self.reinit_causes[cause] += 1

    def _symmetrise(self) -> None:
        self._kf.P = 0.5 * (self._kf.P + self._kf.P.T)

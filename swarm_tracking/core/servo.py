"""Hybrid visual servoing: IBVS of eq. 2 with target-velocity feed-forward, PBVS, switching.

docs/algorithms.md D (paper §5, eq. 2, Algorithm 1; Chaumette & Hutchinson point-feature interaction
matrix; Shahriari et al. 2013 for the feed-forward of a moving target).

Camera (choice, docs/architecture.md §3 / config ``camera``): optical axis along robot x, camera centre at
(mount_x, 0, mount_z) in base_link, optical frame X right = -y_robot, Y down = -z_robot,
Z forward = x_robot. A feature is (u, v) pixels about the principal point (u right, v down,
as in the image) and an apparent radius fx R / Z in pixels (core.vision); normalised
coordinates are x = u / fx, y = v / fx with fx = (width / 2) / tan(hfov / 2) (core.camera.PinholeCamera;
its projection helpers ``project_point``, ``feature_from_point``, ``distance_to_image_border`` are re-exported here).

Interaction matrix on the robot twist
-------------------------------------
Robot twist -> camera twist: the camera centre moves with (vx, vy + a wz, 0) and turns with
(0, 0, wz) in base_link, i.e. in the optical frame v_c = (-(vy + a wz), 0, vx),
w_c = (0, -wz, 0) (``camera_twist_from_robot_twist``, a = mount_x). Hence the robot interaction
matrix of a point, L_r = L_6(x, y, Z) @ T (``robot_interaction_matrix``):

    d/dt [x]   [x/Z  1/Z  1 + x^2 + a/Z] [vx]
         [y] = [y/Z   0        x y     ] [vy]
                                         [wz]

The camera is mounted above the target centres (mount_z > target height, choice of
docs/algorithms.md D), so y = (mount_z - h_t) / Z != 0 and L_r has rank 2: the second row sees range.
A target moving over the floor with velocity v_t (base_link axes) seen from a robot moving with
(v, wz) is a static point seen from a robot moving with (v - v_t, wz), so

    s_dot = L_r @ (twist - [v_t; 0]),    v_p = -L_r[:, :2] @ v_t

is the point-feature velocity caused by the target's own motion (the paper's Fig. 15 quantity;
``feature_velocity_of_target``; pixels/s = fx times it).

Depth Z (``DepthObserver``): from the IR range of the target when the IR has a return at its
bearing (the observation function puts it into the tracked target's position), else from the
target's apparent size (Z = fx R / radius), both fused by a scalar Kalman filter whose
prediction is the depth's own kinematics Z_dot = -(vx - v_tx) - wz x Z; with no measurement the
observer predicts alone ("depth observer" of eq. 2).

Control laws (``HybridServo``)
------------------------------
- 'ibvs' (eq. 2): s = (x, y), s_d = (0, y_d), y_d = (mount_z - h_t) / (d* - a) for the desired
  range d* from the robot centre:  twist = -lambda L_r^+(s, Z_hat) (s - s_d) + [v_p_hat; 0],
  v_p_hat = the estimator's target velocity (feed-forward), L_r^+ the Moore-Penrose
  pseudo-inverse (min-norm over the 3 robot velocities for the 2 feature rows).
- 'hybrid' (docs/algorithms.md D): translation by PBVS towards the swarm goal r_ti,
  v = sat(k r_ti + w v_p_hat) (``translation_feedforward``, default; false: sat(k r_ti)); w = 1 (eq. 2) unless the
  gate ``feedforward_velocity_std`` shrinks it by the estimate's velocity covariance (:func:`feedforward_weight`,
  off by default: measured, docs/algorithms.md D); rotation by IBVS on x with the
  translation as known motion and the target's motion fed forward:
  wz = (-lambda x - L_x[vx, vy] . (v - v_p_hat)) / L_x[wz] (the pseudo-inverse of the wz column).
- 'pbvs': translation as in 'hybrid'; rotation turns the robot x axis (and so the optical axis)
  to the target bearing b of the estimate, with the bearing rate of the known translation and
  of the target's motion compensated: wz = k_b b + (p_x (v_ty - v_y) - p_y (v_tx - v_x)) / |p|^2.
- 'search': nothing known: turn in place at ``search_yaw_rate``, translation follows the goal.
- ``initial_survey`` (off in ServoConfig; on in config/robot.yaml): before the laws, one turn at
  ``max_yaw_rate`` and a turn to the nearest target seen (``HybridServo._survey_yaw_rate``;
  docs/algorithms.md D "Initial survey").

Gain lambda: constant, or adaptive as ViSP's vpAdaptiveGain (``AdaptiveGain``):
lambda(e) = (l0 - linf) exp(-l0' e / (l0 - linf)) + linf with e = ||s - s_d||_inf.

Switching (choice; docs/algorithms.md D "switch back with hysteresis"): the feature counts as *inside*
after its distance to the image border exceeds ``margin_exit_px`` and as *at the margin* once
it drops below ``margin_enter_px``; it counts as lost only after ``lost_after_ticks`` ticks
without a detection (meanwhile the last feature, propagated through L_r with our own twist and
the target's estimated motion, stands in for it); a mode is kept at least ``min_dwell_ticks``.
``strategy`` picks what "inside" means: 'hybrid' (default, the product), 'ibvs' (pure eq. 2)
or 'pbvs' (never servo on the image) — the last two for comparison runs (bench/bench_servo.py).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from swarm_tracking.core.camera import (
    MountedCamera,
    PinholeCamera,
    distance_to_image_border,
    feature_from_point,
    project_point,
)
from swarm_tracking.core.geometry import wrap_angle

__all__ = [
    "DEPTH_SOURCES",
    "MODES",
    "STRATEGIES",
    "AdaptiveGain",
    "DepthObserver",
    "HybridServo",
    "ServoConfig",
    "ServoOutput",
    "camera_twist_from_robot_twist",
    "desired_feature_y",
    "distance_to_image_border",
    "feature_from_point",
    "feature_velocity_of_target",
    "point_interaction_matrix",
    "project_point",
    "robot_interaction_matrix",
    "saturate_norm",
]

MODES = ("ibvs", "hybrid", "pbvs", "search")
STRATEGIES = ("hybrid", "ibvs", "pbvs")
#: how the initial survey counts the robot's turn under its held bearing (HybridServo._survey_yaw_rate)
SURVEY_TURNS = ("command", "odometry")
DEPTH_SOURCES = ("ir", "size", "estimate", "observer", "default")


def point_interaction_matrix(x: float, y: float, depth: float) -> np.ndarray:
    """L (2x6) of a point feature for the camera twist (vx, vy, vz, wx, wy, wz) (docs/algorithms.md D)."""
    inv_z = 1.0 / depth
    return np.array(
        [
            [-inv_z, 0.0, x * inv_z, x * y, -(1.0 + x * x), y],
            [0.0, -inv_z, y * inv_z, 1.0 + y * y, -x * y, -x],
        ]
    )


def camera_twist_from_robot_twist(mount_x: float) -> np.ndarray:
    """T (6x3): optical-frame camera twist = T @ (vx, vy, wz) for a camera ``mount_x`` ahead."""
    return np.array(
        [
            [0.0, -1.0, -mount_x],  # vX = -(vy + a wz)
            [0.0, 0.0, 0.0],  # vY: the floor is flat
            [1.0, 0.0, 0.0],  # vZ = vx
            [0.0, 0.0, 0.0],
            [0.0, 0.0, -1.0],  # wY = -wz (Y points down)
            [0.0, 0.0, 0.0],
        ]
    )


def robot_interaction_matrix(x: float, y: float, depth: float, mount_x: float) -> np.ndarray:
    """L_r (2x3): d(x, y)/dt = L_r @ (vx, vy, wz) for a static point at camera depth ``depth``."""
    return point_interaction_matrix(x, y, depth) @ camera_twist_from_robot_twist(mount_x)


def feature_velocity_of_target(x: float, y: float, depth: float, mount_x: float, target_velocity) -> np.ndarray:
    """v_p (2,): normalised image velocity of the point caused by the target's own motion.

    ``target_velocity`` = (v_tx, v_ty) over the floor in base_link axes; v_p = -L_r[:, :2] @ v_t
    (module docstring). Multiply by fx for pixels/s.
    """
    v_t = np.asarray(target_velocity, dtype=float).reshape(2)
    return -robot_interaction_matrix(x, y, depth, mount_x)[:, :2] @ v_t


def desired_feature_y(camera: MountedCamera, desired_range: float, target_height: float) -> float:
    """y_d: normalised image row of a target centre ``desired_range`` straight ahead of the robot."""
    return (camera.mount_z - target_height) / max(desired_range - camera.mount_x, 1e-3)


def feedforward_weight(velocity_covariance, prior_std: float) -> float:
    """The share w in [0, 1] of v_p_hat the hybrid translation feeds forward (choice, beyond eq. 2).

    eq. 2 adds the estimator's v_p_hat whole (``prior_std`` 0: w = 1, also without a covariance). With
    ``prior_std`` = s > 0 the estimate is shrunk towards zero by its own uncertainty, the linear
    minimum-variance weight for a velocity of prior variance s^2 measured with variance
    sigma^2 = trace(P_v) / 2: w = s^2 / (s^2 + sigma^2). A robot that estimates its target well
    (sigma << s) keeps nearly all of it, one whose estimate is as uncertain as s gets half. Measured
    (docs/algorithms.md D, issue 10, default scenario): the swarm's covariances hardly tell its robots
    apart (sigma ~0.05 m/s for all but just after a re-acquisition), so the gate shrinks every robot's
    v_p_hat nearly alike; it lowers the lattice error after 30 s but converges no earlier, and with less
    feed-forward blue's nearest robot lagged to 1.55 m at p95 on seed 3. So off by default.
    """
    if not prior_std > 0.0 or velocity_covariance is None:
        return 1.0
    cov = np.asarray(velocity_covariance, dtype=float).reshape(2, 2)
    variance = 0.5 * float(cov[0, 0] + cov[1, 1])
    if not math.isfinite(variance) or variance <= 0.0:
        return 1.0 if variance <= 0.0 else 0.0
    prior = prior_std * prior_std
    return prior / (prior + variance)


def saturate_norm(vector: np.ndarray, limit: float) -> np.ndarray:
    """Scale ``vector`` down to norm ``limit`` if it is longer (keeps its direction)."""
    norm = float(np.linalg.norm(vector))
    return vector if norm <= limit else vector * (limit / norm)


class AdaptiveGain:
    """lambda(e) of ViSP's vpAdaptiveGain: (l0 - linf) exp(-l0' e / (l0 - linf)) + linf.

    ``gain_at_zero`` l0, ``gain_at_infinity`` linf, ``slope_at_zero`` l0' (d lambda / d e at 0,
    per unit of the normalised error). With linf None (or = l0) the gain is the constant l0.
    e is the infinity norm of the normalised feature error, as in ViSP.
    """

    def __init__(self, gain_at_zero: float, gain_at_infinity: float | None = None, slope_at_zero: float = 0.0):
        self.gain_at_zero = float(gain_at_zero)
        self.gain_at_infinity = self.gain_at_zero if gain_at_infinity is None else float(gain_at_infinity)
        self.slope_at_zero = float(slope_at_zero)
        if self.gain_at_zero < 0 or self.gain_at_infinity < 0:
            raise ValueError("gains must be >= 0")

    @property
    def adaptive(self) -> bool:
        return self.gain_at_zero != self.gain_at_infinity

    def __call__(self, error_norm: float) -> float:
        a = self.gain_at_zero - self.gain_at_infinity
        if a == 0.0:
            return self.gain_at_zero
        b = self.slope_at_zero / a
        return a * math.exp(-b * abs(float(error_norm))) + self.gain_at_infinity


class DepthObserver:
    """Camera depth Z of the tracked target: a scalar Kalman filter (choice, docs/algorithms.md D leaves
    the observer open; eq. 2's Z_hat "from the depth observer").

    Prediction: Z_dot = -(vx - v_tx) - wz x Z (depth row of the moving point's kinematics, the
    robot twist being the one commanded last tick), random walk ``process_std`` m/sqrt(s).
    Measurements: the IR range (std ``ir_std``) when the IR returns at the target's bearing, else
    the apparent size Z = fx R / radius (std Z * ``radius_std_px`` / radius), else (no feature)
    the estimator's target (std ``estimate_std``). A measurement more than ``reset_sigma`` sigma (and 0.3 m) off
    restarts the filter on it (a different target). ``source`` names what set Z this tick.
    """

    def __init__(
        self,
        process_std: float = 0.1,
        ir_std: float = 0.03,
        radius_std_px: float = 0.3,
        estimate_std: float = 0.08,
        reset_sigma: float = 6.0,
        forget_after: float = 4.0,
    ):
        self.process_std = float(process_std)
        self.ir_std = float(ir_std)
        self.radius_std_px = float(radius_std_px)
        self.estimate_std = float(estimate_std)
        self.reset_sigma = float(reset_sigma)
        self.forget_after = float(forget_after)
        self.reset()

    def reset(self) -> None:
        self.depth: float | None = None
        self.variance = 0.0
        self.source = "default"
        self._since_measured = 0.0

    def predict(self, rate: float, dt: float) -> None:
        if self.depth is None:
            return
        self.depth = max(self.depth + rate * dt, 0.05)
        self.variance += self.process_std**2 * dt
        self._since_measured += dt
        if self._since_measured > self.forget_after:
            self.reset()

    def update(self, measured: float, std: float) -> None:
        measured = max(float(measured), 0.05)
        r = std * std
        if self.depth is None or abs(measured - self.depth) > max(0.3, self.reset_sigma * math.sqrt(self.variance + r)):
            self.depth, self.variance = measured, r
        else:
            k = self.variance / (self.variance + r)
            self.depth += k * (measured - self.depth)
            self.variance *= 1.0 - k
        self._since_measured = 0.0

    def step(
        self, dt, twist, target_velocity, x, ir_depth=None, size_depth=None, size_radius_px=None, estimate_depth=None
    ) -> tuple[float | None, str]:
        """Predict over ``dt`` with the last ``twist``, then fuse this tick's measurements."""
        z = self.depth
        if z is not None:
            rate = -(twist[0] - target_velocity[0]) - twist[2] * (x if x is not None else 0.0) * z
            self.predict(rate, dt)
        self.source = "observer" if self.depth is not None else "default"
        if ir_depth is not None:  # the IR range when it has one; the size only without it
            self.update(ir_depth, self.ir_std)
            self.source = "ir"
        elif size_depth is not None and size_radius_px:
            self.update(size_depth, size_depth * self.radius_std_px / size_radius_px)
            self.source = "size"
        if self.source in ("observer", "default") and estimate_depth is not None:
            self.update(estimate_depth, self.estimate_std)
            self.source = "estimate"
        return self.depth, self.source


@dataclass(frozen=True)
class ServoOutput:
    """What one control tick decided (published on ``servo/status`` by the node).

    error_u / error_v: measured feature minus desired (u_d = 0, v_d = fx y_d at the desired
    range), pixels, NaN without a measured feature; error_px: norm of the *servoed* error (u and
    v in 'ibvs', u alone in 'hybrid', the u a feature shows in 'pbvs'). vp_hat: the target
    velocity estimate (base_link, m/s; zeros without an estimate); vp_image_hat: the point
    feature velocity it causes, fx v_p (px/s), NaN without a feature.
    """

    twist: np.ndarray
    mode: str
    error_u: float
    error_v: float
    error_px: float
    depth: float
    depth_source: str
    gain: float
    vp_hat: np.ndarray = field(default_factory=lambda: np.zeros(2))
    vp_image_hat: np.ndarray = field(default_factory=lambda: np.full(2, math.nan))
    feedforward: bool = True


@dataclass(frozen=True)
class ServoConfig:
    """Everything :class:`HybridServo` is configured with (docs/algorithms.md D; config ``servo``).

    Attributes
    ----------
    camera : the robot's camera (core.camera.PinholeCamera)
    position_gain : k of the PBVS translation v = sat(k r_ti), 1/s (docs/algorithms.md B, choice)
    max_speed : translation saturation, m/s; leaves wheel speed for turning (0.8 m/s is the limit)
    ibvs_gain : lambda (at zero error), 1/s; lambda * dt = 0.125 at 20 Hz
    bearing_gain : k_b of the PBVS rotation, 1/s; = ibvs_gain: both laws agree near the image centre
    max_yaw_rate, search_yaw_rate : rad/s
    margin_enter_px, margin_exit_px : switching hysteresis (module docstring), pixels
    min_dwell_ticks : a mode is kept at least this many ticks
    lost_after_ticks : ticks without a detection before the feature counts as lost
    memory_ticks : how long a remembered bearing still counts as known (40 ticks = 2 s)
    target_radius : m, for depth from apparent size
    default_depth : m, when nothing better is known
    strategy : 'hybrid', 'ibvs' or 'pbvs' (STRATEGIES)
    feedforward : eq. 2's [v_p_hat; 0] (and its share in the hybrid rotation)
    translation_feedforward : v_p_hat added to the PBVS translation too
    feedforward_velocity_std : m/s, gate of the translation's v_p_hat by the estimator's velocity
        covariance (:func:`feedforward_weight`); 0 = off, the full v_p_hat (eq. 2)
    initial_survey : turn once round at the start and face the nearest target seen
        (``HybridServo._survey_yaw_rate``); False = the paper's laws from the first tick
    survey_turn : 'command' or 'odometry' (SURVEY_TURNS): the survey's held bearing turns by the
        command or by the odometry's yaw rate (``measured_yaw_rate`` of :meth:`HybridServo.step`)
    desired_range : m, target centre from the robot centre in 'ibvs' (s_d)
    target_height : m, target centre above the floor (None: target_radius)
    gain_at_infinity : adaptive gain (vpAdaptiveGain); None: constant
    gain_slope : d lambda / d ||e||_inf at 0
    """

    camera: PinholeCamera = field(default_factory=PinholeCamera)
    position_gain: float = 1.0
    max_speed: float = 0.5
    ibvs_gain: float = 2.5
    bearing_gain: float = 2.5
    max_yaw_rate: float = 2.0
    search_yaw_rate: float = 0.8
    margin_enter_px: float = 8.0
    margin_exit_px: float = 20.0
    min_dwell_ticks: int = 5
    lost_after_ticks: int = 3
    memory_ticks: int = 40
    target_radius: float = 0.15
    default_depth: float = 2.0
    strategy: str = "hybrid"
    feedforward: bool = True
    translation_feedforward: bool = True
    feedforward_velocity_std: float = 0.0
    initial_survey: bool = False
    survey_turn: str = "odometry"
    desired_range: float = 1.0
    target_height: float | None = None
    gain_at_infinity: float | None = None
    gain_slope: float = 0.0

    def __post_init__(self) -> None:
        if self.margin_exit_px < self.margin_enter_px:
            raise ValueError("margin_exit_px must be >= margin_enter_px (hysteresis)")
        if self.strategy not in STRATEGIES:
            raise ValueError(f"strategy must be one of {STRATEGIES}, got {self.strategy!r}")
        if not self.feedforward_velocity_std >= 0.0:
            raise ValueError(f"feedforward_velocity_std must be >= 0, got {self.feedforward_velocity_std}")


class HybridServo:
    """Hybrid IBVS/PBVS controller of one robot (module docstring; docs/algorithms.md D, eq. 2).

    Parameters
    ----------
    config : ServoConfig (defaults: config/default.yaml)
    depth_observer : the depth observer to use (default: a DepthObserver with its defaults)
    """

    def __init__(self, config: ServoConfig | None = None, *, depth_observer: DepthObserver | None = None) -> None:
        config = ServoConfig() if config is None else config
        self.config = config
        self.camera: MountedCamera = config.camera
        self.position_gain = float(config.position_gain)
        self.max_speed = float(config.max_speed)
        self.ibvs_gain = float(config.ibvs_gain)
        self.gain = AdaptiveGain(config.ibvs_gain, config.gain_at_infinity, config.gain_slope)
        self.bearing_gain = float(config.bearing_gain)
        self.max_yaw_rate = float(config.max_yaw_rate)
        self.search_yaw_rate = float(config.search_yaw_rate)
        self.margin_enter_px = float(config.margin_enter_px)
        self.margin_exit_px = float(config.margin_exit_px)
        self.min_dwell_ticks = int(config.min_dwell_ticks)
        self.lost_after_ticks = int(config.lost_after_ticks)
        self.memory_ticks = int(config.memory_ticks)
        self.target_radius = float(config.target_radius)
        self.default_depth = float(config.default_depth)
        self.strategy = config.strategy
        self.feedforward = bool(config.feedforward)
        self.translation_feedforward = bool(config.translation_feedforward)
        self.feedforward_velocity_std = float(config.feedforward_velocity_std)
        self.initial_survey = bool(config.initial_survey)
        if config.survey_turn not in SURVEY_TURNS:
            raise ValueError(f"survey_turn must be one of {SURVEY_TURNS}, got {config.survey_turn!r}")
        self.survey_turn = config.survey_turn
        self.desired_range = float(config.desired_range)
        self.target_height = self.target_radius if config.target_height is None else float(config.target_height)
        self.depth_observer = depth_observer if depth_observer is not None else DepthObserver()
        self.reset()

    def reset(self) -> None:
        self.mode = "search"
        self._ticks_in_mode = self.min_dwell_ticks  # the first decision is free
        self._missed_ticks = self.lost_after_ticks  # nothing seen yet
        self._feature_inside = False
        self._last_bearing: float | None = None  # rad, robot frame, of the last feature or estimate
        self._ticks_since_known = self.memory_ticks  # since the last feature or estimate
        self._held_feature: tuple[float, ...] | None = None  # (u, v, radius) predicted for this tick
        self._last_twist = np.zeros(3)
        # the initial survey: radians still to turn, then the bearing (base_link) and 1/d^2 of the
        # nearest target it saw, to face before the laws take over
        self._survey_left = 2.0 * math.pi if self.initial_survey else 0.0
        self._survey_best: tuple[float, float] | None = None
        self._last_measured_yaw_rate: float | None = None
        self.depth_observer.reset()
        self.switch_count = 0

    @property
    def desired_y(self) -> float:
        return desired_feature_y(self.camera, self.desired_range, self.target_height)

    # -- the control law -------------------------------------------------------------------

    def step(
        self,
        goal_xy,
        feature,
        target_estimate,
        dt: float,
        ir_depth: float | None = None,
        velocity_covariance=None,
        measured_yaw_rate: float | None = None,
        target_position=None,
    ) -> ServoOutput:
        """One control tick.

        goal_xy: r_ti in base_link (m) or None; feature: (u_px, v_px, radius_px) of the tracked
        target or None; target_estimate: (x, y, vx, vy) in base_link (position relative to the
        robot centre, velocity over the floor) or None; dt: tick (s); ir_depth: camera depth of
        the target from the IR this tick (m) or None when the IR has no return at its bearing;
        velocity_covariance: the estimate's 2x2 velocity covariance (m^2/s^2) or None (unknown: the
        gate ``feedforward_velocity_std`` then passes v_p_hat whole); measured_yaw_rate: the
        odometry's yaw rate this tick (rad/s) or None (unknown: the initial survey then takes the
        turn since the last tick to be the last command's); target_position: the tracker's followed target
        (2,) in base_link, or None. When the camera does not show it (feature None), it is a target the
        tracker remembers (core.tracking.TargetAssignment, docs/algorithms.md C.6), and the robot turns to
        it, before the estimate: the estimate may be of the target the filter had before.
        """
        if not dt > 0.0:
            raise ValueError(f"dt must be positive, got {dt}")
        feature = None if feature is None else tuple(float(c) for c in feature)
        if feature is not None and not all(math.isfinite(c) for c in feature[:2]):
            feature = None
        estimate = None if target_estimate is None else np.asarray(target_estimate, dtype=float).reshape(4)
        if estimate is not None and not np.all(np.isfinite(estimate[:2])):
            estimate = None
        vp_hat = np.zeros(2) if estimate is None or not np.all(np.isfinite(estimate[2:])) else estimate[2:].copy()
        v_t = vp_hat if self.feedforward else np.zeros(2)
        if ir_depth is not None and not (math.isfinite(ir_depth) and ir_depth > 0.05):
            ir_depth = None

        remembered = None
        if feature is None and target_position is not None:
            remembered = np.asarray(target_position, dtype=float).reshape(-1)[:2]
            remembered = remembered if np.all(np.isfinite(remembered)) else None
        self._update_mode(feature, estimate, remembered)
        # A detection missed for less than lost_after_ticks: use the held feature, propagated
        # through the interaction matrix with our own last twist (below), not a jump to PBVS.
        measured = feature
        if feature is None and self._missed_ticks < self.lost_after_ticks:
            feature = self._held_feature

        depth, depth_source = self._depth(measured, feature, estimate, vp_hat, dt, ir_depth)

        translation = np.zeros(2)
        if goal_xy is not None:
            goal = np.asarray(goal_xy, dtype=float).reshape(2)
            translation = self.position_gain * goal
            if self.translation_feedforward:
                translation = translation + feedforward_weight(velocity_covariance, self.feedforward_velocity_std) * v_t
            translation = saturate_norm(translation, self.max_speed)

        f = self.camera.fx
        gain = self.gain(0.0)
        if self.mode == "ibvs" and feature is not None:
            twist, gain = self._ibvs_twist(feature, depth, v_t, dt)
        else:
            if self.mode == "hybrid" and feature is not None:
                gain = self._gain(np.array([feature[0] / f]), dt)
                yaw_rate = self._ibvs_yaw_rate(feature, depth, translation, v_t, gain)
            elif self.mode in ("ibvs", "hybrid", "pbvs"):
                yaw_rate = self._pbvs_yaw_rate(feature, estimate, depth, translation, v_t, remembered)
            else:
                yaw_rate = self._search_yaw_rate()
            yaw_rate = float(np.clip(yaw_rate, -self.max_yaw_rate, self.max_yaw_rate))
            twist = np.array([translation[0], translation[1], yaw_rate])

        if measured_yaw_rate is not None and not math.isfinite(measured_yaw_rate):
            measured_yaw_rate = None
        if self._survey_left > 0.0 or self._survey_best is not None:
            turned = self._turned_since_last(measured_yaw_rate, dt) if self.survey_turn == "odometry" else None
            survey_rate = self._survey_yaw_rate(measured, estimate, dt, turned)
            if survey_rate is not None:
                twist = np.array([twist[0], twist[1], survey_rate])
        self._last_measured_yaw_rate = measured_yaw_rate
        self._held_feature = None if feature is None else self._propagate(feature, depth, twist, v_t, dt)
        if self._last_bearing is not None:  # a static target seen from a turning robot
            self._last_bearing = float(wrap_angle(self._last_bearing - twist[2] * dt))
        self._last_twist = twist

        error_u = error_v = error_px = math.nan
        vp_image = np.full(2, math.nan)
        if measured is not None:
            error_u, error_v = measured[0], measured[1] - f * self.desired_y
            error_px = math.hypot(error_u, error_v) if self.mode == "ibvs" else abs(error_u)
            vp_image = f * feature_velocity_of_target(
                measured[0] / f, measured[1] / f, depth, self.camera.mount_x, vp_hat
            )
        return ServoOutput(
            twist, self.mode, error_u, error_v, error_px, depth, depth_source, gain, vp_hat, vp_image, self.feedforward
        )

    def _gain(self, error_normalised: np.ndarray, dt: float) -> float:
        """lambda(||e||_inf), never past deadbeat (lambda dt <= 1) if ticks stretch."""
        return min(self.gain(float(np.max(np.abs(error_normalised)))), 1.0 / dt)

    def _ibvs_twist(self, feature, depth, v_t, dt):
        """Eq. 2: -lambda L_r^+ (s - s_d) + [v_p_hat; 0], saturated (translation norm, yaw rate)."""
        f = self.camera.fx
        x, y = feature[0] / f, feature[1] / f
        error = np.array([x, y - self.desired_y])
        gain = self._gain(error, dt)
        L = robot_interaction_matrix(x, y, depth, self.camera.mount_x)
        twist = -gain * (np.linalg.pinv(L) @ error) + np.r_[v_t, 0.0]
        twist[:2] = saturate_norm(twist[:2], self.max_speed)
        twist[2] = float(np.clip(twist[2], -self.max_yaw_rate, self.max_yaw_rate))
        return twist, gain

    def _propagate(self, feature, depth, twist, v_t, dt):
        """Feature expected next tick: s + L_r(s, Z) @ (twist - [v_t; 0]) * dt."""
        f = self.camera.fx
        x, y = feature[0] / f, feature[1] / f
        rate = robot_interaction_matrix(x, y, depth, self.camera.mount_x) @ (twist - np.r_[v_t, 0.0])
        x_next, y_next = x + rate[0] * dt, y + rate[1] * dt
        radius = tuple(feature[2:])
        if radius and depth > 0.05:  # the apparent size follows the depth rate
            z_rate = -(twist[0] - v_t[0]) - twist[2] * x * depth
            radius = (feature[2] * depth / max(depth + z_rate * dt, 0.05),) + radius[1:]
        return (f * x_next, f * y_next) + radius

    def _ibvs_yaw_rate(self, feature, depth, translation, v_t, gain) -> float:
        """Hybrid rotation: wz with x_dot = -lambda x, translation known, target motion fed forward."""
        f = self.camera.fx
        x, y = feature[0] / f, feature[1] / f
        row = robot_interaction_matrix(x, y, depth, self.camera.mount_x)[0]
        known = row[0] * (translation[0] - v_t[0]) + row[1] * (translation[1] - v_t[1])
        return (-gain * x - known) / row[2]

    def _pbvs_yaw_rate(self, feature, estimate, depth, translation, v_t, remembered=None) -> float:
        """Turn to the target bearing (the tracker's remembered target, then the estimator, then the
        feature, then the memory), the bearing rate of our translation and of the target's motion compensated."""
        point = None
        if remembered is not None:
            point = remembered
        elif estimate is not None:
            point = estimate[:2]
        elif feature is not None:
            x = feature[0] / self.camera.fx
            point = np.array([self.camera.mount_x + depth, -x * depth])
        if point is None:
            if self._last_bearing is not None and self._ticks_since_known < self.memory_ticks:
                return self.bearing_gain * self._last_bearing  # remembered, turned with us since
            return 0.0
        px, py = float(point[0]), float(point[1])
        bearing = math.atan2(py, px)
        r2 = max(px * px + py * py, 0.25)
        drift = (px * (v_t[1] - translation[1]) - py * (v_t[0] - translation[0])) / r2
        return self.bearing_gain * bearing + drift

    def _turned_since_last(self, measured_yaw_rate: float | None, dt: float) -> float:
        """The robot's turn (rad) since the last tick: the odometry's yaw rate, the trapezoid of the
        last tick's and this one's; without it, the last command's rate times dt."""
        if measured_yaw_rate is None:
            return float(self._last_twist[2]) * dt
        last = self._last_measured_yaw_rate
        return 0.5 * ((measured_yaw_rate if last is None else last) + measured_yaw_rate) * dt

    def _survey_yaw_rate(self, measured, estimate, dt: float, turned: float | None) -> float | None:
        """The initial survey's turn rate (``initial_survey``, choice beyond the paper; docs/algorithms.md D),
        or None once the survey faces its target (the laws' rate, from this tick on).

        The paper's robot scans its surroundings with its IR and camera on a servo motor (§3.1); ours
        has a body-fixed 90 deg camera that the laws keep on the followed target, so a target behind
        the robot at the start is never seen. The survey turns the robot once round at
        ``max_yaw_rate`` (the translation follows its goal meanwhile), keeps the bearing of the
        target of largest 1/d^2 (§4.2's preference, the tracker's own rule) that the estimate
        showed while the camera had it, then turns to face it; then the laws take over.

        The held bearing is in base_link, so it turns as the robot turns:
        - ``turned`` None (``survey_turn`` 'command'): by this tick's command times dt, as if the
          robot turned as commanded;
        - else (``survey_turn`` 'odometry', the default since 2026-12-24 late): by ``turned``, the robot's
          own turn since the last tick (:meth:`_turned_since_last`).

        Measured (docs/algorithms.md D "Initial survey"): the command's count misses the robot's lag
        and overshoot. A robot of an outside scenario with two static targets (seed 1) ended 65° off
        the target it had chosen, 2.2 m away and outside the camera, and followed the other target,
        4.8 m away. The odometry's count ended 8° off (0.1 rad stops the turn), but then every robot faces its
        nearest target: the default scenario's red target was followed to the end on 3 of its 13
        runs (7 with the command's count), and the default seeds 1 and 3 converged at 60.00 and
        55.50 s (24.50 and 20.20 s). The command's error scatters the robots' first views over the
        targets, and the split owed to it. The target assignment (docs/algorithms.md C.6) now weighs
        who else goes where: with it the odometry's count converges default seeds 1-10 at 18.30-35.30 s
        (seed 1 20.00 s, 43.05 s by the command's), and with local_interaction's step aside no run of
        C.6's 35 has a contact, so it is the default (C.6 "The survey's count").
        """
        if self._survey_left > 0.0:
            rate = self.max_yaw_rate
            if self._survey_best is not None:  # held in base_link: the robot turns under it
                bearing, score = self._survey_best
                self._survey_best = (float(wrap_angle(bearing - (rate * dt if turned is None else turned))), score)
            if measured is not None and estimate is not None:
                distance_sq = float(estimate[0] ** 2 + estimate[1] ** 2)
                score = 1.0 / max(distance_sq, 1e-6)
                if self._survey_best is None or score > self._survey_best[1]:
                    self._survey_best = (math.atan2(estimate[1], estimate[0]), score)
            self._survey_left -= rate * dt  # the turn's length is commanded: a robot that cannot turn still stops
            return rate
        assert self._survey_best is not None
        bearing, score = self._survey_best
        if turned is None:
            rate = float(np.clip(self.bearing_gain * bearing, -self.max_yaw_rate, self.max_yaw_rate))
            bearing = float(wrap_angle(bearing - rate * dt))
            self._survey_best = None if abs(bearing) < 0.1 else (bearing, score)
            return rate
        bearing = float(wrap_angle(bearing - turned))
        if abs(bearing) < 0.1:
            self._survey_best = None
            return None
        self._survey_best = (bearing, score)
        return float(np.clip(self.bearing_gain * bearing, -self.max_yaw_rate, self.max_yaw_rate))

    def _search_yaw_rate(self) -> float:
        side = 1.0 if self._last_bearing is None or self._last_bearing >= 0.0 else -1.0
        return side * self.search_yaw_rate

    def _feature_bearing(self, feature, depth) -> float:
        """Bearing from the robot centre of the point on the feature's ray at ``depth``."""
        x = feature[0] / self.camera.fx
        return math.atan2(-x * depth, self.camera.mount_x + depth)

    def _depth(self, measured, feature, estimate, vp_hat, dt, ir_depth) -> tuple[float, str]:
        """Z_hat by the DepthObserver: IR range, else apparent size, else the estimate, else
        prediction alone; ``default_depth`` when nothing was ever known."""
        size_depth: float | None = None
        size_radius: float | None = None
        if measured is not None and len(measured) > 2 and measured[2] > 0.5:
            size_radius = measured[2]
            size_depth = self.camera.fx * self.target_radius / size_radius
        estimate_depth = None
        if estimate is not None and estimate[0] - self.camera.mount_x > 0.05:
            estimate_depth = float(estimate[0] - self.camera.mount_x)
        x = feature[0] / self.camera.fx if feature is not None else None
        depth, source = self.depth_observer.step(
            dt,
            self._last_twist,
            vp_hat,
            x,
            ir_depth if measured is not None else None,
            size_depth,
            size_radius,
            estimate_depth,
        )
        if depth is None:
            return self.default_depth, "default"
        return depth, source

    # -- mode switching ------------------------------------------------------------------

    def _update_mode(self, feature, estimate, remembered=None) -> None:
        if feature is not None:
            self._missed_ticks = 0
            border = distance_to_image_border(feature[0], feature[1], self.camera)
            if self._feature_inside and border < self.margin_enter_px:
                self._feature_inside = False
            elif not self._feature_inside and border > self.margin_exit_px:
                self._feature_inside = True
            depth = self.depth_observer.depth if self.depth_observer.depth is not None else self.default_depth
            if len(feature) > 2 and feature[2] > 0.5:
                depth = self.camera.fx * self.target_radius / feature[2]
            self._last_bearing = self._feature_bearing(feature, depth)
        else:
            self._missed_ticks += 1
        if estimate is not None:
            self._last_bearing = math.atan2(estimate[1], estimate[0])
        if remembered is not None:
            self._last_bearing = math.atan2(remembered[1], remembered[0])
        if feature is not None or estimate is not None or remembered is not None:
            self._ticks_since_known = 0
        else:
            self._ticks_since_known += 1

        seen = self._missed_ticks < self.lost_after_ticks
        remembered_bearing = self._last_bearing is not None and self._ticks_since_known < self.memory_ticks
        if seen and self._feature_inside and self.strategy != "pbvs":
            wanted = self.strategy  # 'hybrid' or 'ibvs'
        elif seen or estimate is not None or remembered_bearing:
            wanted = "pbvs"
        else:
            wanted = "search"

        self._ticks_in_mode += 1
        if wanted != self.mode and self._ticks_in_mode >= self.min_dwell_ticks:
            self.mode = wanted
            self._ticks_in_mode = 0
            self.switch_count += 1

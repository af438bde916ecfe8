"""Hybrid visual servoing: PBVS translation to the swarm goal, IBVS rotation on the target.

ALGORITHMS.md D (paper §5, eq. 2; Chaumette & Hutchinson point-feature interaction matrix).
This is the first form, *without* the target-velocity feed-forward of eq. 2 (``v_p_hat``); the
place it goes is :meth:`HybridServo._target_feature_motion`.

Camera (choice, DESIGN.md §3 / config ``camera``): optical axis along robot x, camera centre at
(mount_x, 0, mount_z) in base_link, optical frame X right = -y_robot, Y down = -z_robot,
Z forward = x_robot. A feature is (u, v) pixels about the principal point (u right, v down,
as in the image) and an apparent radius fx R / Z in pixels (core.vision); normalised
coordinates are x = u / fx, y = v / fx with fx = (width / 2) / tan(hfov / 2) (core.camera_render).

Robot twist -> camera twist: the camera centre moves with (vx, vy + mount_x wz, 0) and turns
with (0, 0, wz) in base_link, i.e. in the optical frame v_c = (-(vy + a wz), 0, vx),
w_c = (0, -wz, 0). Hence the robot interaction matrix of a point (L_6 @ T):

    d/dt [x]   [x/Z  1/Z  1 + x^2 + a/Z] [vx]
         [y] = [y/Z   0        x y     ] [vy]
                                         [wz]

Because the camera is above the target centre (mount_z > target height) y != 0 and the second
row sees range, but range is left to PBVS here (ALGORITHMS D, "or use PBVS for the range").
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

MODES = ("hybrid", "pbvs", "search")


@dataclass(frozen=True)
class CameraMount:
    """Pinhole intrinsics and mounting of the robot's camera (config ``camera``).

    Same conventions and attribute names as ``camera_render.PinholeCamera`` (fx = fy,
    principal point (width / 2, height / 2), pixel centres at integer coordinates), which can be
    passed instead; this small copy keeps OpenCV out of the servo's process.
    """

    width: int = 160
    height: int = 120
    hfov: float = math.pi / 2.0
    mount_x: float = 0.15  # ahead of the robot centre, m
    mount_z: float = 0.30  # above the floor, m

    @property
    def fx(self) -> float:
        return (self.width / 2.0) / math.tan(self.hfov / 2.0)

    @property
    def cx(self) -> float:
        return self.width / 2.0

    @property
    def cy(self) -> float:
        return self.height / 2.0

    @classmethod
    def from_config(cls, camera: dict) -> CameraMount:
        return cls(
            width=int(camera.get("width", 160)),
            height=int(camera.get("height", 120)),
            hfov=float(camera.get("hfov", math.pi / 2.0)),
            mount_x=float(camera.get("mount_x", 0.15)),
            mount_z=float(camera.get("mount_z", 0.30)),
        )


def distance_to_image_border(u_px: float, v_px: float, camera) -> float:
    """Pixels from a feature (about the principal point) to the nearest image edge (< 0: outside).

    Pixel centres sit at integer coordinates, so the image spans -0.5 .. width - 0.5.
    """
    column, row = camera.cx + u_px, camera.cy + v_px
    return min(column + 0.5, camera.width - 0.5 - column, row + 0.5, camera.height - 0.5 - row)


def point_interaction_matrix(x: float, y: float, depth: float) -> np.ndarray:
    """L (2x6) of a point feature for the camera twist (vx, vy, vz, wx, wy, wz) (ALGORITHMS D)."""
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


def project_point(point_robot: np.ndarray, camera: CameraMount) -> tuple[float, float, float]:
    """Normalised image coordinates (x, y) and camera depth Z of a base_link point (Z <= 0: behind)."""
    px, py, pz = np.asarray(point_robot, dtype=float).reshape(3)
    depth = px - camera.mount_x
    if depth <= 1e-9:
        return math.nan, math.nan, depth
    return -py / depth, (camera.mount_z - pz) / depth, depth


def feature_from_point(point_robot: np.ndarray, camera: CameraMount, target_radius: float):
    """(u_px, v_px, radius_px) a camera would report for a target centred at ``point_robot``.

    None when the point is behind the camera or its centre falls outside the image. (Used by
    the tests; the camera node measures features from pixels.)
    """
    x, y, depth = project_point(point_robot, camera)
    if not depth > 1e-9:
        return None
    u, v = camera.fx * x, camera.fx * y
    if distance_to_image_border(u, v, camera) < 0.0:
        return None
    return u, v, camera.fx * target_radius / depth


def wrap_angle(angle: float) -> float:
    """Angle wrapped to [-pi, pi)."""
    return (angle + math.pi) % (2.0 * math.pi) - math.pi


def saturate_norm(vector: np.ndarray, limit: float) -> np.ndarray:
    """Scale ``vector`` down to norm ``limit`` if it is longer (keeps its direction)."""
    norm = float(np.linalg.norm(vector))
    return vector if norm <= limit else vector * (limit / norm)


class HybridServo:
    """Hybrid IBVS/PBVS controller of one robot (ALGORITHMS D, paper §5, Algorithm 1).

    - Translation (every mode): PBVS towards the swarm goal r_ti from the local interaction,
      ``v = sat_vmax(position_gain * r_ti)`` (ALGORITHMS B, r_i = 0 in the robot frame).
    - 'hybrid': the target's feature is in the image away from the border; wz by IBVS on
      s = x, s_d = 0: x_dot = L_x . (vx, vy, wz) with the translation treated as known motion,
      so wz = (-lambda x - L_x[vx, vy] . v) / L_x[wz] (the pseudo-inverse of the wz column).
    - 'pbvs': feature lost or at the margin: wz turns towards the predicted target bearing from
      the estimator, else the feature's, else (for ``memory_ticks``) the last known bearing
      turned back by the robot's own rotation since: ``wz = sat(bearing_gain * bearing)``.
    - 'search': nothing known: turn in place at ``search_yaw_rate`` (towards the side the target
      was last seen), translation still follows the goal.

    Switching (choice): the feature counts as *inside* after its distance to the image border
    exceeds ``margin_exit_px`` and as *at the margin* once it drops below ``margin_enter_px``
    (a hysteresis band); it counts as lost only after ``lost_after_ticks`` ticks without a
    detection (meanwhile the last feature, propagated through L_r with the robot's own twist,
    stands in for it); and a mode is kept at least ``min_dwell_ticks`` ticks. If 'hybrid' is
    kept by the dwell after the feature is lost, the rotation uses the PBVS law.
    """

    def __init__(
        self,
        camera: CameraMount | None = None,
        position_gain: float = 1.0,  # 1/s, ALGORITHMS B (choice)
        max_speed: float = 0.5,  # m/s; leaves wheel speed for turning (0.8 m/s is the limit)
        ibvs_gain: float = 2.5,  # lambda, 1/s; lambda * dt = 0.125 at 20 Hz
        bearing_gain: float = 2.5,  # 1/s; = ibvs_gain: both laws agree near the image centre
        max_yaw_rate: float = 2.0,  # rad/s
        search_yaw_rate: float = 0.8,  # rad/s
        margin_enter_px: float = 8.0,
        margin_exit_px: float = 20.0,
        min_dwell_ticks: int = 5,
        lost_after_ticks: int = 3,
        memory_ticks: int = 40,  # how long a remembered bearing still counts as known (2 s)
        target_radius: float = 0.15,  # m, for depth from apparent size
        default_depth: float = 2.0,  # m, when nothing better is known
    ) -> None:
        if margin_exit_px < margin_enter_px:
            raise ValueError("margin_exit_px must be >= margin_enter_px (hysteresis)")
        self.camera = camera if camera is not None else CameraMount()
        self.position_gain = float(position_gain)
        self.max_speed = float(max_speed)
        self.ibvs_gain = float(ibvs_gain)
        self.bearing_gain = float(bearing_gain)
        self.max_yaw_rate = float(max_yaw_rate)
        self.search_yaw_rate = float(search_yaw_rate)
        self.margin_enter_px = float(margin_enter_px)
        self.margin_exit_px = float(margin_exit_px)
        self.min_dwell_ticks = int(min_dwell_ticks)
        self.lost_after_ticks = int(lost_after_ticks)
        self.memory_ticks = int(memory_ticks)
        self.target_radius = float(target_radius)
        self.default_depth = float(default_depth)
        self.reset()

    def reset(self) -> None:
        self.mode = "search"
        self._ticks_in_mode = self.min_dwell_ticks  # the first decision is free
        self._missed_ticks = self.lost_after_ticks  # nothing seen yet
        self._feature_inside = False
        self._last_bearing = None  # rad, robot frame, of the last feature or estimate
        self._ticks_since_known = self.memory_ticks  # since the last feature or estimate
        self._last_depth = None
        self._held_feature = None  # (u, v, radius) predicted for this tick
        self.switch_count = 0

    # -- the control law -------------------------------------------------------------------

    def step(self, goal_xy, feature, target_estimate, dt: float):
        """One control tick.

        goal_xy: r_ti in base_link (m) or None; feature: (u_px, v_px, radius_px) of the tracked
        target or None; target_estimate: (x, y, vx, vy) in base_link or None; dt: tick (s).
        Returns (twist (vx, vy, wz), mode, feature error u - u_d in pixels, NaN without feature).
        """
        if not dt > 0.0:
            raise ValueError(f"dt must be positive, got {dt}")
        feature = None if feature is None else tuple(float(c) for c in feature)
        if feature is not None and not all(math.isfinite(c) for c in feature[:2]):
            feature = None
        estimate = None if target_estimate is None else np.asarray(target_estimate, dtype=float).reshape(4)
        if estimate is not None and not np.all(np.isfinite(estimate[:2])):
            estimate = None

        self._update_mode(feature, estimate)
        # A detection missed for less than lost_after_ticks: use the held feature, propagated
        # through the interaction matrix with our own last twist (below), not a jump to PBVS.
        measured = feature
        if feature is None and self._missed_ticks < self.lost_after_ticks:
            feature = self._held_feature

        translation = np.zeros(2)
        if goal_xy is not None:
            goal = np.asarray(goal_xy, dtype=float).reshape(2)
            translation = saturate_norm(self.position_gain * goal, self.max_speed)

        depth = self._depth(feature, estimate)
        if self.mode == "hybrid" and feature is not None:
            yaw_rate = self._ibvs_yaw_rate(feature, depth, translation, estimate, dt)
        elif self.mode in ("hybrid", "pbvs"):
            yaw_rate = self._pbvs_yaw_rate(feature, estimate, depth)
        else:
            yaw_rate = self._search_yaw_rate()
        yaw_rate = float(np.clip(yaw_rate, -self.max_yaw_rate, self.max_yaw_rate))
        twist = np.array([translation[0], translation[1], yaw_rate])

        self._held_feature = None if feature is None else self._propagate(feature, depth, twist, dt)
        if self._last_bearing is not None:  # a static target seen from a turning robot
            self._last_bearing = float(wrap_angle(self._last_bearing - yaw_rate * dt))
        error_px = measured[0] if measured is not None else math.nan
        return twist, self.mode, error_px

    def _propagate(self, feature, depth, twist, dt):
        """Feature expected next tick if the target is static: s + L_r(s, Z) @ twist * dt."""
        f = self.camera.fx
        x, y = feature[0] / f, feature[1] / f
        rate = robot_interaction_matrix(x, y, depth, self.camera.mount_x) @ twist
        x_next, y_next = x + rate[0] * dt, y + rate[1] * dt
        return (f * x_next, f * y_next) + tuple(feature[2:])

    def _ibvs_yaw_rate(self, feature, depth, translation, estimate, dt) -> float:
        """IBVS (ALGORITHMS D, eq. 2 without v_p): wz that makes x_dot = -lambda x."""
        f = self.camera.fx
        x, y = feature[0] / f, feature[1] / f
        row = robot_interaction_matrix(x, y, depth, self.camera.mount_x)[0]
        known = row[0] * translation[0] + row[1] * translation[1]  # PBVS motion, not ours to undo
        known += self._target_feature_motion(x, y, depth, estimate)
        gain = min(self.ibvs_gain, 1.0 / dt)  # never past deadbeat if ticks stretch
        return (-gain * x - known) / row[2]

    def _target_feature_motion(self, x, y, depth, estimate) -> float:
        """x_dot caused by the target's own motion: zero in this first form.

        Place of the eq. 2 feed-forward (a later issue): with the target velocity v_t in
        base_link axes from the estimator, a moving point seen from a moving camera is a static
        point seen from a camera moving at (v - v_t), i.e. -L_x[vx, vy] . v_t.
        """
        return 0.0

    def _pbvs_yaw_rate(self, feature, estimate, depth) -> float:
        """Turn towards the target bearing: estimator first, then the feature, then the memory."""
        bearing = None
        if estimate is not None:
            bearing = math.atan2(estimate[1], estimate[0])
        elif feature is not None:
            bearing = self._feature_bearing(feature, depth)
        elif self._last_bearing is not None and self._ticks_since_known < self.memory_ticks:
            bearing = self._last_bearing  # remembered, turned with our own rotation since
        if bearing is None:
            return 0.0
        return self.bearing_gain * bearing

    def _search_yaw_rate(self) -> float:
        side = 1.0 if self._last_bearing is None or self._last_bearing >= 0.0 else -1.0
        return side * self.search_yaw_rate

    def _feature_bearing(self, feature, depth) -> float:
        """Bearing from the robot centre of the point on the feature's ray at ``depth``."""
        x = feature[0] / self.camera.fx
        return math.atan2(-x * depth, self.camera.mount_x + depth)

    def _depth(self, feature, estimate) -> float:
        """Camera depth Z of the target: estimator (IR range), apparent size, memory, default."""
        depth = None
        if estimate is not None and estimate[0] - self.camera.mount_x > 0.05:
            depth = float(estimate[0] - self.camera.mount_x)
        elif feature is not None and len(feature) > 2 and feature[2] > 0.5:
            depth = self.camera.fx * self.target_radius / feature[2]
        elif self._last_depth is not None:
            depth = self._last_depth
        if depth is None:
            return self.default_depth
        self._last_depth = depth = max(depth, 0.05)
        return depth

    # -- mode switching ------------------------------------------------------------------

    def _update_mode(self, feature, estimate) -> None:
        if feature is not None:
            self._missed_ticks = 0
            border = distance_to_image_border(feature[0], feature[1], self.camera)
            if self._feature_inside and border < self.margin_enter_px:
                self._feature_inside = False
            elif not self._feature_inside and border > self.margin_exit_px:
                self._feature_inside = True
            self._last_bearing = self._feature_bearing(feature, self._depth(feature, estimate))
        else:
            self._missed_ticks += 1
        if estimate is not None:
            self._last_bearing = math.atan2(estimate[1], estimate[0])
        if feature is not None or estimate is not None:
            self._ticks_since_known = 0
        else:
            self._ticks_since_known += 1

        seen = self._missed_ticks < self.lost_after_ticks
        remembered = self._last_bearing is not None and self._ticks_since_known < self.memory_ticks
        if seen and self._feature_inside:
            wanted = "hybrid"
        elif seen or estimate is not None or remembered:
            wanted = "pbvs"
        else:
            wanted = "search"

        self._ticks_in_mode += 1
        if wanted != self.mode and self._ticks_in_mode >= self.min_dwell_ticks:
            self.mode = wanted
            self._ticks_in_mode = 0
            self.switch_count += 1

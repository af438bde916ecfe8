"""The pinhole camera model of the robots' camera: intrinsics, mounting and projection.

docs/algorithms.md A.5 and D (paper §5); conventions fixed in docs/architecture.md §3 and
published as sensor_msgs/CameraInfo. One model for everything that needs it: the renderer
(core.camera_render), the detector (core.vision), the servo (core.servo), the camera and servo
nodes and the report's ground-truth features. numpy and math only (no OpenCV), so the servo's
process does not load cv2.

- Level pinhole camera, optical axis along robot +x, mounted ``mount_x`` ahead of the robot
  centre at height ``mount_z`` (above the target centres, so the image y row of the interaction
  matrix does not vanish, docs/algorithms.md D).
- Optical frame: X right (= -y_robot), Y down (= -z_robot), Z forward (= x_robot).
- Square pixels: fx = fy = (width / 2) / tan(hfov / 2); principal point cx = width / 2,
  cy = height / 2 (choice). Pixel coordinates follow OpenCV / ROS: the pixel in column c, row r
  has its centre at (u, v) = (c, r), so the principal point lies half a pixel right of and below
  the geometric image centre ((width - 1) / 2, (height - 1) / 2) and the left half-FOV is half a
  pixel wider than the right one. K and P carry exactly this, so any ROS consumer agrees.
- u = cx + fx X / Z, v = cy + fy Y / Z. A *feature* (core.vision, core.servo) is (u - cx, v - cy):
  pixels about the principal point; normalised coordinates x = (u - cx) / fx, y = (v - cy) / fy.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np


class Intrinsics(Protocol):
    """What detection and the feature geometry need: focal lengths and principal point (pixels)."""

    @property
    def fx(self) -> float: ...
    @property
    def fy(self) -> float: ...
    @property
    def cx(self) -> float: ...
    @property
    def cy(self) -> float: ...


class MountedCamera(Intrinsics, Protocol):
    """Intrinsics plus image size and mounting (PinholeCamera, CameraIntrinsics)."""

    @property
    def width(self) -> int: ...
    @property
    def height(self) -> int: ...
    @property
    def mount_x(self) -> float: ...
    @property
    def mount_z(self) -> float: ...


@dataclass(frozen=True)
class PinholeCamera:
    """Level pinhole camera on a robot (conventions in the module docstring).

    Attributes
    ----------
    width, height : image size, pixels
    hfov : horizontal field of view, rad
    mount_x : camera centre ahead of the robot centre, m
    mount_z : camera centre above the floor, m
    max_range : the renderer draws nothing at a greater depth, m
    near : the renderer's near clipping plane, m
    """

    width: int = 160
    height: int = 120
    hfov: float = math.pi / 2.0
    mount_x: float = 0.15
    mount_z: float = 0.30
    max_range: float = 6.0
    near: float = 0.01

    @classmethod
    def from_config(cls, config: Mapping[str, Any]) -> PinholeCamera:
        """From the scenario's ``camera:`` section; keys it does not know (pixel_noise_std) are ignored."""
        ints = ("width", "height")
        floats = ("hfov", "mount_x", "mount_z", "max_range", "near")
        kwargs: dict[str, Any] = {name: int(config[name]) for name in ints if name in config}
        kwargs.update({name: float(config[name]) for name in floats if name in config})
        return cls(**kwargs)

    @classmethod
    def from_focal_length(
        cls, width: int, height: int, fx: float, mount_x: float = 0.15, mount_z: float = 0.30
    ) -> PinholeCamera:
        """From an image size and focal length (CameraInfo.k[0]): hfov = 2 atan(width / 2 / fx)."""
        return cls(int(width), int(height), 2.0 * math.atan(width / 2.0 / fx), mount_x, mount_z)

    def with_max_range(self, max_range: float) -> PinholeCamera:
        """The same camera drawing up to ``max_range``."""
        return PinholeCamera(self.width, self.height, self.hfov, self.mount_x, self.mount_z, max_range, self.near)

    @property
    def fx(self) -> float:
        return (self.width / 2.0) / math.tan(self.hfov / 2.0)

    @property
    def fy(self) -> float:
        return self.fx

    @property
    def cx(self) -> float:
        return self.width / 2.0

    @property
    def cy(self) -> float:
        return self.height / 2.0

    @property
    def K(self) -> tuple[float, ...]:
        """CameraInfo.k: 3x3 intrinsic matrix, row-major."""
        return (self.fx, 0.0, self.cx, 0.0, self.fy, self.cy, 0.0, 0.0, 1.0)

    @property
    def P(self) -> tuple[float, ...]:
        """CameraInfo.p: 3x4 projection matrix, row-major (monocular: no translation)."""
        return (self.fx, 0.0, self.cx, 0.0, 0.0, self.fy, self.cy, 0.0, 0.0, 0.0, 1.0, 0.0)

    @property
    def R(self) -> tuple[float, ...]:
        """CameraInfo.r: identity (monocular)."""
        return (1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0)

    @property
    def D(self) -> tuple[float, ...]:
        """CameraInfo.d for distortion_model "plumb_bob": no distortion."""
        return (0.0, 0.0, 0.0, 0.0, 0.0)

    def robot_to_optical(self, points_robot: np.ndarray) -> np.ndarray:
        """Points (n, 3) in the robot frame (x fwd, y left, z up from the floor) -> optical frame (n, 3)."""
        p = np.asarray(points_robot, dtype=float).reshape(-1, 3)
        return np.column_stack([-p[:, 1], self.mount_z - p[:, 2], p[:, 0] - self.mount_x])

    def project(self, points_robot: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Pixel coordinates u, v (n,) and depth Z (n,) of robot-frame points (n, 3); u, v are nan where Z <= 0."""
        q = self.robot_to_optical(points_robot)
        z = q[:, 2]
        with np.errstate(divide="ignore", invalid="ignore"):
            u = np.where(z > 0.0, self.cx + self.fx * q[:, 0] / z, np.nan)
            v = np.where(z > 0.0, self.cy + self.fy * q[:, 1] / z, np.nan)
        return u, v, z


@dataclass(frozen=True)
class CameraIntrinsics:
    """Intrinsics as a CameraInfo gives them (fx, fy, cx, cy), with the image size and mounting.

    What the camera node hands to core.vision; a :class:`PinholeCamera` serves as well.
    """

    fx: float
    fy: float
    cx: float
    cy: float
    width: int = 0
    height: int = 0
    mount_x: float = 0.15
    mount_z: float = 0.30

    @classmethod
    def from_camera_info(
        cls, k: Sequence[float], width: int = 0, height: int = 0, mount_x: float = 0.15, mount_z: float = 0.30
    ) -> CameraIntrinsics:
        """From sensor_msgs/CameraInfo.k (3x3 row-major), its image size and the mounting."""
        return cls(float(k[0]), float(k[4]), float(k[2]), float(k[5]), int(width), int(height), mount_x, mount_z)


# --------------------------------------------------------------------------- feature geometry


def distance_to_image_border(u_px: float, v_px: float, camera: MountedCamera) -> float:
    """Pixels from a feature (about the principal point) to the nearest image edge (< 0: outside).

    Pixel centres sit at integer coordinates, so the image spans -0.5 .. width - 0.5.
    """
    column, row = camera.cx + u_px, camera.cy + v_px
    return min(column + 0.5, camera.width - 0.5 - column, row + 0.5, camera.height - 0.5 - row)


def project_point(point_robot: np.ndarray, camera: MountedCamera) -> tuple[float, float, float]:
    """Normalised image coordinates (x, y) and camera depth Z of a base_link point (3,) (Z <= 0: behind)."""
    px, py, pz = np.asarray(point_robot, dtype=float).reshape(3)
    depth = float(px - camera.mount_x)
    if depth <= 1e-9:
        return math.nan, math.nan, depth
    return float(-py / depth), float((camera.mount_z - pz) / depth), depth


def feature_from_point(
    point_robot: np.ndarray, camera: MountedCamera, target_radius: float
) -> tuple[float, float, float] | None:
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


def project_floor_points(points_xy: np.ndarray, height: np.ndarray, camera: MountedCamera) -> np.ndarray:
    """Features (..., 2) in pixels about the principal point of base_link points (..., 2) at
    ``height`` above the floor: (-fx y / Z, fx (mount_z - h) / Z), Z = x - mount_x; NaN where
    Z <= 5 cm (behind or at the camera)."""
    depth = points_xy[..., 0] - camera.mount_x
    z = np.where(depth > 0.05, depth, np.nan)
    return np.stack([-camera.fx * points_xy[..., 1] / z, camera.fx * (camera.mount_z - height) / z], axis=-1)

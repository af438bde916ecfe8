"""Planar geometry shared by the whole package: angle wrap, 2-D rotations, yaw of a quaternion.

docs/architecture.md §3 (frames: REP-103, x forward, y left, yaw counter-clockwise about z).
Each formula is written once here; the world model, the filters, the servo, the observation
function, the ROS conversions and the report all call these (numpy only, no ROS).
"""

from __future__ import annotations

import math
from typing import Any, Protocol, overload

import numpy as np
from numpy.typing import ArrayLike

TWO_PI = 2.0 * np.pi


@overload
def wrap_angle(angle: float) -> float: ...
@overload
def wrap_angle(angle: np.ndarray) -> np.ndarray: ...
@overload
def wrap_angle(angle: ArrayLike) -> Any: ...
def wrap_angle(angle: ArrayLike) -> Any:
    """Angle(s) wrapped to [-pi, pi) by ``(a + pi) mod 2 pi - pi``.

    Parameters
    ----------
    angle : float or array (...,), rad

    Returns
    -------
    numpy float64 (a float) for a scalar, else an array of the input's shape.
    """
    return (np.asarray(angle, dtype=float) + np.pi) % TWO_PI - np.pi


def wrap_angle_unit_circle(angle: ArrayLike) -> np.ndarray:
    """Angle(s) wrapped to (-pi, pi] through the unit circle: ``arg(exp(i a))`` = atan2(sin a, cos a).

    Differs from :func:`wrap_angle` at +-pi and in the last bits; A.5 (core.observation.targets)
    feeds its result to sin / cos and keeps this form so lockstep results stay bit-identical.
    """
    return np.angle(np.exp(1j * np.asarray(angle, dtype=float)))


def rotation(theta: float) -> np.ndarray:
    """R(theta) (2, 2): body -> world for a body turned by theta (counter-clockwise)."""
    c, s = math.cos(theta), math.sin(theta)
    return np.array([[c, -s], [s, c]])


def rotation_derivative(theta: float) -> np.ndarray:
    """dR(theta)/dtheta (2, 2)."""
    c, s = math.cos(theta), math.sin(theta)
    return np.array([[-s, -c], [c, -s]])


def rotations(theta: ArrayLike) -> np.ndarray:
    """R(theta) for each angle: (N,) -> (N, 2, 2), body -> world."""
    return rotations_from_cos_sin(np.cos(theta), np.sin(theta))


def rotations_from_cos_sin(c: np.ndarray, s: np.ndarray) -> np.ndarray:
    """:func:`rotations` of the angles whose cos and sin are c and s (N,): (N, 2, 2), for a caller
    that has them already (core.world.World.step takes them once a substep)."""
    out = np.empty((*np.shape(c), 2, 2))
    out[..., 0, 0], out[..., 0, 1], out[..., 1, 0], out[..., 1, 1] = c, -s, s, c
    return out


def rotate(vectors: ArrayLike, angle: ArrayLike) -> np.ndarray:
    """2-D vectors (..., 2) rotated counter-clockwise by angle(s) (...,): R(angle) @ v."""
    v, a = np.asarray(vectors, float), np.asarray(angle, float)
    c, s = np.cos(a), np.sin(a)
    return np.stack([c * v[..., 0] - s * v[..., 1], s * v[..., 0] + c * v[..., 1]], axis=-1)


def world_to_body(points_world: ArrayLike, origin_xy: ArrayLike, theta: float) -> np.ndarray:
    """World points (n, 2) or (n, 3) into the frame of a body at (x, y, theta): R(theta)^T (p - o).

    Extra columns (z) pass through unchanged.
    """
    p = np.array(points_world, dtype=float, ndmin=2)
    origin = np.asarray(origin_xy, dtype=float).reshape(-1)
    c, s = math.cos(theta), math.sin(theta)
    dx, dy = p[:, 0] - origin[0], p[:, 1] - origin[1]
    out = p.copy()
    out[:, 0] = c * dx + s * dy
    out[:, 1] = -s * dx + c * dy
    return out


class Quaternion(Protocol):
    """Anything with x, y, z, w (geometry_msgs/Quaternion, a rosbags message)."""

    x: float
    y: float
    z: float
    w: float


def yaw_from_quaternion(q: Quaternion) -> float:
    """Yaw (rad) of a unit quaternion: the rotation about z of its ZYX Euler angles."""
    return math.atan2(2.0 * (q.w * q.z + q.x * q.y), 1.0 - 2.0 * (q.y * q.y + q.z * q.z))


def yaw_quaternion(yaw: float) -> tuple[float, float, float, float]:
    """(x, y, z, w) of a rotation by yaw about z."""
    return 0.0, 0.0, math.sin(yaw / 2.0), math.cos(yaw / 2.0)

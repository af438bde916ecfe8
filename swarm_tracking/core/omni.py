"""Three-wheel omnidirectional base: kinematics and rigid-body dynamics.

docs/algorithms.md F (paper §7-8, Table 1). Wheels sit at angles ``t_j`` around the centre at
distance ``L``; wheel ``j`` drives along ``e_j = (-sin t_j, cos t_j)`` in the body frame
(REP-103: x forward, y left). Inverse kinematics (docs/algorithms.md F):

    w_j = (-sin t_j * vx + cos t_j * vy + L * wz) / r

so ``w = J @ (vx, vy, wz) / r`` with ``J = [[-sin t_j, cos t_j, L]]``. By the principle of
virtual work a wheel torque vector ``tau`` produces the body wrench ``J.T @ tau / r``
(force x, force y, moment z), which is what the world integrates.

Nothing here knows about ROS; the world model and base_driver share these functions.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np

#: Default wheel angles (rad): front-left, back, front-right. (choice: 60/180/300 deg)
DEFAULT_WHEEL_ANGLES = (np.pi / 3.0, np.pi, 5.0 * np.pi / 3.0)


@dataclass(frozen=True)
class OmniGeometry:
    """Geometry of a 3-wheel omni base (Table 1: wheel radius 0.04 m)."""

    wheel_radius: float = 0.04
    wheel_distance: float = 0.135  # L, centre to wheel contact (choice, docs/algorithms.md F)
    wheel_angles: tuple[float, float, float] = DEFAULT_WHEEL_ANGLES

    @cached_property
    def jacobian(self) -> np.ndarray:
        """J (3x3) with rows (-sin t_j, cos t_j, L): wheel rim speeds from the body twist.

        Computed once and read-only (issue 9: the world's physics asks for it ~40 times a tick)."""
        t = np.asarray(self.wheel_angles, dtype=float)
        j = np.column_stack([-np.sin(t), np.cos(t), np.full(3, self.wheel_distance)])
        j.flags.writeable = False
        return j

    @cached_property
    def inverse_jacobian(self) -> np.ndarray:
        """``np.linalg.inv(jacobian)``, computed once and read-only (issue 9: the estimator and the PID's
        feed-forward inverted the same matrix two to three times a tick)."""
        j_inv = np.linalg.inv(self.jacobian)
        j_inv.flags.writeable = False
        return j_inv


def wheel_speeds_from_twist(twist: np.ndarray, geometry: OmniGeometry) -> np.ndarray:
    """Inverse kinematics (docs/algorithms.md F): body twist (..., 3) -> wheel speeds (..., 3) in rad/s."""
    return np.asarray(twist, dtype=float) @ geometry.jacobian.T / geometry.wheel_radius


def twist_from_wheel_speeds(wheel_speeds: np.ndarray, geometry: OmniGeometry) -> np.ndarray:
    """Forward kinematics: wheel speeds (..., 3) in rad/s -> body twist (vx, vy, wz) (..., 3)."""
    j_inv = geometry.inverse_jacobian
    return geometry.wheel_radius * (np.asarray(wheel_speeds, dtype=float) @ j_inv.T)


def body_wrench_from_torques(torques: np.ndarray, geometry: OmniGeometry) -> np.ndarray:
    """Wheel torques (..., 3) in N m -> body wrench (Fx, Fy, Mz) (..., 3) in the body frame."""
    return np.asarray(torques, dtype=float) @ geometry.jacobian / geometry.wheel_radius


def max_speed_all_directions(max_wheel_speed: float, geometry: OmniGeometry) -> float:
    """Largest translational speed reachable in *every* direction without rotating (m/s).

    For a direction psi the busiest wheel turns at |sin(psi - t_j)| * v / r; the worst direction
    has a wheel at |sin| = 1, so the guaranteed top speed is ``max_wheel_speed * r``.
    """
    psi = np.linspace(0.0, 2.0 * np.pi, 721)
    directions = np.column_stack([np.cos(psi), np.sin(psi), np.zeros_like(psi)])
    busiest = np.abs(wheel_speeds_from_twist(directions, geometry)).max(axis=1)
    return float(max_wheel_speed / busiest.max())

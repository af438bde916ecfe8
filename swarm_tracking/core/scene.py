"""The scene the sensors see: robots, targets and the arena walls at one instant.

docs/architecture.md §3 (world frame: the arena is [0, width] x [0, height] with walls on its four
sides) and docs/algorithms.md A.1, A.5. The camera renderer (core.camera_render) draws it and the IR
sweep (core.sensors) measures it; core.world builds one per tick from its state.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike


@dataclass(frozen=True, init=False)
class Scene:
    """Robots (vertical cylinders), targets (balls resting on the floor) and the arena walls.

    Attributes
    ----------
    robot_xy : (N, 2) float, world, m
    robot_theta : (N,) float, headings, rad
    robot_radius : float, m (the robots' disc)
    robot_height : float, m (their cylinder)
    target_xy : (M, 2) float, ball centres over the floor, m
    target_radius : (M,) float, m
    target_rgb : M RGB triples (appearance colours; only the renderer needs them)
    arena : (width, height, wall_height), m
    """

    robot_xy: np.ndarray
    robot_theta: np.ndarray
    robot_radius: float
    robot_height: float
    target_xy: np.ndarray
    target_radius: np.ndarray
    target_rgb: tuple[tuple[int, int, int], ...]
    arena: tuple[float, float, float]

    def __init__(
        self,
        robot_xy: ArrayLike,
        robot_theta: ArrayLike,
        robot_radius: float,
        robot_height: float = 0.0,
        target_xy: ArrayLike = (),
        target_radius: ArrayLike = (),
        target_rgb: Sequence[Sequence[int]] = (),
        arena: Sequence[float] = (8.0, 8.0, 0.5),
    ) -> None:
        xy = np.asarray(robot_xy, dtype=float).reshape(-1, 2)
        theta = np.asarray(robot_theta, dtype=float).reshape(-1)
        targets = np.asarray(target_xy, dtype=float).reshape(-1, 2)
        radii = np.broadcast_to(np.asarray(target_radius, dtype=float), (len(targets),))
        if len(theta) != len(xy):
            raise ValueError(f"Scene: {len(xy)} robot positions but {len(theta)} headings")
        if len(arena) == 2:
            arena = (*arena, 0.0)
        if len(arena) != 3:
            raise ValueError(f"Scene: arena must be (width, height[, wall_height]), got {arena!r}")
        set_ = object.__setattr__
        set_(self, "robot_xy", xy)
        set_(self, "robot_theta", theta)
        set_(self, "robot_radius", float(robot_radius))
        set_(self, "robot_height", float(robot_height))
        set_(self, "target_xy", targets)
        set_(self, "target_radius", radii)
        set_(self, "target_rgb", tuple((int(c[0]), int(c[1]), int(c[2])) for c in target_rgb))
        set_(self, "arena", (float(arena[0]), float(arena[1]), float(arena[2])))

    @property
    def robot_count(self) -> int:
        return len(self.robot_xy)

    @property
    def target_count(self) -> int:
        return len(self.target_xy)

    @property
    def arena_size(self) -> tuple[float, float]:
        """(width, height) of the floor, m."""
        return self.arena[0], self.arena[1]

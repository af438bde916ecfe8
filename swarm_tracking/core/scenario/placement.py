"""Initial robot placement: seeded random or explicit, clear of walls, targets and each other
(docs/architecture.md §6)."""

from __future__ import annotations

import math

import numpy as np

from swarm_tracking.core.scenario.model import Scenario
from swarm_tracking.core.scenario.schema import ScenarioError
from swarm_tracking.core.scenario.trajectories import make_trajectory


def initial_robot_poses(scenario: Scenario, source: str = "scenario", attempts: int = 20000) -> np.ndarray:
    """Seeded random (or explicit) robot poses (N, 3): no overlap with each other, walls, targets."""
    robots, radius = scenario.robots, scenario.robot.radius
    count = robots.count
    width, height = scenario.arena.width, scenario.arena.height
    target_xy = [
        make_trajectory(t.trajectory_spec(), t.radius, scenario.arena, source)(0.0)[0] for t in scenario.targets
    ]
    target_r = [t.radius for t in scenario.targets]

    def clear(xy: np.ndarray, placed: list[np.ndarray]) -> bool:
        if xy[0] < radius or xy[1] < radius or xy[0] > width - radius or xy[1] > height - radius:
            return False
        separation = max(robots.min_separation, 2 * radius)
        if any(np.hypot(*(xy - p)) < separation for p in placed):
            return False
        return all(np.hypot(*(xy - c)) >= radius + r for c, r in zip(target_xy, target_r))

    if robots.placement == "explicit":
        poses = np.asarray(robots.poses, dtype=float).reshape(-1, 3)
        placed: list[np.ndarray] = []
        for index, pose in enumerate(poses):
            if not clear(pose[:2], placed):
                raise ScenarioError(
                    source, f"robots.poses[{index}]", f"{pose.tolist()} overlaps a wall, a target or another robot"
                )
            placed.append(pose[:2])
        return poses
    rng = np.random.default_rng([int(scenario.seed), 1])
    xmin, ymin, xmax, ymax = robots.placement_box
    placed = []
    for _ in range(attempts):
        if len(placed) == count:
            break
        xy = rng.uniform([xmin, ymin], [xmax, ymax])
        if clear(xy, placed):
            placed.append(xy)
    if len(placed) < count:
        raise ScenarioError(
            source,
            "robots.count",
            f"cannot place {count} robots of radius {radius} m at least "
            f"{max(robots.min_separation, 2 * radius)} m apart "
            f"inside robots.placement_box {list(robots.placement_box)} (placed {len(placed)}); enlarge the "
            "box or lower the count",
        )
    headings = rng.uniform(-math.pi, math.pi, size=count)
    return np.column_stack([np.array(placed).reshape(-1, 2), headings])

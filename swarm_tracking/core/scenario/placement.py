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


def added_robot_pose(
    scenario: Scenario, index: int, robot_xy: np.ndarray, target_xy: np.ndarray, attempts: int = 20000
) -> np.ndarray:
    """The pose (3,) of robot ``index`` entering mid-run (an ``add`` fault, core.scenario.faults):
    seeded by (seed, index) alone, uniform in robots.placement_box, clear of the walls, of the
    robots at ``robot_xy`` (N, 2) and of the targets at ``target_xy`` (M, 2), by
    robots.min_separation between robot centres. Falls back to the freest point tried."""
    robots, radius = scenario.robots, scenario.robot.radius
    width, height = scenario.arena.width, scenario.arena.height
    separation = max(robots.min_separation, 2 * radius)
    target_r = np.array([t.radius for t in scenario.targets], float)
    rng = np.random.default_rng([int(scenario.seed), 13, int(index)])
    xmin, ymin, xmax, ymax = robots.placement_box
    lo = np.maximum([xmin, ymin], radius)
    hi = np.minimum([xmax, ymax], [width - radius, height - radius])
    best, best_margin = None, -np.inf
    for _ in range(attempts):
        xy = rng.uniform(lo, hi)
        margin = np.inf
        if len(robot_xy):
            margin = min(margin, float(np.min(np.hypot(*(np.asarray(robot_xy) - xy).T)) - separation))
        if len(target_r):
            margin = min(margin, float(np.min(np.hypot(*(np.asarray(target_xy) - xy).T) - radius - target_r)))
        if margin >= 0:
            best = xy
            break
        if margin > best_margin:
            best, best_margin = xy, margin
    heading = rng.uniform(-math.pi, math.pi)
    assert best is not None  # attempts >= 1
    return np.array([best[0], best[1], heading])

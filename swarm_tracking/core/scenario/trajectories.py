"""Target trajectories: closed-form functions of time, so a target's motion never drifts (docs/architecture.md §6)."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from swarm_tracking.core.scenario.model import Arena, Scenario
from swarm_tracking.core.scenario.schema import ScenarioError, _check_point


@dataclass(frozen=True)
class Trajectory:
    kind: str
    speed: float
    state_at: Callable[[float], tuple[np.ndarray, np.ndarray]]

    def __call__(self, t: float) -> tuple[np.ndarray, np.ndarray]:
        """Position (2,) and velocity (2,) in the world frame at time t (s)."""
        return self.state_at(t)


def _fold(x: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Reflect x into [lo, hi] (a triangle wave); returns the folded value and the velocity sign."""
    span = hi - lo
    phase = np.mod(x - lo, 2 * span)
    inside = phase <= span
    return np.where(inside, lo + phase, hi - (phase - span)), np.where(inside, 1.0, -1.0)


def make_trajectory(
    spec: dict, target_radius: float, arena: Arena, source: str = "scenario", key: str = "target"
) -> Trajectory:
    """Build a target trajectory (straight line reflected at the walls, circle, or waypoints) in ``arena``."""
    width, height = arena.width, arena.height
    lo = np.array([target_radius, target_radius])
    hi = np.array([width - target_radius, height - target_radius])

    def inside(point: np.ndarray, name: str) -> None:
        if np.any(point < lo - 1e-9) or np.any(point > hi + 1e-9):
            raise ScenarioError(
                source,
                f"{key}.trajectory.{name}",
                f"{point.tolist()} puts the target (radius {target_radius}) outside the arena",
            )

    kind = spec["type"]
    if kind == "line":
        start = _check_point(source, f"{key}.trajectory.start", spec["start"])
        velocity = _check_point(source, f"{key}.trajectory.velocity", spec["velocity"])
        inside(start, "start")

        def line(t: float):
            position, sign = _fold(start + velocity * t, lo, hi)
            return position, velocity * sign

        return Trajectory(kind, float(np.linalg.norm(velocity)), line)
    if kind == "circle":
        center = _check_point(source, f"{key}.trajectory.center", spec["center"])
        radius, speed = float(spec["radius"]), float(spec["speed"])
        if radius <= 0:
            raise ScenarioError(source, f"{key}.trajectory.radius", f"must be > 0, got {radius}")
        if speed < 0:
            raise ScenarioError(source, f"{key}.trajectory.speed", f"must be >= 0, got {speed}")
        if np.any(center - radius < lo - 1e-9) or np.any(center + radius > hi + 1e-9):
            raise ScenarioError(
                source,
                f"{key}.trajectory.radius",
                f"a circle of radius {radius} about {center.tolist()} leaves the arena",
            )
        phase0 = float(spec.get("phase", 0.0))
        direction = -1.0 if spec.get("clockwise", False) else 1.0
        omega = direction * speed / radius

        def circle(t: float):
            angle = phase0 + omega * t
            offset = np.array([math.cos(angle), math.sin(angle)])
            return center + radius * offset, radius * omega * np.array([-offset[1], offset[0]])

        return Trajectory(kind, speed, circle)
    # waypoints: constant speed along the polyline, closed when loop (default true), else back and forth
    points = spec["points"]
    if len(points) < 2:
        raise ScenarioError(source, f"{key}.trajectory.points", "needs at least 2 points")
    pts = np.array([_check_point(source, f"{key}.trajectory.points[{i}]", p) for i, p in enumerate(points)])
    for i, p in enumerate(pts):
        inside(p, f"points[{i}]")
    speed = float(spec["speed"])
    if speed < 0:
        raise ScenarioError(source, f"{key}.trajectory.speed", f"must be >= 0, got {speed}")
    if spec.get("loop", True):
        pts = np.vstack([pts, pts[:1]])
    else:
        pts = np.vstack([pts, pts[-2::-1]])
    seg = np.diff(pts, axis=0)
    seg_len = np.linalg.norm(seg, axis=1)
    if seg_len.sum() <= 0:
        raise ScenarioError(source, f"{key}.trajectory.points", "all points coincide")
    cum = np.concatenate([[0.0], np.cumsum(seg_len)])

    def waypoints(t: float):
        s = (speed * t) % cum[-1]
        i = int(np.searchsorted(cum, s, side="right") - 1)
        i = min(max(i, 0), len(seg) - 1)
        while seg_len[i] == 0:  # repeated points: skip zero-length segments
            i = (i + 1) % len(seg)
        direction = seg[i] / seg_len[i]
        return pts[i] + direction * (s - cum[i]), speed * direction

    return Trajectory(kind, speed, waypoints)


def target_trajectories(scenario: Scenario) -> list[Trajectory]:
    return [make_trajectory(t.trajectory_spec(), t.radius, scenario.arena) for t in scenario.targets]

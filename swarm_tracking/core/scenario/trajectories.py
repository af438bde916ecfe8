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


def retimed(trajectory: Trajectory, changes: list[tuple[float, float]]) -> Trajectory:
    """``trajectory`` whose speed becomes v at time T for each (T, v) of ``changes`` (a
    target_speed fault, core.scenario.faults): the trajectory's own time is reparametrised,
    tau(t) = tau(T) + (t - T) v / speed, so the position is continuous and the path the same.
    Needs ``trajectory.speed > 0`` (validation refuses a still target)."""
    if not changes:
        return trajectory
    base = trajectory.speed
    # piecewise linear tau(t): knots (T_j, tau(T_j)) and the rate after each
    knots: list[tuple[float, float, float]] = [(0.0, 0.0, 1.0)]  # (t, tau, rate)
    for t_change, speed in sorted(changes):
        t0, tau0, rate = knots[-1]
        knots.append((t_change, tau0 + (t_change - t0) * rate, speed / base))

    def state_at(t: float):
        t_knot, tau_knot, rate = next(k for k in reversed(knots) if t >= k[0]) if t >= 0 else knots[0]
        position, velocity = trajectory(tau_knot + (t - t_knot) * rate)
        return position, velocity * rate

    return Trajectory(trajectory.kind, max(base, *(v for _, v in changes)), state_at)


def target_trajectories(scenario: Scenario) -> list[Trajectory]:
    """Every target's trajectory, with its target_speed faults applied (core.scenario.faults)."""
    trajectories = [make_trajectory(t.trajectory_spec(), t.radius, scenario.arena) for t in scenario.targets]
    for fault in scenario.faults:
        if fault.kind == "target_speed":
            for index in fault.robot_indices:
                changes = [
                    (f.start, float(f.value or 0.0))
                    for f in scenario.faults
                    if f.kind == "target_speed" and index in f.robot_indices
                ]
                trajectories[index] = retimed(
                    make_trajectory(
                        scenario.targets[index].trajectory_spec(), scenario.targets[index].radius, scenario.arena
                    ),
                    changes,
                )
    return trajectories

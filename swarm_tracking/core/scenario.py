"""Scenario files: load, merge, override and validate (docs/architecture.md §6).

A scenario is a YAML mapping. ``config/default.yaml`` is the reference: it lists every key,
its type (taken from the default value) and, in its trailing comments, what it means. A user
scenario names only what differs; it is merged over the default, then ROS-parameter or
command-line overrides (dotted keys such as ``robots.count``) are applied, then the whole is
validated. Every problem raises one :class:`ScenarioError` naming the file and the key, before
anything starts.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Callable, Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from swarm_tracking.core.appearance import TARGET_APPEARANCES
from swarm_tracking.core.config_files import config_dir, yaml_key_comments
from swarm_tracking.core.omni import OmniGeometry, max_speed_all_directions


class ScenarioError(ValueError):
    """A scenario problem: ``<file>: <key>: <what is wrong>``."""

    def __init__(self, source: str, key: str, problem: str):
        self.source, self.key, self.problem = source, key, problem
        super().__init__(f"{source}: {key}: {problem}")


# ---------------------------------------------------------------------------------------------
# Where scenarios live


def resolve_scenario_path(name_or_path: str) -> Path:
    """A path to a file, or the name of a scenario in config/ (with or without .yaml)."""
    path = Path(name_or_path).expanduser()
    if path.is_file():
        return path
    for candidate in (config_dir() / name_or_path, config_dir() / f"{name_or_path}.yaml"):
        if candidate.is_file():
            return candidate
    known = sorted(p.stem for p in config_dir().glob("*.yaml") if _is_scenario_file(p))
    raise ScenarioError(str(name_or_path), "scenario", f"no such file or scenario (known: {', '.join(known)})")


def _is_scenario_file(path: Path) -> bool:
    """Scenario files are the config/*.yaml that are not ROS --params-file files."""
    return "ros__parameters" not in path.read_text()


# ---------------------------------------------------------------------------------------------
# The reference scenario and its descriptions


def default_scenario() -> dict:
    return _read_yaml(config_dir() / "default.yaml")


def key_descriptions() -> dict[str, str]:
    """Dotted key -> the trailing comment of its line in default.yaml (parameter descriptions)."""
    return yaml_key_comments(config_dir() / "default.yaml")


def _read_yaml(path: Path) -> dict:
    try:
        data = yaml.safe_load(Path(path).read_text())
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        where = f"line {mark.line + 1}" if mark else "YAML"
        raise ScenarioError(str(path), where, f"not valid YAML: {getattr(err, 'problem', err)}") from None
    except OSError as err:
        raise ScenarioError(str(path), "scenario", f"cannot read: {err.strerror}") from None
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ScenarioError(str(path), "<top level>", f"must be a mapping of keys, got {type(data).__name__}")
    return data


# ---------------------------------------------------------------------------------------------
# Constraints beyond the type: key -> (check, message)

_Check = Callable[[Any], bool]


def _positive(v):
    return v > 0


def _non_negative(v):
    return v >= 0


def _probability(v):
    return 0 <= v < 1


CONSTRAINTS: dict[str, tuple[_Check, str]] = {
    "seed": (_non_negative, "must be >= 0"),
    "duration": (_positive, "must be > 0"),
    "mode": (lambda v: v in ("lockstep", "realtime"), "must be 'lockstep' or 'realtime'"),
    "real_time_factor": (_positive, "must be > 0"),
    "tick_rate": (lambda v: 0 < v <= 1000, "must be in (0, 1000] Hz"),
    "physics_substeps": (lambda v: 1 <= v <= 1000, "must be in [1, 1000]"),
    "lockstep_timeout": (_positive, "must be > 0"),
    "wait_for_robots": (_non_negative, "must be >= 0"),
    "startup_timeout": (_non_negative, "must be >= 0"),
    "arena.width": (_positive, "must be > 0"),
    "arena.height": (_positive, "must be > 0"),
    "arena.wall_height": (_positive, "must be > 0"),
    "robot.radius": (_positive, "must be > 0"),
    "robot.height": (_positive, "must be > 0"),
    "robot.mass": (_positive, "must be > 0"),
    "robot.inertia": (_positive, "must be > 0"),
    "robot.wheel_radius": (_positive, "must be > 0"),
    "robot.wheel_distance": (_positive, "must be > 0"),
    "robot.max_wheel_speed": (_positive, "must be > 0"),
    "robot.max_speed": (_positive, "must be > 0"),
    "robot.max_torque": (_positive, "must be > 0"),
    "robot.wheel_friction": (_non_negative, "must be >= 0"),
    "robot.wheel_slip": (_probability, "must be in [0, 1)"),
    "robots.count": (lambda v: 0 <= v <= 1000, "must be in [0, 1000]"),
    "robots.placement": (lambda v: v in ("random", "explicit"), "must be 'random' or 'explicit'"),
    "robots.min_separation": (_non_negative, "must be >= 0"),
    "ir.cells": (lambda v: 8 <= v <= 3600, "must be in [8, 3600]"),
    "ir.height": (_positive, "must be > 0"),
    "ir.d_min": (_non_negative, "must be >= 0"),
    "ir.d_max": (_positive, "must be > 0"),
    "ir.range_noise_std": (_non_negative, "must be >= 0"),
    "ir.dropout_prob": (_probability, "must be in [0, 1)"),
    "camera.width": (lambda v: 8 <= v <= 4096, "must be in [8, 4096] px"),
    "camera.height": (lambda v: 8 <= v <= 4096, "must be in [8, 4096] px"),
    "camera.hfov": (lambda v: 0 < v < math.pi, "must be in (0, pi) rad"),
    "camera.mount_x": (_non_negative, "must be >= 0"),
    "camera.mount_z": (_positive, "must be > 0"),
    "camera.pixel_noise_std": (_non_negative, "must be >= 0"),
    "camera.max_range": (_positive, "must be > 0"),
    "encoders.speed_noise_std": (_non_negative, "must be >= 0"),
    "swarm.d_u": (_positive, "must be > 0"),
    "swarm.virtual_distance": (_non_negative, "must be >= 0 (0 = d_u)"),
    "swarm.attraction_gain": (_non_negative, "must be >= 0"),
    "swarm.filter": (lambda v: v in ("nekf", "ekf"), "must be 'nekf' or 'ekf'"),
    "mismatch.wheel_radius_error": (lambda v: 0 <= v <= 0.1, "must be in [0, 0.1] (a relative std)"),
    "mismatch.wheel_slip": (_probability, "must be in [0, 1)"),
    "mismatch.encoder_scale_error": (lambda v: 0 <= v <= 0.1, "must be in [0, 0.1] (a relative std)"),
}

#: Numeric ranges for ROS parameter descriptors (from, to), where a key has a natural one.
PARAMETER_RANGES: dict[str, tuple[float, float]] = {
    "robot.wheel_slip": (0.0, 0.99),
    "mismatch.wheel_slip": (0.0, 0.99),
    "mismatch.wheel_radius_error": (0.0, 0.1),
    "mismatch.encoder_scale_error": (0.0, 0.1),
    "ir.dropout_prob": (0.0, 0.99),
    "tick_rate": (0.1, 1000.0),
    "physics_substeps": (1, 1000),
    "robots.count": (0, 1000),
    "camera.hfov": (0.01, 3.1),
    "ir.cells": (8, 3600),
}

#: mismatch draws (wheel radius and encoder scale errors) are clipped at this many standard deviations
MISMATCH_CLIP = 3.0

TRAJECTORY_KEYS: dict[str, dict[str, type]] = {
    "line": {"type": str, "start": list, "velocity": list},
    "circle": {"type": str, "center": list, "radius": float, "speed": float, "phase": float, "clockwise": bool},
    "waypoints": {"type": str, "points": list, "speed": float, "loop": bool},
}
TRAJECTORY_REQUIRED: dict[str, set[str]] = {
    "line": {"start", "velocity"},
    "circle": {"center", "radius", "speed"},
    "waypoints": {"points", "speed"},
}
TARGET_KEYS = {"appearance": str, "radius": float, "trajectory": dict}


# ---------------------------------------------------------------------------------------------
# Merge, override, validate


def load_scenario(name_or_path: str | Path = "default", overrides: Mapping[str, Any] | None = None) -> dict:
    """Load a scenario by name or path, merge it over the default, apply overrides, validate.

    ``overrides`` maps dotted keys (``"robots.count"``) to values; ``"targets.count"`` keeps the
    first M targets or adds seeded random straight-line targets up to M.
    """
    path = resolve_scenario_path(str(name_or_path))
    source = str(path)
    base = default_scenario()
    user = _read_yaml(path)
    _check_known_keys(user, base, source)
    scenario = _deep_merge(base, user)
    if "targets" in user:
        scenario["targets"] = copy.deepcopy(user["targets"])
    scenario = apply_overrides(scenario, overrides or {}, source="overrides", reference=base)
    validate(scenario, source)
    scenario["_source"] = source
    return scenario


def apply_overrides(scenario: dict, overrides: Mapping[str, Any], source: str, reference: dict | None = None) -> dict:
    """Set dotted keys; an unknown key raises ScenarioError naming it."""
    reference = reference if reference is not None else default_scenario()
    result = copy.deepcopy(scenario)
    target_count = None
    for dotted, value in overrides.items():
        if dotted == "targets.count":
            target_count = value
            continue
        parts = dotted.split(".")
        node, ref = result, reference
        for i, part in enumerate(parts):
            if not isinstance(ref, dict) or part not in ref:
                raise ScenarioError(source, dotted, "unknown key" + _did_you_mean(part, ref))
            if i == len(parts) - 1:
                if isinstance(ref[part], dict) and not isinstance(value, dict):
                    raise ScenarioError(
                        source, dotted, f"is a group of keys ({', '.join(ref[part])}), got {value!r}; set one of them"
                    )
                node[part] = value
            else:
                node, ref = node.setdefault(part, {}), ref[part]
    if target_count is not None:
        result["targets"] = _with_target_count(result, target_count, source)
    return result


def _with_target_count(scenario: dict, count: Any, source: str) -> list:
    if isinstance(count, bool) or not isinstance(count, int) or count < 0:
        raise ScenarioError(source, "targets.count", f"must be an integer >= 0, got {count!r}")
    targets = list(scenario.get("targets") or [])[:count]
    rng = np.random.default_rng([int(scenario.get("seed", 0)), 7919])  # own stream: adding targets moves nothing else
    names = list(TARGET_APPEARANCES)
    width, height = scenario["arena"]["width"], scenario["arena"]["height"]
    speed = 0.5 * float(scenario["robot"]["max_speed"])
    while len(targets) < count:
        radius = 0.15
        start = [
            float(rng.uniform(radius + 0.5, width - radius - 0.5)),
            float(rng.uniform(radius + 0.5, height - radius - 0.5)),
        ]
        heading = rng.uniform(-math.pi, math.pi)
        targets.append(
            {
                "appearance": names[len(targets) % len(names)],
                "radius": radius,
                "trajectory": {
                    "type": "line",
                    "start": start,
                    "velocity": [speed * math.cos(heading), speed * math.sin(heading)],
                },
            }
        )
    return targets


def _deep_merge(base: dict, user: dict) -> dict:
    merged = copy.deepcopy(base)
    for key, value in user.items():
        if isinstance(value, dict) and isinstance(merged.get(key), dict):
            merged[key] = _deep_merge(merged[key], value)
        else:
            merged[key] = copy.deepcopy(value)
    return merged


def _did_you_mean(key: str, ref: Any) -> str:
    if not isinstance(ref, dict):
        return ""
    import difflib

    close = difflib.get_close_matches(key, list(ref), n=1)
    return f" (did you mean {close[0]!r}?)" if close else f" (known: {', '.join(ref)})"


def _check_known_keys(user: dict, reference: dict, source: str, prefix: str = "") -> None:
    for key, value in user.items():
        dotted = f"{prefix}{key}"
        if key == "targets" and not prefix:
            continue  # a list, checked item by item in validate()
        if key not in reference:
            raise ScenarioError(source, dotted, "unknown key" + _did_you_mean(key, reference))
        if isinstance(reference[key], dict):
            if not isinstance(value, dict):
                raise ScenarioError(source, dotted, f"must be a mapping, got {type(value).__name__}")
            _check_known_keys(value, reference[key], source, dotted + ".")


def _leaves(tree: dict, prefix: str = "") -> Iterator[tuple[str, Any]]:
    for key, value in tree.items():
        if isinstance(value, dict):
            yield from _leaves(value, f"{prefix}{key}.")
        else:
            yield f"{prefix}{key}", value


def _get(tree: dict, dotted: str) -> Any:
    for part in dotted.split("."):
        tree = tree[part]
    return tree


def _type_ok(value: Any, expected: type) -> bool:
    if expected is float:
        return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
    if expected is int:
        return isinstance(value, int) and not isinstance(value, bool)
    return isinstance(value, expected)


def _type_name(expected: type) -> str:
    return {
        float: "a number",
        int: "an integer",
        str: "a string",
        bool: "true or false",
        list: "a list",
        dict: "a mapping",
    }[expected]


def _check_type(source: str, key: str, value: Any, expected: type) -> None:
    if not _type_ok(value, expected):
        raise ScenarioError(source, key, f"must be {_type_name(expected)}, got {value!r}")


def _check_point(source: str, key: str, value: Any, length: int = 2) -> np.ndarray:
    if not isinstance(value, list) or len(value) != length or not all(_type_ok(v, float) for v in value):
        raise ScenarioError(source, key, f"must be a list of {length} numbers, got {value!r}")
    return np.asarray(value, dtype=float)


def validate(scenario: dict, source: str) -> None:
    """Raise ScenarioError for the first problem found; return None when the scenario is sound."""
    reference = default_scenario()
    for key, ref_value in _leaves(reference):
        if key in ("targets",):
            continue
        value = _get(scenario, key)
        expected = type(ref_value)
        if key == "robots.poses":
            expected = list
        _check_type(source, key, value, expected)
        if key in CONSTRAINTS:
            check, message = CONSTRAINTS[key]
            if not check(value):
                raise ScenarioError(source, key, f"{message}, got {value!r}")
    arena_w, arena_h = scenario["arena"]["width"], scenario["arena"]["height"]
    robot = scenario["robot"]
    geometry = OmniGeometry(robot["wheel_radius"], robot["wheel_distance"])
    top_speed = max_speed_all_directions(robot["max_wheel_speed"], geometry)
    if robot["max_speed"] > top_speed + 1e-9:
        raise ScenarioError(
            source,
            "robot.max_speed",
            f"{robot['max_speed']} m/s exceeds what the wheels reach in every direction "
            f"({top_speed:.3f} m/s = max_wheel_speed * wheel_radius)",
        )
    mismatch = scenario["mismatch"]
    if mismatch["enabled"]:
        slowest = top_speed * (1.0 - MISMATCH_CLIP * mismatch["wheel_radius_error"])
        if robot["max_speed"] > slowest + 1e-9:
            raise ScenarioError(
                source,
                "mismatch.wheel_radius_error",
                f"a wheel {MISMATCH_CLIP:g} std small reaches only {slowest:.3f} m/s, below robot.max_speed",
            )
    if robot["wheel_distance"] >= robot["radius"]:
        raise ScenarioError(source, "robot.wheel_distance", "must be smaller than robot.radius")
    if scenario["ir"]["d_min"] >= scenario["ir"]["d_max"]:
        raise ScenarioError(source, "ir.d_min", f"must be below ir.d_max ({scenario['ir']['d_max']})")
    if scenario["camera"]["mount_x"] >= robot["radius"]:
        raise ScenarioError(source, "camera.mount_x", "must be inside the robot disc (< robot.radius)")
    box = _check_point(source, "robots.placement_box", scenario["robots"]["placement_box"], 4)
    if not (box[0] < box[2] and box[1] < box[3]):
        raise ScenarioError(
            source, "robots.placement_box", f"must be [xmin, ymin, xmax, ymax] with min < max, got {box.tolist()}"
        )
    if box[0] < 0 or box[1] < 0 or box[2] > arena_w or box[3] > arena_h:
        raise ScenarioError(
            source, "robots.placement_box", f"{box.tolist()} is not inside the arena {arena_w} x {arena_h}"
        )
    targets = scenario.get("targets")
    if not isinstance(targets, list):
        raise ScenarioError(source, "targets", f"must be a list of targets, got {targets!r}")
    for index, target in enumerate(targets):
        _validate_target(source, f"targets[{index}]", target, scenario)
    if scenario["robots"]["placement"] == "explicit":
        poses = scenario["robots"]["poses"]
        for index, pose in enumerate(poses):
            _check_point(source, f"robots.poses[{index}]", pose, 3)
        if len(poses) != scenario["robots"]["count"]:
            raise ScenarioError(
                source,
                "robots.poses",
                f"explicit placement needs robots.count = {scenario['robots']['count']} poses, got {len(poses)}",
            )
    # Placement is part of validation: a scenario whose robots cannot be placed must fail early.
    initial_robot_poses(scenario, source)


def _validate_target(source: str, key: str, target: Any, scenario: dict) -> None:
    if not isinstance(target, dict):
        raise ScenarioError(source, key, f"must be a mapping with {', '.join(TARGET_KEYS)}, got {target!r}")
    for name in target:
        if name not in TARGET_KEYS:
            raise ScenarioError(source, f"{key}.{name}", "unknown key" + _did_you_mean(name, TARGET_KEYS))
    for name, expected in TARGET_KEYS.items():
        if name not in target:
            raise ScenarioError(source, f"{key}.{name}", "missing")
        _check_type(source, f"{key}.{name}", target[name], expected)
    if target["appearance"] not in TARGET_APPEARANCES:
        raise ScenarioError(
            source,
            f"{key}.appearance",
            f"unknown appearance {target['appearance']!r} (known: {', '.join(TARGET_APPEARANCES)})",
        )
    if target["radius"] <= 0:
        raise ScenarioError(source, f"{key}.radius", f"must be > 0, got {target['radius']!r}")
    traj = target["trajectory"]
    kind = traj.get("type")
    if kind not in TRAJECTORY_KEYS:
        raise ScenarioError(
            source, f"{key}.trajectory.type", f"must be one of {', '.join(TRAJECTORY_KEYS)}, got {kind!r}"
        )
    for name in traj:
        if name not in TRAJECTORY_KEYS[kind]:
            raise ScenarioError(
                source,
                f"{key}.trajectory.{name}",
                f"unknown key for a {kind} trajectory" + _did_you_mean(name, TRAJECTORY_KEYS[kind]),
            )
    for name in TRAJECTORY_REQUIRED[kind]:
        if name not in traj:
            raise ScenarioError(
                source,
                f"{key}.trajectory.{name}",
                f"missing (a {kind} trajectory needs {', '.join(sorted(TRAJECTORY_REQUIRED[kind]))})",
            )
    for name, value in traj.items():
        _check_type(source, f"{key}.trajectory.{name}", value, TRAJECTORY_KEYS[kind][name])
    trajectory = make_trajectory(traj, target["radius"], scenario, source, key)
    max_speed = scenario["robot"]["max_speed"]
    if trajectory.speed >= max_speed:
        raise ScenarioError(
            source,
            f"{key}.trajectory",
            f"target speed {trajectory.speed:.3f} m/s must be below the robots' speed robot.max_speed = "
            f"{max_speed} m/s "
            "(the tracking condition of the paper)",
        )


# ---------------------------------------------------------------------------------------------
# Target trajectories: closed-form functions of time, so a target's motion never drifts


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
    spec: dict, target_radius: float, scenario: dict, source: str = "scenario", key: str = "target"
) -> Trajectory:
    """Build a target trajectory (straight line reflected at the walls, circle, or waypoints)."""
    width, height = scenario["arena"]["width"], scenario["arena"]["height"]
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


def target_trajectories(scenario: dict) -> list[Trajectory]:
    return [make_trajectory(t["trajectory"], t["radius"], scenario) for t in scenario["targets"]]


# ---------------------------------------------------------------------------------------------
# Initial placement


def initial_robot_poses(scenario: dict, source: str = "scenario", attempts: int = 20000) -> np.ndarray:
    """Seeded random (or explicit) robot poses (N, 3): no overlap with each other, walls, targets."""
    robots, radius = scenario["robots"], scenario["robot"]["radius"]
    count = robots["count"]
    width, height = scenario["arena"]["width"], scenario["arena"]["height"]
    target_xy = [make_trajectory(t["trajectory"], t["radius"], scenario, source)(0.0)[0] for t in scenario["targets"]]
    target_r = [t["radius"] for t in scenario["targets"]]

    def clear(xy: np.ndarray, placed: list[np.ndarray]) -> bool:
        if xy[0] < radius or xy[1] < radius or xy[0] > width - radius or xy[1] > height - radius:
            return False
        separation = max(robots["min_separation"], 2 * radius)
        if any(np.hypot(*(xy - p)) < separation for p in placed):
            return False
        return all(np.hypot(*(xy - c)) >= radius + r for c, r in zip(target_xy, target_r))

    if robots["placement"] == "explicit":
        poses = np.asarray(robots["poses"], dtype=float).reshape(-1, 3)
        placed: list[np.ndarray] = []
        for index, pose in enumerate(poses):
            if not clear(pose[:2], placed):
                raise ScenarioError(
                    source, f"robots.poses[{index}]", f"{pose.tolist()} overlaps a wall, a target or another robot"
                )
            placed.append(pose[:2])
        return poses
    rng = np.random.default_rng([int(scenario["seed"]), 1])
    xmin, ymin, xmax, ymax = robots["placement_box"]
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
            f"{max(robots['min_separation'], 2 * radius)} m apart "
            f"inside robots.placement_box {list(robots['placement_box'])} (placed {len(placed)}); enlarge the "
            "box or lower the count",
        )
    headings = rng.uniform(-math.pi, math.pi, size=count)
    return np.column_stack([np.array(placed).reshape(-1, 2), headings])


def robot_mismatch(scenario: dict) -> dict[str, np.ndarray] | None:
    """Each robot's unmodelled dynamics (scenario key ``mismatch``, docs/algorithms.md F), or None when off.

    Per robot and wheel, from the scenario seed (its own stream, so the placement and the sensor
    noise do not change when the mismatch does): the true wheel radius ``wheel_radius (1 + e)``,
    e ~ N(0, wheel_radius_error^2); the torque that reaches the floor ``(1 - s)``, s ~ U(0, wheel_slip);
    the encoder scale ``1 + k``, k ~ N(0, encoder_scale_error^2). Normal draws are clipped at
    MISMATCH_CLIP std. Returns arrays (N, 3): 'wheel_radius' (m), 'traction', 'encoder_scale'.
    """
    m = scenario["mismatch"]
    if not m["enabled"]:
        return None
    n = int(scenario["robots"]["count"])
    rng = np.random.default_rng(np.random.SeedSequence([int(scenario["seed"]), 3]))
    radius_error = np.clip(rng.standard_normal((n, 3)), -MISMATCH_CLIP, MISMATCH_CLIP) * m["wheel_radius_error"]
    slip = rng.uniform(0.0, 1.0, (n, 3)) * m["wheel_slip"]
    scale_error = np.clip(rng.standard_normal((n, 3)), -MISMATCH_CLIP, MISMATCH_CLIP) * m["encoder_scale_error"]
    return {
        "wheel_radius": float(scenario["robot"]["wheel_radius"]) * (1.0 + radius_error),
        "traction": 1.0 - slip,
        "encoder_scale": 1.0 + scale_error,
    }


def flat_parameters(scenario: dict) -> dict[str, Any]:
    """Scalar leaves of a scenario by dotted key (what world_sim declares as ROS parameters)."""
    return {
        k: v
        for k, v in _leaves({k: v for k, v in scenario.items() if not k.startswith("_") and k != "targets"})
        if not isinstance(v, list)
    }

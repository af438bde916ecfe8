"""Validate a merged scenario: types, constraints, cross-key rules, targets, placement (docs/architecture.md §6).

Every problem raises one ScenarioError naming the file and the key."""

from __future__ import annotations

from typing import Any

from swarm_tracking.core.appearance import TARGET_APPEARANCES
from swarm_tracking.core.omni import OmniGeometry, max_speed_all_directions
from swarm_tracking.core.scenario.faults import validate_faults
from swarm_tracking.core.scenario.model import Arena, Scenario
from swarm_tracking.core.scenario.placement import initial_robot_poses
from swarm_tracking.core.scenario.robot_parameters import check_robot_parameters
from swarm_tracking.core.scenario.schema import (
    CONSTRAINTS,
    MISMATCH_CLIP,
    TARGET_KEYS,
    TRAJECTORY_KEYS,
    TRAJECTORY_REQUIRED,
    ScenarioError,
    _check_point,
    _check_type,
    _did_you_mean,
    _get,
    _leaves,
)
from swarm_tracking.core.scenario.trajectories import make_trajectory


def validate(scenario: dict, source: str) -> None:
    """Raise ScenarioError for the first problem found; return None when the scenario is sound."""
    from swarm_tracking.core.scenario.load import default_scenario  # load validates: imported here

    reference = default_scenario()
    for key, ref_value in _leaves(reference):
        if key in ("targets", "faults", "robot_parameters"):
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
    check_robot_parameters(scenario.get("robot_parameters", {}), source)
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
    speeds = [_validate_target(source, f"targets[{index}]", target, scenario) for index, target in enumerate(targets)]
    scenario["faults"] = validate_faults(scenario, source, speeds)  # normalised: floats, default values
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
    initial_robot_poses(Scenario.from_dict(scenario, source), source)


def _validate_target(source: str, key: str, target: Any, scenario: dict) -> float:
    """Check one target; return its speed (m/s)."""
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
    trajectory = make_trajectory(traj, target["radius"], Arena.from_dict(scenario["arena"]), source, key)
    max_speed = scenario["robot"]["max_speed"]
    if trajectory.speed >= max_speed:
        raise ScenarioError(
            source,
            f"{key}.trajectory",
            f"target speed {trajectory.speed:.3f} m/s must be below the robots' speed robot.max_speed = "
            f"{max_speed} m/s "
            "(the tracking condition of the paper)",
        )
    return trajectory.speed

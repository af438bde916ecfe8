"""Scenario loading and validation: every problem is one clear error naming file and key."""

import math
from pathlib import Path

import numpy as np
import pytest
import yaml
from hypothesis import given
from hypothesis import strategies as st

from swarm_tracking.core.scenario import (
    ScenarioError,
    flat_parameters,
    initial_robot_poses,
    key_descriptions,
    load_scenario,
    make_trajectory,
)


def write(tmp_path: Path, data) -> Path:
    path = tmp_path / "scenario.yaml"
    path.write_text(data if isinstance(data, str) else yaml.safe_dump(data))
    return path


def error_of(path: Path, overrides=None) -> ScenarioError:
    with pytest.raises(ScenarioError) as info:
        load_scenario(path, overrides)
    return info.value


def test_default_loads_with_seven_robots_and_two_targets():
    scenario = load_scenario("default")
    assert scenario.robots.count == 7
    assert len(scenario.targets) == 2
    assert scenario.mode == "lockstep"


def test_partial_file_merges_over_default(tmp_path):
    scenario = load_scenario(write(tmp_path, {"robots": {"count": 3}, "seed": 5}))
    assert scenario.robots.count == 3 and scenario.seed == 5
    assert scenario.robot.mass == 11.0  # Table 1, from the default


@pytest.mark.parametrize(
    "data, key, words",
    [
        ({"robot": {"radiuss": 0.2}}, "robot.radiuss", "did you mean 'radius'"),
        ({"colour": 1}, "colour", "unknown key"),
        ({"robot": {"radius": -0.1}}, "robot.radius", "must be > 0"),
        ({"robot": {"radius": "big"}}, "robot.radius", "must be a number"),
        ({"robots": {"count": 2.5}}, "robots.count", "must be an integer"),
        ({"mode": "fast"}, "mode", "lockstep"),
        ({"robot": 3}, "robot", "must be a mapping"),
        (
            {
                "targets": [
                    {
                        "appearance": "red",
                        "radius": 0.1,
                        "trajectory": {"type": "line", "start": [2, 2], "velocity": [0.6, 0.0]},
                    }
                ]
            },
            "targets[0].trajectory",
            "below the robots' speed",
        ),
        (
            {
                "targets": [
                    {
                        "appearance": "red",
                        "radius": 0.1,
                        "trajectory": {"type": "circle", "center": [4, 4], "radius": 1.0, "speed": 0.5},
                    }
                ]
            },
            "targets[0].trajectory",
            "below the robots' speed",
        ),
        (
            {
                "targets": [
                    {
                        "appearance": "mauve",
                        "radius": 0.1,
                        "trajectory": {"type": "line", "start": [2, 2], "velocity": [0, 0]},
                    }
                ]
            },
            "targets[0].appearance",
            "unknown appearance",
        ),
        (
            {
                "targets": [
                    {
                        "appearance": "red",
                        "radius": -1.0,
                        "trajectory": {"type": "line", "start": [2, 2], "velocity": [0, 0]},
                    }
                ]
            },
            "targets[0].radius",
            "must be > 0",
        ),
        (
            {"targets": [{"appearance": "red", "radius": 0.1, "trajectory": {"type": "spiral"}}]},
            "targets[0].trajectory.type",
            "one of",
        ),
        (
            {"targets": [{"appearance": "red", "radius": 0.1, "trajectory": {"type": "line", "start": [2, 2]}}]},
            "targets[0].trajectory.velocity",
            "missing",
        ),
        (
            {
                "targets": [
                    {
                        "appearance": "red",
                        "radius": 0.1,
                        "trajectory": {"type": "line", "start": [20, 2], "velocity": [0, 0]},
                    }
                ]
            },
            "targets[0].trajectory.start",
            "outside the arena",
        ),
        ({"robots": {"count": 200}}, "robots.count", "cannot place 200 robots"),
        ({"robots": {"placement_box": [1, 1, 20, 4]}}, "robots.placement_box", "not inside the arena"),
        ({"robot": {"max_speed": 2.0}}, "robot.max_speed", "exceeds what the wheels reach"),
        ({"ir": {"d_min": 3.0}}, "ir.d_min", "below ir.d_max"),
        ({"mismatch": {"enabled": "yes"}}, "mismatch.enabled", "must be"),
        ({"mismatch": {"wheel_radius_error": 0.5}}, "mismatch.wheel_radius_error", "in [0, 0.1]"),
        ({"mismatch": {"wheel_slip": 1.0}}, "mismatch.wheel_slip", "in [0, 1)"),
        ({"robot": {"max_speed": 0.78}}, "mismatch.wheel_radius_error", "below robot.max_speed"),
        ({"swarm": {"filter": "ukf"}}, "swarm.filter", "'nekf' or 'ekf'"),
        (
            {"robots": {"placement": "explicit", "count": 2, "poses": [[1, 1, 0]]}},
            "robots.poses",
            "needs robots.count = 2",
        ),
        (
            {"robots": {"placement": "explicit", "count": 2, "poses": [[1, 1, 0], [1.1, 1, 0]]}},
            "robots.poses[1]",
            "overlaps",
        ),
    ],
)
def test_each_problem_names_file_and_key(tmp_path, data, key, words):
    path = write(tmp_path, data)
    err = error_of(path)
    assert err.key == key
    assert str(path) in str(err) and key in str(err)
    assert words in str(err)


def test_invalid_yaml_names_the_line(tmp_path):
    err = error_of(write(tmp_path, "robot:\n  radius: [1, 2\n"))
    assert "line" in err.key and "not valid YAML" in str(err)


def test_missing_file_lists_known_scenarios(tmp_path):
    err = error_of(tmp_path / "nope.yaml")
    assert "default" in str(err)


def test_overrides_apply_and_unknown_override_is_named(tmp_path):
    scenario = load_scenario("default", {"robots.count": 3, "duration": 5})
    assert scenario.robots.count == 3 and scenario.duration == 5
    with pytest.raises(ScenarioError, match="robots.cout"):
        load_scenario("default", {"robots.cout": 3})
    with pytest.raises(ScenarioError, match="robot.radius: must be > 0"):
        load_scenario("default", {"robot.radius": 0.0})


def test_target_count_truncates_or_adds_seeded_targets():
    assert len(load_scenario("default", {"targets.count": 1}).targets) == 1
    five = load_scenario("default", {"targets.count": 5})
    again = load_scenario("default", {"targets.count": 5})
    assert len(five.targets) == 5 and five.targets == again.targets
    assert five.targets[:2] == load_scenario("default").targets


def test_placement_is_seeded_and_clear():
    scenario = load_scenario("default")
    a, b = initial_robot_poses(scenario), initial_robot_poses(scenario)
    np.testing.assert_array_equal(a, b)
    other = initial_robot_poses(scenario.with_overrides({"seed": 2}, "test"))
    assert not np.allclose(a, other)
    dist = np.linalg.norm(a[:, None, :2] - a[None, :, :2], axis=-1) + np.eye(len(a)) * 99
    assert dist.min() >= 2 * scenario.robot.radius


def test_every_default_key_has_a_description():
    descriptions = key_descriptions()
    for key in flat_parameters(load_scenario("default")):
        assert descriptions.get(key), f"config/default.yaml: {key} has no trailing comment (its parameter description)"


@given(t=st.floats(0, 1000), vx=st.floats(-0.4, 0.4), vy=st.floats(-0.4, 0.4))
def test_line_trajectory_stays_inside_and_keeps_speed(t, vx, vy):
    scenario = load_scenario("default")
    traj = make_trajectory({"type": "line", "start": [2.0, 3.0], "velocity": [vx, vy]}, 0.15, scenario.arena)
    position, velocity = traj(t)
    assert 0.15 - 1e-9 <= position[0] <= 8.0 - 0.15 + 1e-9 and 0.15 - 1e-9 <= position[1] <= 8.0 - 0.15 + 1e-9
    assert math.isclose(np.linalg.norm(velocity), math.hypot(vx, vy), rel_tol=1e-9, abs_tol=1e-12)


@given(t=st.floats(0, 500))
def test_circle_and_waypoint_trajectories_are_continuous(t):
    scenario = load_scenario("default")
    circle = make_trajectory({"type": "circle", "center": [4, 4], "radius": 1.0, "speed": 0.2}, 0.15, scenario.arena)
    path = make_trajectory(
        {"type": "waypoints", "points": [[1, 1], [6, 1], [6, 6]], "speed": 0.3}, 0.15, scenario.arena
    )
    for traj, speed in ((circle, 0.2), (path, 0.3)):
        p0, v0 = traj(t)
        p1, _ = traj(t + 1e-3)
        assert np.linalg.norm(p1 - p0) <= speed * 1e-3 * 1.01 + 1e-9
        assert math.isclose(np.linalg.norm(v0), speed, rel_tol=1e-9)


def test_robot_parameters_reach_the_robots_params_file_and_the_floor(tmp_path):
    """core.scenario.robot_parameters: a scenario sets any robot node parameter config/robot.yaml
    declares, in its YAML or as an override; the launcher's robot_params.yaml carries it (an integer
    given for a float parameter as a float) and bench/floor.py's chain runs with it."""
    import sys

    from swarm_tracking.launcher.plan import robot_parameters

    path = tmp_path / "s.yaml"
    path.write_text("robot_parameters:\n  local_interaction:\n    front_goal: target\n")
    scenario = load_scenario(path, {"robot_parameters.hybrid_servo.position_gain": 2})
    assert scenario.to_dict()["robot_parameters"] == {
        "local_interaction": {"front_goal": "target"},
        "hybrid_servo": {"position_gain": 2},
    }
    params = robot_parameters(scenario)
    assert params["/**/hybrid_servo"]["ros__parameters"]["position_gain"] == 2.0
    assert isinstance(params["/**/hybrid_servo"]["ros__parameters"]["position_gain"], float)
    assert params["/**/local_interaction"]["ros__parameters"]["front_goal"] == "target"
    assert load_scenario("default").robot_parameters == {}
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))
    import floor

    assert floor.node_params("hybrid_servo", scenario).position_gain == 2.0
    assert floor.node_params("local_interaction", scenario).front_goal == "target"
    assert floor.node_params("hybrid_servo", load_scenario("default")).position_gain == 2.2  # config/robot.yaml


@pytest.mark.parametrize(
    "override, key, words",
    [
        (
            {"robot_parameters.hybrid_srvo.position_gain": 2.0},
            "robot_parameters.hybrid_srvo.position_gain",
            "hybrid_servo",
        ),
        (
            {"robot_parameters.hybrid_servo.position_gian": 2.0},
            "robot_parameters.hybrid_servo.position_gian",
            "position_gain",
        ),
        (
            {"robot_parameters.hybrid_servo.position_gain": True},
            "robot_parameters.hybrid_servo.position_gain",
            "number",
        ),
        (
            {"robot_parameters.hybrid_servo.position_gain": 50.0},
            "robot_parameters.hybrid_servo.position_gain",
            "[0.0, 20.0]",
        ),
        (
            {"robot_parameters.local_interaction.front_goal": "ahead"},
            "robot_parameters.local_interaction.front_goal",
            "triangle, target",
        ),
        ({"robot_parameters.hybrid_servo": 3}, "robot_parameters.hybrid_servo", "group of keys"),
    ],
)
def test_a_bad_robot_parameter_names_its_key(override, key, words):
    with pytest.raises(ScenarioError) as err:
        load_scenario("default", override)
    assert err.value.key == key and words in err.value.problem, str(err.value)


def test_a_robot_parameter_the_launcher_derives_is_refused_with_its_key(tmp_path):
    """local_interaction's attraction_gain is the scenario's swarm.attraction_gain: one home, so
    robot_parameters may not set it (nor a robot-wide one such as d_u, which no node section holds)."""
    from swarm_tracking.launcher.plan import robot_parameters

    scenario = load_scenario("default", {"robot_parameters.local_interaction.attraction_gain": 0.3})
    with pytest.raises(ScenarioError) as err:
        robot_parameters(scenario)
    assert err.value.key == "robot_parameters.local_interaction.attraction_gain"
    with pytest.raises(ScenarioError, match="robot_parameters.target_tracker.d_u: unknown key"):
        load_scenario("default", {"robot_parameters.target_tracker.d_u": 1.2})
    path = tmp_path / "s.yaml"
    path.write_text("robot_parameters:\n  camera: 3\n")
    with pytest.raises(ScenarioError, match="robot_parameters.camera: must be a mapping"):
        load_scenario(path)

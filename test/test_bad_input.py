"""Malformed scenario files and command-line values (issue 11, deliverable 2): ``swarm_launch`` and
``world_sim`` exit 2 with one clear line on stderr that names the key, and no traceback.

Real processes: each case starts the executable and reads what it printed. swarm_launch runs with
``--dry-run`` so that a case it wrongly accepted prints its plan and exits instead of starting
a swarm (the test then fails on the exit code)."""

from __future__ import annotations

import subprocess

import pytest
from rosproc import executable

#: name -> (scenario file text, what the one line must name)
BAD_SCENARIOS = {
    "bad_yaml": ("robots:\n  count: [3\n", "line 3"),
    "not_a_mapping": ("- robots\n- targets\n", "<top level>"),
    "wrong_type": ("robots:\n  count: three\n", "robots.count"),
    "group_as_scalar": ("robots: 3\n", "robots"),
    "unknown_key": ("robots:\n  cuont: 3\n", "robots.cuont"),
    "unknown_top_key": ("duraton: 20\n", "duraton"),
    "nan_value": ("ir:\n  d_max: .nan\n", "ir.d_max"),
    "inf_value": ("duration: .inf\n", "duration"),
    "negative_count": ("robots:\n  count: -2\n", "robots.count"),
    "negative_duration": ("duration: -5\n", "duration"),
    "target_nan_radius": ("targets:\n  - appearance: red\n    radius: .nan\n", "targets[0]"),
    "target_unknown_key": ("targets:\n  - appearnce: red\n", "targets[0]"),
    "probability_above_one": ("ir:\n  dropout_prob: 1.5\n", "ir.dropout_prob"),
}

#: swarm_launch arguments -> what the one line must name
BAD_LAUNCH_ARGS = {
    "robots_negative": (["--robots", "-1"], "robots.count"),
    "targets_negative": (["--targets", "-1"], "targets.count"),
    "duration_not_a_number": (["--duration", "abc"], "--duration"),
    "duration_nan": (["--duration", "nan"], "duration"),
    "duration_negative": (["--duration", "-3"], "duration"),
    "seed_not_an_integer": (["--seed", "1.5"], "--seed"),
    "mode_unknown": (["--mode", "fast"], "--mode"),
    "set_without_value": (["--set", "foo"], "foo"),
    "set_unknown_key": (["--set", "foo=1"], "foo"),
    "set_nan": (["--set", "ir.d_max=nan"], "ir.d_max"),
    "set_yaml_nan": (["--set", "ir.d_max=.nan"], "ir.d_max"),
    "set_bad_yaml": (["--set", "ir.d_max=[1"], "ir.d_max"),
    "set_group_to_scalar": (["--set", "robots=3"], "robots"),
    "set_below_a_scalar": (["--set", "duration.x=3"], "duration.x"),
    "isolation_unknown": (["--isolation", "groups:3"], "--isolation"),
    "images_every_zero": (["--images", "every:0"], "--images"),
    "startup_timeout_negative": (["--startup-timeout", "-1"], "--startup-timeout"),
    "scenario_missing": (["--scenario", "no_such_scenario"], "no_such_scenario"),
}

#: world_sim -p values -> what the one line must name
BAD_WORLD_PARAMETERS = {
    "robots_negative": ("robots.count:=-1", "robots.count"),
    "duration_not_a_number": ("duration:=abc", "duration"),
    "d_max_nan": ("ir.d_max:=nan", "ir.d_max"),
    "d_max_yaml_nan": ("ir.d_max:=.nan", "ir.d_max"),
    "count_not_an_integer": ("robots.count:=2.5", "robots.count"),
    "unknown_key": ("robot.count:=3", "robot.count"),
    "group_as_scalar": ("robots:=3", "robots"),
    "targets_negative": ("targets.count:=-3", "targets.count"),
    "wrong_type_of_own_parameter": ("markers_period:=-1", "markers_period"),
    "scenario_missing": ("scenario:=no_such_scenario", "no_such_scenario"),
}


def run(args: list[str], env: dict) -> subprocess.CompletedProcess:
    return subprocess.run(args, env=env, capture_output=True, text=True, timeout=90)


def assert_one_clear_line(result: subprocess.CompletedProcess, names: str) -> None:
    lines = [line for line in result.stderr.splitlines() if line.strip()]
    assert result.returncode == 2, f"exit {result.returncode}, stderr:\n{result.stderr[-2000:]}"
    assert "Traceback" not in result.stderr, result.stderr[-2000:]
    assert len(lines) == 1, f"expected one line, got {len(lines)}:\n{result.stderr[-2000:]}"
    assert names in lines[0], f"{lines[0]!r} does not name {names!r}"


@pytest.mark.parametrize("case", list(BAD_SCENARIOS))
def test_swarm_launch_names_the_key_of_a_malformed_scenario(case, tmp_path, ros_env):
    text, names = BAD_SCENARIOS[case]
    path = tmp_path / f"{case}.yaml"
    path.write_text(text)
    assert_one_clear_line(run([executable("swarm_launch"), "--scenario", str(path), "--dry-run"], ros_env), names)


@pytest.mark.parametrize("case", list(BAD_LAUNCH_ARGS))
def test_swarm_launch_names_a_bad_command_line_value(case, ros_env):
    args, names = BAD_LAUNCH_ARGS[case]
    assert_one_clear_line(run([executable("swarm_launch"), *args, "--dry-run"], ros_env), names)


@pytest.mark.parametrize("case", ["bad_yaml", "wrong_type", "unknown_key", "nan_value", "negative_count"])
def test_world_sim_names_the_key_of_a_malformed_scenario(case, tmp_path, ros_env):
    text, names = BAD_SCENARIOS[case]
    path = tmp_path / f"{case}.yaml"
    path.write_text(text)
    result = run([executable("world_sim"), "--ros-args", "-p", f"scenario:={path}"], ros_env)
    assert_one_clear_line(result, names)


@pytest.mark.parametrize("case", list(BAD_WORLD_PARAMETERS))
def test_world_sim_names_a_bad_parameter_value(case, ros_env):
    value, names = BAD_WORLD_PARAMETERS[case]
    result = run([executable("world_sim"), "--ros-args", "-p", value], ros_env)
    assert_one_clear_line(result, names)


def test_a_valid_dry_run_is_accepted(tmp_path, ros_env):
    """The counter-check: the same command lines with good values exit 0."""
    path = tmp_path / "good.yaml"
    path.write_text("robots:\n  count: 3\nir:\n  d_max: 2.0\n")
    result = run(
        [executable("swarm_launch"), "--scenario", str(path), "--set", "ir.d_max=2.2", "--duration", "5", "--dry-run"],
        ros_env,
    )
    assert result.returncode == 0, result.stderr

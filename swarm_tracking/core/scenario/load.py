"""Where scenarios live, reading them, merging over the default, overrides (docs/architecture.md §6)."""

from __future__ import annotations

import copy
import math
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from swarm_tracking.core.appearance import TARGET_APPEARANCES
from swarm_tracking.core.config_files import config_dir, yaml_key_comments
from swarm_tracking.core.scenario.model import Scenario
from swarm_tracking.core.scenario.robot_parameters import reference_tree
from swarm_tracking.core.scenario.schema import ScenarioError, _did_you_mean, _leaves
from swarm_tracking.core.scenario.validate import validate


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


def default_scenario() -> dict:
    return _read_yaml(config_dir() / "default.yaml")


def key_reference(base: dict | None = None) -> dict:
    """The known keys: default.yaml's (``base``, read if None), with ``robot_parameters`` the robot
    nodes' parameters (core.scenario.robot_parameters: config/robot.yaml declares them, not default.yaml)."""
    reference = dict(default_scenario() if base is None else base)
    reference["robot_parameters"] = reference_tree()
    return reference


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


def load_scenario(name_or_path: str | Path = "default", overrides: Mapping[str, Any] | None = None) -> Scenario:
    """Load a scenario by name or path, merge it over the default, apply overrides, validate.

    ``overrides`` maps dotted keys (``"robots.count"``) to values; ``"targets.count"`` keeps the
    first M targets or adds seeded random straight-line targets up to M. Returns the frozen
    :class:`~swarm_tracking.core.scenario.model.Scenario` (its ``source`` is the file read).
    """
    path = resolve_scenario_path(str(name_or_path))
    source = str(path)
    base = default_scenario()
    reference = key_reference(base)
    user = _read_yaml(path)
    _check_known_keys(user, reference, source)
    scenario = _deep_merge(base, user)
    if "targets" in user:
        scenario["targets"] = copy.deepcopy(user["targets"])
    scenario = apply_overrides(scenario, overrides or {}, source="overrides", reference=reference)
    validate(scenario, source)
    return Scenario.from_dict(scenario, source)


def apply_overrides(scenario: dict, overrides: Mapping[str, Any], source: str, reference: dict | None = None) -> dict:
    """Set dotted keys in a scenario mapping; an unknown key raises ScenarioError naming it."""
    reference = reference if reference is not None else key_reference()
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


def flat_parameters(scenario: Scenario) -> dict[str, Any]:
    """Scalar leaves of a scenario by dotted key (what world_sim declares as ROS parameters; not the
    robots' ``robot_parameters``, which world_sim does not read)."""
    data = scenario.to_dict()
    kept = {k: v for k, v in data.items() if k not in ("targets", "robot_parameters")}
    return {k: v for k, v in _leaves(kept) if not isinstance(v, list)}

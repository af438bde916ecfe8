"""The scenario's ``robot_parameters``: robot node parameters set by a scenario (docs/architecture.md §6).

config/robot.yaml is the one home of the robot nodes' parameters: each node's own section
(``/**/<node>``) gives a parameter's default, its description and, in a leading ``[lo, hi]``, its
range; a description that starts ``a | b | c:`` lists its choices. A scenario may set any of them
under ``robot_parameters.<node>.<name>`` (in its YAML, or ``swarm_launch --set
robot_parameters.hybrid_servo.position_gain=2``): the launcher writes them into the run's
robot_params.yaml, which every robot process reads in every layout, and bench/floor.py's chain
takes them the same way (launcher.plan.robot_parameters). So a run's scenario.yaml says every
setting it ran with. The parameters the launcher derives from the scenario's own keys (``d_u``,
``sensing_range`` = ``ir.d_max``, ...) are set through those keys, not here (launcher.plan).
"""

from __future__ import annotations

import functools
import re
from collections.abc import Mapping
from typing import Any

import yaml

from swarm_tracking.core.config_files import config_dir, description_and_range, yaml_key_comments
from swarm_tracking.core.scenario.schema import ScenarioError, _check_type, _did_you_mean

#: the params file that declares the robot nodes' parameters
ROBOT_YAML = "robot.yaml"
_SECTION = "/**/"
_CHOICES = re.compile(r"^\s*([A-Za-z_]\w*(?:\s*\|\s*[A-Za-z_]\w*)+)\s*:")


def choices_of(description: str) -> tuple[str, ...] | None:
    """The choices a description lists in front (``"hybrid | ibvs | pbvs: ..."``), or None."""
    match = _CHOICES.match(description or "")
    return None if match is None else tuple(c.strip() for c in match[1].split("|"))


@functools.cache
def robot_parameter_specs() -> dict[str, dict[str, tuple[Any, tuple | None, tuple[str, ...] | None]]]:
    """node -> parameter -> (default, range or None, choices or None), from the nodes' own sections
    of config/robot.yaml (the ``/**`` section is the robot-wide values the launcher derives)."""
    path = config_dir() / ROBOT_YAML
    data = yaml.safe_load(path.read_text()) or {}
    comments = yaml_key_comments(path)
    specs: dict[str, dict[str, tuple[Any, tuple | None, tuple[str, ...] | None]]] = {}
    for section, body in data.items():
        if not section.startswith(_SECTION):
            continue
        node = section[len(_SECTION) :]
        specs[node] = {}
        for name, default in ((body or {}).get("ros__parameters") or {}).items():
            description, value_range = description_and_range(comments.get(f"{section}.ros__parameters.{name}", ""))
            specs[node][name] = (default, value_range, choices_of(description))
    return specs


def reference_tree() -> dict[str, dict[str, Any]]:
    """node -> parameter -> default: the known keys of ``robot_parameters`` (core.scenario.load's checks)."""
    return {node: {name: spec[0] for name, spec in params.items()} for node, params in robot_parameter_specs().items()}


def check_robot_parameters(value: Any, source: str) -> None:
    """Raise ScenarioError naming ``robot_parameters.<node>.<name>`` for an unknown node or parameter, a
    value of the wrong type (that of its robot.yaml default; an integer passes for a float), out of its
    range, or not one of its choices."""
    if not isinstance(value, Mapping):
        raise ScenarioError(source, "robot_parameters", f"must be a mapping of node names, got {value!r}")
    specs = robot_parameter_specs()
    for node, params in value.items():
        key = f"robot_parameters.{node}"
        if node not in specs:
            raise ScenarioError(source, key, "unknown robot node" + _did_you_mean(str(node), specs))
        if not isinstance(params, Mapping):
            raise ScenarioError(source, key, f"must be a mapping of its parameters, got {params!r}")
        for name, setting in params.items():
            dotted = f"{key}.{name}"
            if name not in specs[node]:
                raise ScenarioError(
                    source, dotted, f"unknown parameter of {node}" + _did_you_mean(str(name), specs[node])
                )
            default, value_range, choices = specs[node][name]
            _check_type(source, dotted, setting, type(default))
            if value_range is not None and not value_range[0] <= setting <= value_range[1]:
                raise ScenarioError(source, dotted, f"must be in [{value_range[0]}, {value_range[1]}], got {setting!r}")
            if choices is not None and setting not in choices:
                raise ScenarioError(source, dotted, f"must be one of {', '.join(choices)}, got {setting!r}")

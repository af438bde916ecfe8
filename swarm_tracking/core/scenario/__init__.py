"""Scenario files: load, merge, override and validate (docs/architecture.md §6).

A scenario is a YAML mapping. ``config/default.yaml`` is the reference: it lists every key,
its type (taken from the default value) and, in its trailing comments, what it means. A user
scenario names only what differs; it is merged over the default, then ROS-parameter or
command-line overrides (dotted keys such as ``robots.count``) are applied, then the whole is
validated. Every problem raises one :class:`ScenarioError` naming the file and the key, before
anything starts.

The package, one concern a module: :mod:`.schema` (the error, constraints, key tables, type
checks), :mod:`.load` (files, merge, overrides), :mod:`.validate`, :mod:`.trajectories` and
:mod:`.placement`, :mod:`.mismatch`, :mod:`.model` (the frozen :class:`Scenario` that
:func:`load_scenario` returns). This module re-exports the public API.
"""

from swarm_tracking.core.scenario.faults import (
    KINDS as FAULT_KINDS,
)
from swarm_tracking.core.scenario.faults import (
    Fault,
    FaultSchedule,
    FaultState,
    parse_fault,
    validate_faults,
)
from swarm_tracking.core.scenario.load import (
    apply_overrides,
    default_scenario,
    flat_parameters,
    key_descriptions,
    load_scenario,
    resolve_scenario_path,
)
from swarm_tracking.core.scenario.mismatch import added_robot_mismatch, robot_mismatch
from swarm_tracking.core.scenario.model import (
    Arena,
    Camera,
    Encoders,
    Ir,
    Mismatch,
    Robot,
    Robots,
    Scenario,
    Swarm,
    Target,
)
from swarm_tracking.core.scenario.placement import added_robot_pose, initial_robot_poses
from swarm_tracking.core.scenario.schema import (
    CONSTRAINTS,
    MISMATCH_CLIP,
    PARAMETER_RANGES,
    TARGET_KEYS,
    TRAJECTORY_KEYS,
    TRAJECTORY_REQUIRED,
    ScenarioError,
)
from swarm_tracking.core.scenario.trajectories import Trajectory, make_trajectory, target_trajectories
from swarm_tracking.core.scenario.validate import validate

__all__ = [
    "Arena",
    "Camera",
    "Encoders",
    "FAULT_KINDS",
    "Fault",
    "FaultSchedule",
    "FaultState",
    "Ir",
    "Mismatch",
    "Robot",
    "Robots",
    "Scenario",
    "Swarm",
    "Target",
    "CONSTRAINTS",
    "MISMATCH_CLIP",
    "PARAMETER_RANGES",
    "TARGET_KEYS",
    "TRAJECTORY_KEYS",
    "TRAJECTORY_REQUIRED",
    "ScenarioError",
    "Trajectory",
    "added_robot_mismatch",
    "added_robot_pose",
    "apply_overrides",
    "default_scenario",
    "flat_parameters",
    "initial_robot_poses",
    "key_descriptions",
    "load_scenario",
    "make_trajectory",
    "parse_fault",
    "resolve_scenario_path",
    "robot_mismatch",
    "target_trajectories",
    "validate",
    "validate_faults",
]

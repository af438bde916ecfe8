"""What swarm_launch starts: the child processes of a run, as plain data (no processes, no rclpy).

docs/architecture.md §5: one process per node (what ``ros2 run`` gives), one per robot (default: the
``robot`` executable), or K robots per process. Every child gets its namespace and parameters
on the command line the way a ROS 2 user would type them, so each line of ``swarm_launch
--dry-run`` can be pasted into a shell.

Faults (core.scenario.faults, docs/architecture.md "Faults"): a robot that a ``kill`` fault ends
has ``kill_at`` on its own process(es) (``--isolation robot`` and ``node``), which the launcher
SIGKILLs when /clock reaches it; in ``group:K`` its group process gets ``--kill /robot_i@T``
and destroys that robot's nodes itself. A robot an ``add`` fault brings in gets its own
process(es) (also in group:K) with ``start_at``: the launcher starts them when /clock reaches it.
"""

from __future__ import annotations

import math
import re
import shutil
import sys
from dataclasses import dataclass, field
from pathlib import Path

import yaml

from swarm_tracking.core.config_files import node_section
from swarm_tracking.core.scenario import Scenario, ScenarioError
from swarm_tracking.core.scenario.robot_parameters import robot_parameter_specs
from swarm_tracking.executables import EXECUTABLES
from swarm_tracking.interfaces import RECORDER_READY, START_GATE

#: The eight nodes of a robot, downstream first (each subscription exists before its publisher
#: starts sending), as in the ``robot`` host.
ROBOT_NODES = (
    "base_driver",
    "hybrid_servo",
    "local_interaction",
    "target_tracker",
    "nekf_estimator",
    "observation",
    "camera",
    "ir_scanner",
)


@dataclass(frozen=True)
class Isolation:
    """Process layout: ``node`` (8 processes a robot), ``robot`` (1 a robot) or ``group:K``."""

    kind: str
    robots_per_process: int = 1

    @staticmethod
    def parse(text: str) -> Isolation:
        if text in ("node", "robot"):
            return Isolation(text)
        match = re.fullmatch(r"group:(\d+)", text)
        if match and int(match.group(1)) >= 1:
            return Isolation("group", int(match.group(1)))
        raise ValueError(f"--isolation must be node, robot or group:K with K >= 1, got {text!r}")

    def __str__(self) -> str:
        return f"group:{self.robots_per_process}" if self.kind == "group" else self.kind


@dataclass
class ChildSpec:
    """One child process: a short name for messages, its argv, and its role."""

    name: str
    argv: list[str]
    role: str  # world | robot | recorder
    namespaces: list[str] = field(default_factory=list)
    #: simulated time (s) at which the launcher starts it (an added robot); None = at launch
    start_at: float | None = None
    #: simulated time (s) at which the launcher kills it (a kill fault, planned: not a failure)
    kill_at: float | None = None
    #: which of our executables (swarm_tracking/executables.py) argv starts: what lets the
    #: launcher fork it from its own imported code (launcher/spawn.py); None = any other command
    executable: str | None = None


def executable_argv(name: str, search_dirs: list[Path] | None = None) -> list[str]:
    """How to start one of our executables: the installed script (next to swarm_launch, as in
    a venv's bin/ or colcon's lib/swarm_tracking/), then PATH, then ``python -m``-style."""
    for directory in search_dirs if search_dirs is not None else [Path(sys.argv[0]).resolve().parent]:
        candidate = directory / name
        if candidate.is_file():
            return [str(candidate)]
    found = shutil.which(name)
    if found:
        return [found]
    module, function = EXECUTABLES[name].split(":")
    # `python -c CODE ARGS...` gives sys.argv == ["-c", *ARGS]: the name goes into argv[0], not after CODE
    code = f"import sys; sys.argv[0] = {name!r}; from {module} import {function}; sys.exit({function}())"
    return [sys.executable, "-c", code]


def robot_parameters(scenario: Scenario) -> dict:
    """The robot parameters a scenario fixes (ROS --params-file layout: ``/**`` for every node,
    ``/**/<node>`` for one node in every namespace; a plain ``<node>`` key would miss /robot_i/<node>).

    The nominal wheel radius is deliberately *not* passed: the scenario's ``robot.wheel_radius``
    is the world's true value, which the robot's model may not know (the NEKF's mismatch case).
    """
    robot, camera, swarm = scenario.robot, scenario.camera, scenario.swarm
    common = {
        "mode": scenario.mode,
        "robot_radius": float(robot.radius),
        "d_u": float(swarm.d_u),
        "max_speed": float(robot.max_speed),
        "camera_mount_x": float(camera.mount_x),
        "camera_mount_z": float(camera.mount_z),
    }
    if scenario.targets:
        common["target_radius"] = float(scenario.targets[0].radius)
    sections = {
        "/**": {"ros__parameters": common},
        node_section("ir_scanner"): {"ros__parameters": {"ir_mount_z": float(scenario.ir.height)}},
        node_section("target_tracker"): {
            "ros__parameters": {
                "sensing_range": float(scenario.ir.d_max),
                "virtual_distance": float(swarm.virtual_distance),
                "split_targets": bool(swarm.split_targets),
                "split_margin": float(swarm.split_margin),
            }
        },
        node_section("local_interaction"): {
            "ros__parameters": {
                "standoff": float(swarm.standoff),
                "attraction_gain": float(swarm.attraction_gain),
            }
        },
        node_section("hybrid_servo"): {"ros__parameters": {"translation_feedforward": bool(swarm.target_feedforward)}},
        node_section("nekf_estimator"): {"ros__parameters": {"filter": str(swarm.filter)}},
        node_section("base_driver"): {
            "ros__parameters": {
                "mass": float(robot.mass),
                "inertia": float(robot.inertia),
                "max_torque": float(robot.max_torque),
                "wheel_distance": float(robot.wheel_distance),
                "max_wheel_speed": float(robot.max_wheel_speed),
                "tick_rate": float(scenario.tick_rate),
            }
        },
    }
    # the scenario's robot_parameters (core.scenario.robot_parameters, validated with it), never over a
    # value derived above: that one is set through its own scenario key
    for node, params in scenario.robot_parameters.items():
        section = sections.setdefault(node_section(node), {"ros__parameters": {}})["ros__parameters"]
        for name, value in params.items():
            if name in section or name in common:
                raise ScenarioError(
                    scenario.source,
                    f"robot_parameters.{node}.{name}",
                    "is derived from the scenario's own keys (docs/architecture.md §6): set that key",
                )
            # an integer for a float parameter (YAML's 2 for 2.0): rclpy refuses an INTEGER for a DOUBLE
            default = robot_parameter_specs()[node][name][0]
            section[name] = float(value) if isinstance(default, float) and not isinstance(value, bool) else value
    return sections


def scenario_for_file(scenario: Scenario) -> dict:
    """The resolved scenario (Scenario.to_dict, no source), as YAML that load_scenario reads back."""
    return scenario.to_dict()


def write_yaml(path: Path, data: dict, header: str = "") -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text((header + "\n" if header else "") + yaml.safe_dump(data, sort_keys=False))
    return path


def plan_children(
    scenario: Scenario,
    isolation: Isolation,
    scenario_file: Path,
    robot_params_file: Path,
    summary_path: Path,
    record_dir: Path | None = None,
    record_args: list[str] | None = None,
    startup_timeout: float = 60.0,
    search_dirs: list[Path] | None = None,
) -> list[ChildSpec]:
    """The children of one run, in start order: recorder, robots, world last (it waits for them);
    robots added by faults come after the world (started at their ``start_at``)."""
    count = int(scenario.robots.count)
    namespaces = [f"/robot_{i}" for i in range(count)]
    kills: dict[str, float] = {}
    added: list[tuple[str, float]] = []
    for fault in scenario.faults:
        if fault.kind == "kill":
            for r in fault.robots:
                kills[f"/{r}"] = min(kills.get(f"/{r}", fault.start), fault.start)
        elif fault.kind == "add":
            added.append((f"/{fault.robots[0]}", fault.start))
    children: list[ChildSpec] = []
    if record_dir is not None:
        children.append(
            ChildSpec(
                "recorder",
                [
                    *executable_argv("swarm_record", search_dirs),
                    "--output",
                    str(record_dir),
                    "--robots",
                    str(count),  # an added robot's topics are picked up when they appear (graph poll)
                    "--ready-topic",
                    RECORDER_READY,
                    *(record_args or []),
                ],
                "recorder",
                executable="swarm_record",
            )
        )
    params = ["--params-file", str(robot_params_file)]

    def node_processes(ns: str, start_at: float | None = None) -> list[ChildSpec]:
        return [
            ChildSpec(
                f"{ns[1:]}/{node}",
                [*executable_argv(node, search_dirs), "--ros-args", "-r", f"__ns:={ns}", *params],
                "robot",
                [ns],
                start_at=start_at,
                kill_at=kills.get(ns),
                executable=node,
            )
            for node in ROBOT_NODES
        ]

    def robot_process(group: list[str], start_at: float | None = None) -> ChildSpec:
        name = group[0][1:] if len(group) == 1 else f"{group[0][1:]}..{group[-1].rsplit('_', 1)[1]}"
        if len(group) == 1:  # its own process: the launcher kills it
            kill_args, kill_at = [], kills.get(group[0])
        else:  # shared: the process ends that robot's nodes itself
            kill_args = [arg for ns in group if ns in kills for arg in ("--kill", f"{ns}@{kills[ns]:g}")]
            kill_at = None
        return ChildSpec(
            name,
            [*executable_argv("robot", search_dirs), "--namespace", *group, *kill_args, "--ros-args", *params],
            "robot",
            group,
            start_at=start_at,
            kill_at=kill_at,
            executable="robot",
        )

    if isolation.kind == "node":
        for ns in namespaces:
            children.extend(node_processes(ns))
    else:
        size = 1 if isolation.kind == "robot" else isolation.robots_per_process
        for start in range(0, count, size):
            children.append(robot_process(namespaces[start : start + size]))
    children.append(
        ChildSpec(
            "world_sim",
            [
                *executable_argv("world_sim", search_dirs),
                "--ros-args",
                "-p",
                f"scenario:={scenario_file}",
                "-p",
                f"wait_for_robots:={count}",
                "-p",
                f"startup_timeout:={float(startup_timeout)}",
                "-p",
                f"start_gate:={START_GATE}",
                "-p",
                f"summary_path:={summary_path}",
                "-p",
                "print_summary:=false",
            ],
            "world",
            executable="world_sim",
        )
    )
    for ns, start_at in added:  # its own process(es) in every layout, started when /clock reaches start_at
        children.extend(node_processes(ns, start_at) if isolation.kind == "node" else [robot_process([ns], start_at)])
    return children


def process_count(robots: int, isolation: Isolation) -> int:
    """Robot processes of a layout (the DDS participants they cost)."""
    if isolation.kind == "node":
        return robots * len(ROBOT_NODES)
    return math.ceil(robots / (1 if isolation.kind == "robot" else isolation.robots_per_process))

"""``--help`` / ``-h`` of the node executables: usage, the node's docstring, its parameters
(default, range, read_only or dynamic, description, from config/) and the ``--ros-args`` form.
Nothing here starts rclpy."""

from __future__ import annotations

import sys

ROS_ARGS_FORM = """ROS arguments (after --ros-args, as `ros2 run swarm_tracking {name}` passes them):
  -r __ns:=/robot_0            namespace (a robot's nodes live in /robot_i)
  -p NAME:=VALUE               one parameter
  --params-file FILE           parameters from a YAML file ({section} section, or /** for every node)
  -r FROM:=TO                  remap a topic, e.g. -r tf:=/tf -r tf_static:=/tf_static"""


def help_requested(argv) -> bool:
    """-h / --help among the program's own arguments (before --ros-args)."""
    own = list(argv[1:])
    if "--ros-args" in own:
        own = own[: own.index("--ros-args")]
    return "-h" in own or "--help" in own


def _table(rows: list[tuple[str, object, str, str, str]]) -> str:
    width = max((len(r[0]) for r in rows), default=0)
    lines = []
    for name, value, value_range, kind, description in rows:
        extra = ", ".join(x for x in (value_range, kind) if x)
        lines.append(f"  {name:<{width}}  {value!r}  ({extra})  {description}")
    return "\n".join(lines)


def node_usage(node_class) -> str:
    """The help of one robot node executable (its module's name is the node's name)."""
    from swarm_tracking.core.config_files import node_parameter_defaults, node_section

    module = sys.modules[node_class.__module__]
    name = node_class.__module__.rsplit(".", 1)[-1]
    dynamic = getattr(node_class, "DYNAMIC_PARAMETERS", frozenset())
    rows = []
    for key, (value, description, value_range) in sorted(node_parameter_defaults(name).items()):
        text = description if description != key else ""
        if value_range is not None:
            text = text.split("]", 1)[1].strip(" ,") if text.startswith("[") else text
        rows.append(
            (
                key,
                value,
                f"range [{value_range[0]}, {value_range[1]}]" if value_range else "",
                "dynamic" if key in dynamic else "read_only",
                text,
            )
        )
    return "\n".join(
        [
            f"usage: {name} [-h] [--ros-args -r __ns:=/robot_N [-p NAME:=VALUE ...] [--params-file FILE]]",
            "",
            (module.__doc__ or "").strip(),
            "",
            f"parameters (config/robot.yaml; read_only ones are fixed at start-up, dynamic ones take effect on the"
            f" next tick after `ros2 param set /robot_N/{name} NAME VALUE`):",
            _table(rows),
            "",
            ROS_ARGS_FORM.format(name=name, section=node_section(name)),
        ]
    )


def world_sim_usage(doc: str, own: dict[str, tuple[object, str]]) -> str:
    """The help of world_sim: its own parameters and every scalar scenario key (config/default.yaml)."""
    from swarm_tracking.core.scenario import (
        PARAMETER_RANGES,
        flat_parameters,
        key_descriptions,
        load_scenario,
        resolve_scenario_path,
    )

    scenario = load_scenario(resolve_scenario_path("default"))
    descriptions = key_descriptions()
    rows = [(k, v, "", "read_only", d) for k, (v, d) in own.items()]
    for key, value in flat_parameters(scenario).items():
        value_range = PARAMETER_RANGES.get(key)
        rows.append(
            (
                key,
                value,
                f"range [{value_range[0]}, {value_range[1]}]" if value_range else "",
                "read_only",
                descriptions.get(key, ""),
            )
        )
    return "\n".join(
        [
            "usage: world_sim [-h] [--ros-args [-p NAME:=VALUE ...] [--params-file FILE]]",
            "",
            (doc or "").strip(),
            "",
            "parameters (all read_only: the world is built from them at start-up; scenario keys by dotted name, "
            "defaults of config/default.yaml):",
            _table(rows),
            "",
            ROS_ARGS_FORM.format(name="world_sim", section="/**/world_sim"),
        ]
    )

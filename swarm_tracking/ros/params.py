"""Declared ROS parameters from config/ defaults (descriptions taken from the YAML comments).

A parameter is either ``read_only`` (it shapes something built once, e.g. a filter or the
world: rclpy refuses to set it after start-up) or dynamic: the node's set-parameters
callback (:func:`watch_parameters`) checks the new value and the node reads it on its next
tick. ``--params-file`` / ``-p`` overrides apply to both kinds at start-up.
"""

from __future__ import annotations

from collections.abc import Callable, Collection, Mapping
from typing import Any

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, SetParametersResult


def descriptor(
    name: str,
    description: str,
    value_range: tuple[float, float] | None = None,
    dynamic: bool = False,
    read_only: bool = False,
) -> ParameterDescriptor:
    """A ParameterDescriptor with a description and, for numbers, an inclusive range."""
    desc = ParameterDescriptor(name=name, description=description, dynamic_typing=dynamic, read_only=read_only)
    if value_range is not None:
        low, high = value_range
        if isinstance(low, int) and isinstance(high, int):
            desc.integer_range = [IntegerRange(from_value=low, to_value=high, step=0)]
        else:
            desc.floating_point_range = [FloatingPointRange(from_value=float(low), to_value=float(high), step=0.0)]
        desc.additional_constraints = f"range [{low}, {high}]"
    return desc


def declare_all(
    node,
    defaults: Mapping[str, Any],
    descriptions: Mapping[str, str],
    ranges: Mapping[str, tuple] | None = None,
    dynamic: bool = False,
    changeable: Collection[str] | None = None,
) -> dict[str, Any]:
    """Declare every default as a parameter (overridable with --ros-args -p / --params-file);
    return the resulting values by name.

    ``changeable``: the names that may change at run time; every other one is declared
    read_only (None: all read_only)."""
    ranges = ranges or {}
    changeable = frozenset(changeable or ())
    node.declare_parameters(
        "",
        [
            (
                name,
                value,
                descriptor(
                    name, descriptions.get(name, name), ranges.get(name), dynamic, read_only=name not in changeable
                ),
            )
            for name, value in defaults.items()
        ],
    )
    return {name: node.get_parameter(name).value for name in defaults}


def watch_parameters(
    node, apply: Callable[[str, Any], None], check: Callable[[str, Any], str | None] | None = None
) -> None:
    """Dynamic parameters take effect through an on-set-parameters callback: ``check(name,
    value)`` may return a reason to refuse; otherwise ``apply(name, value)`` stores the value
    (rclpy has already checked type, range and read_only from the descriptor)."""

    def on_set(parameters) -> SetParametersResult:
        for parameter in parameters:
            reason = check(parameter.name, parameter.value) if check else None
            if reason:
                return SetParametersResult(successful=False, reason=f"{parameter.name}: {reason}")
        for parameter in parameters:
            apply(parameter.name, parameter.value)
        return SetParametersResult(successful=True)

    node.add_on_set_parameters_callback(on_set)

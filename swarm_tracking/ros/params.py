"""Declared ROS parameters from config/ defaults (descriptions taken from the YAML comments)."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor


def descriptor(
    name: str, description: str, value_range: tuple[float, float] | None = None, dynamic: bool = False
) -> ParameterDescriptor:
    """A ParameterDescriptor with a description and, for numbers, an inclusive range."""
    desc = ParameterDescriptor(name=name, description=description, dynamic_typing=dynamic)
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
) -> dict[str, Any]:
    """Declare every default as a parameter (overridable with --ros-args -p / --params-file);
    return the resulting values by name."""
    ranges = ranges or {}
    node.declare_parameters(
        "",
        [
            (name, value, descriptor(name, descriptions.get(name, name), ranges.get(name), dynamic))
            for name, value in defaults.items()
        ],
    )
    return {name: node.get_parameter(name).value for name in defaults}

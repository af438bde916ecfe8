"""The scenario schema: its error, the constraints beyond a key's type, parameter ranges, the
keys of targets and trajectories, and the type checks that name the key (docs/architecture.md §6).

The reference for every key and its type is ``config/default.yaml`` (core.scenario.load)."""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np


class ScenarioError(ValueError):
    """A scenario problem: ``<file>: <key>: <what is wrong>``."""

    def __init__(self, source: str, key: str, problem: str):
        self.source, self.key, self.problem = source, key, problem
        super().__init__(f"{source}: {key}: {problem}")


_Check = Callable[[Any], bool]


def _positive(v):
    return v > 0


def _non_negative(v):
    return v >= 0


def _probability(v):
    return 0 <= v < 1


CONSTRAINTS: dict[str, tuple[_Check, str]] = {
    "seed": (_non_negative, "must be >= 0"),
    "duration": (_positive, "must be > 0"),
    "mode": (lambda v: v in ("lockstep", "realtime"), "must be 'lockstep' or 'realtime'"),
    "real_time_factor": (_positive, "must be > 0"),
    "tick_rate": (lambda v: 0 < v <= 1000, "must be in (0, 1000] Hz"),
    "physics_substeps": (lambda v: 1 <= v <= 1000, "must be in [1, 1000]"),
    "lockstep_timeout": (_positive, "must be > 0"),
    "wait_for_robots": (_non_negative, "must be >= 0"),
    "startup_timeout": (_non_negative, "must be >= 0"),
    "arena.width": (_positive, "must be > 0"),
    "arena.height": (_positive, "must be > 0"),
    "arena.wall_height": (_positive, "must be > 0"),
    "robot.radius": (_positive, "must be > 0"),
    "robot.height": (_positive, "must be > 0"),
    "robot.mass": (_positive, "must be > 0"),
    "robot.inertia": (_positive, "must be > 0"),
    "robot.wheel_radius": (_positive, "must be > 0"),
    "robot.wheel_distance": (_positive, "must be > 0"),
    "robot.max_wheel_speed": (_positive, "must be > 0"),
    "robot.max_speed": (_positive, "must be > 0"),
    "robot.max_torque": (_positive, "must be > 0"),
    "robot.wheel_friction": (_non_negative, "must be >= 0"),
    "robot.wheel_slip": (_probability, "must be in [0, 1)"),
    "robots.count": (lambda v: 0 <= v <= 1000, "must be in [0, 1000]"),
    "robots.placement": (lambda v: v in ("random", "explicit"), "must be 'random' or 'explicit'"),
    "robots.min_separation": (_non_negative, "must be >= 0"),
    "ir.cells": (lambda v: 8 <= v <= 3600, "must be in [8, 3600]"),
    "ir.height": (_positive, "must be > 0"),
    "ir.d_min": (_non_negative, "must be >= 0"),
    "ir.d_max": (_positive, "must be > 0"),
    "ir.range_noise_std": (_non_negative, "must be >= 0"),
    "ir.dropout_prob": (_probability, "must be in [0, 1)"),
    "camera.width": (lambda v: 8 <= v <= 4096, "must be in [8, 4096] px"),
    "camera.height": (lambda v: 8 <= v <= 4096, "must be in [8, 4096] px"),
    "camera.hfov": (lambda v: 0 < v < math.pi, "must be in (0, pi) rad"),
    "camera.mount_x": (_non_negative, "must be >= 0"),
    "camera.mount_z": (_positive, "must be > 0"),
    "camera.pixel_noise_std": (_non_negative, "must be >= 0"),
    "camera.max_range": (_positive, "must be > 0"),
    "encoders.speed_noise_std": (_non_negative, "must be >= 0"),
    "swarm.d_u": (_positive, "must be > 0"),
    "swarm.virtual_distance": (_non_negative, "must be >= 0 (0 = d_u)"),
    "swarm.split_margin": (_non_negative, "must be >= 0 (0 = off)"),
    "swarm.attraction_gain": (_non_negative, "must be >= 0"),
    "swarm.filter": (lambda v: v in ("nekf", "ekf"), "must be 'nekf' or 'ekf'"),
    "mismatch.wheel_radius_error": (lambda v: 0 <= v <= 0.1, "must be in [0, 0.1] (a relative std)"),
    "mismatch.wheel_slip": (_probability, "must be in [0, 1)"),
    "mismatch.encoder_scale_error": (lambda v: 0 <= v <= 0.1, "must be in [0, 0.1] (a relative std)"),
}

#: Numeric ranges for ROS parameter descriptors (from, to), where a key has a natural one.
PARAMETER_RANGES: dict[str, tuple[float, float]] = {
    "robot.wheel_slip": (0.0, 0.99),
    "mismatch.wheel_slip": (0.0, 0.99),
    "mismatch.wheel_radius_error": (0.0, 0.1),
    "mismatch.encoder_scale_error": (0.0, 0.1),
    "ir.dropout_prob": (0.0, 0.99),
    "tick_rate": (0.1, 1000.0),
    "physics_substeps": (1, 1000),
    "robots.count": (0, 1000),
    "camera.hfov": (0.01, 3.1),
    "ir.cells": (8, 3600),
}

#: mismatch draws (wheel radius and encoder scale errors) are clipped at this many standard deviations
MISMATCH_CLIP = 3.0

TRAJECTORY_KEYS: dict[str, dict[str, type]] = {
    "line": {"type": str, "start": list, "velocity": list},
    "circle": {"type": str, "center": list, "radius": float, "speed": float, "phase": float, "clockwise": bool},
    "waypoints": {"type": str, "points": list, "speed": float, "loop": bool},
}
TRAJECTORY_REQUIRED: dict[str, set[str]] = {
    "line": {"start", "velocity"},
    "circle": {"center", "radius", "speed"},
    "waypoints": {"points", "speed"},
}
TARGET_KEYS = {"appearance": str, "radius": float, "trajectory": dict}


def _did_you_mean(key: str, ref: Any) -> str:
    if not isinstance(ref, dict):
        return ""
    import difflib

    close = difflib.get_close_matches(key, list(ref), n=1)
    return f" (did you mean {close[0]!r}?)" if close else f" (known: {', '.join(ref)})"


def _leaves(tree: dict, prefix: str = "") -> Iterator[tuple[str, Any]]:
    for key, value in tree.items():
        if isinstance(value, dict):
            yield from _leaves(value, f"{prefix}{key}.")
        else:
            yield f"{prefix}{key}", value


def _get(tree: dict, dotted: str) -> Any:
    for part in dotted.split("."):
        tree = tree[part]
    return tree


def _type_ok(value: Any, expected: type) -> bool:
    if expected is float:
        return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
    if expected is int:
        return isinstance(value, int) and not isinstance(value, bool)
    return isinstance(value, expected)


def _type_name(expected: type) -> str:
    return {
        float: "a number",
        int: "an integer",
        str: "a string",
        bool: "true or false",
        list: "a list",
        dict: "a mapping",
    }[expected]


def _check_type(source: str, key: str, value: Any, expected: type) -> None:
    if not _type_ok(value, expected):
        raise ScenarioError(source, key, f"must be {_type_name(expected)}, got {value!r}")


def _check_point(source: str, key: str, value: Any, length: int = 2) -> np.ndarray:
    if not isinstance(value, list) or len(value) != length or not all(_type_ok(v, float) for v in value):
        raise ScenarioError(source, key, f"must be a list of {length} numbers, got {value!r}")
    return np.asarray(value, dtype=float)

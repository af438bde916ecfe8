"""Fault injection: one representation for the launcher's ``--fault`` and a scenario's ``faults:``
(docs/architecture.md "Faults", issue 11 §1).

A fault is ``Fault(kind, robots, start, end, value)``:

- ``kill``: from the first tick with t >= start the robot is dead (world_sim stops waiting for it
  and applies no torque; its body stays in the world) and the launcher kills its process(es);
- ``freeze``: from start its driver is stuck: the robot stays live (world_sim still waits for
  its commands) but they are ignored and its wheels are locked;
- ``ir_dropout`` / ``camera_dropout``: during [start, end] (end None = to the end of the run)
  each IR cell / each camera frame of the robots drops with probability ``value`` (default 1);
- ``noise``: during [start, end] the robots' sensor noise std (IR range, pixel, encoder) is
  multiplied by ``value``;
- ``target_speed``: target index i (``robots`` holds target indices) moves along its trajectory
  at ``value`` m/s from start (the trajectory's time is reparametrised: its position stays
  continuous). It may exceed robot.max_speed, which a scenario's own targets may not;
- ``add``: a robot (the next index after robots.count and any earlier add) enters at start.

The CLI form is ``KIND:ROBOTS@T[-T2][:VALUE]``, e.g. ``kill:robot_2,robot_7@40``,
``ir_dropout:robot_4@20-35:0.5``, ``target_speed:0@30:0.9``. :func:`parse_fault` turns it into
the scenario mapping; :func:`validate_faults` checks a scenario's list and names the offending
field (``faults[1].start: must be >= 0``); :class:`FaultSchedule` says which faults act at
tick k (pure, so a lockstep run stays a function of scenario and seed).
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from swarm_tracking.core.scenario.schema import ScenarioError

#: every kind, and what its ``value`` means (None: takes no value)
KINDS: dict[str, str | None] = {
    "kill": None,
    "freeze": None,
    "ir_dropout": "drop probability of each IR cell, in [0, 1] (default 1)",
    "camera_dropout": "drop probability of each camera frame, in [0, 1] (default 1)",
    "noise": "factor on the robot's sensor noise std (IR range, pixel, encoder), >= 0",
    "target_speed": "the target's new speed along its trajectory, m/s, >= 0",
    "add": None,
}
#: kinds with a window [start, end]; the others act from start to the end of the run
WINDOWED = frozenset({"ir_dropout", "camera_dropout", "noise"})
#: kinds whose value has a default
VALUE_DEFAULTS = {"ir_dropout": 1.0, "camera_dropout": 1.0}
FAULT_KEYS = ("kind", "robots", "start", "end", "value")
_ROBOT_NAME = re.compile(r"robot_(\d+)")


@dataclass(frozen=True)
class Fault:
    """One fault. ``robots``: robot names (``robot_3``) or, for target_speed, target indices;
    ``start``/``end`` in simulated seconds (end None = to the end); ``value`` as :data:`KINDS`."""

    kind: str
    robots: tuple[str | int, ...]
    start: float
    end: float | None = None
    value: float | None = None

    def to_dict(self) -> dict[str, Any]:
        """The scenario layout: ``{kind, robots: [...], start, end, value}`` (the report relies on it)."""
        return {
            "kind": self.kind,
            "robots": list(self.robots),
            "start": float(self.start),
            "end": None if self.end is None else float(self.end),
            "value": None if self.value is None else float(self.value),
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> Fault:
        """From a validated mapping (:func:`validate_faults` has normalised it)."""
        end, value = data.get("end"), data.get("value")
        return cls(
            str(data["kind"]),
            tuple(data["robots"]),
            float(data["start"]),
            None if end is None else float(end),
            None if value is None else float(value),
        )

    def active(self, t: float) -> bool:
        """The fault acts at time t (s)."""
        return t >= self.start and (self.end is None or t <= self.end)

    @property
    def robot_indices(self) -> tuple[int, ...]:
        """Robot indices (robot kinds) or target indices (target_speed)."""
        return tuple(int(r) if isinstance(r, int) else robot_index(r) for r in self.robots)


def robot_index(name: str) -> int:
    match = _ROBOT_NAME.fullmatch(str(name))
    if not match:
        raise ValueError(f"not a robot name: {name!r}")
    return int(match.group(1))


# --------------------------------------------------------------------------- the CLI form


def _number(text: str, what: str, source: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise ScenarioError(source, what, f"{text!r} is not a number") from None
    if not math.isfinite(value):
        raise ScenarioError(source, what, f"{text!r} is not a finite number")
    return value


def parse_fault(text: str, source: str = "--fault") -> dict[str, Any]:
    """``KIND:ROBOTS@T[-T2][:VALUE]`` -> the scenario mapping ``{kind, robots, start, end, value}``.

    ROBOTS is a comma list of robot names (``robot_2``) or indices (``2``); for target_speed,
    target indices. The mapping still goes through :func:`validate_faults` with the scenario.
    """
    where = f"{source} {text!r}"
    kind, sep, rest = text.partition(":")
    if not sep or "@" not in rest:
        raise ScenarioError(where, "format", "expected KIND:ROBOTS@T[-T2][:VALUE], e.g. kill:robot_2@40")
    kind = kind.strip()
    if kind not in KINDS:
        raise ScenarioError(where, "kind", f"unknown fault kind {kind!r} (known: {', '.join(KINDS)})")
    robots_text, _, when = rest.partition("@")
    when, _, value_text = when.partition(":")
    robots: list[str | int] = []
    for item in (r.strip() for r in robots_text.split(",")):
        if not item:
            raise ScenarioError(where, "robots", "empty robot in the list")
        if re.fullmatch(r"\d+", item):
            robots.append(int(item) if kind == "target_speed" else f"robot_{int(item)}")
        else:
            robots.append(item)
    match = re.fullmatch(r"\s*([^-\s]+)\s*(?:-\s*([^-\s]+)\s*)?", when)
    if not match:
        raise ScenarioError(where, "time", f"expected T or T-T2 after '@', got {when!r}")
    start = _number(match.group(1), "start", where)
    end = None if match.group(2) is None else _number(match.group(2), "end", where)
    value = None if not value_text else _number(value_text, "value", where)
    return {"kind": kind, "robots": robots, "start": start, "end": end, "value": value}


# --------------------------------------------------------------------------- validation


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def validate_faults(scenario: dict, source: str, target_speeds: Sequence[float] | None = None) -> list[dict]:
    """Check ``scenario["faults"]`` and return it normalised (floats, default values filled in).

    ``target_speeds``: each scenario target's speed (m/s), to refuse retiming a still target.
    Raises ScenarioError naming the field: ``faults[1].start: must be >= 0``.
    """
    faults = scenario.get("faults")
    if faults is None:
        return []
    if not isinstance(faults, list):
        raise ScenarioError(source, "faults", f"must be a list of faults, got {faults!r}")
    count = int(scenario["robots"]["count"])
    duration = float(scenario["duration"])
    n_targets = len(scenario.get("targets") or [])
    added: dict[int, float] = {}  # index -> the time it enters
    out = []
    for i, fault in enumerate(faults):
        key = f"faults[{i}]"
        if not isinstance(fault, dict):
            raise ScenarioError(source, key, f"must be a mapping with {', '.join(FAULT_KEYS)}, got {fault!r}")
        for name in fault:
            if name not in FAULT_KEYS:
                raise ScenarioError(source, f"{key}.{name}", f"unknown key (known: {', '.join(FAULT_KEYS)})")
        for name in ("kind", "robots", "start"):
            if name not in fault:
                raise ScenarioError(source, f"{key}.{name}", "missing")
        kind = fault["kind"]
        if kind not in KINDS:
            raise ScenarioError(source, f"{key}.kind", f"unknown fault kind {kind!r} (known: {', '.join(KINDS)})")
        start, end, value = fault["start"], fault.get("end"), fault.get("value")
        if not _is_number(start):
            raise ScenarioError(source, f"{key}.start", f"must be a number (simulated seconds), got {start!r}")
        if start < 0:
            raise ScenarioError(source, f"{key}.start", f"must be >= 0, got {start!r}")
        if start >= duration:
            raise ScenarioError(source, f"{key}.start", f"{start} s is not before the run's end (duration {duration})")
        if end is not None:
            if kind not in WINDOWED:
                raise ScenarioError(
                    source, f"{key}.end", f"a {kind} fault has no end (only {', '.join(sorted(WINDOWED))})"
                )
            if not _is_number(end) or end <= start:
                raise ScenarioError(source, f"{key}.end", f"must be a number after start ({start}), got {end!r}")
        meaning = KINDS[kind]
        if meaning is None and value is not None:
            raise ScenarioError(source, f"{key}.value", f"a {kind} fault takes no value, got {value!r}")
        if meaning is not None:
            if value is None:
                value = VALUE_DEFAULTS.get(kind)
                if value is None:
                    raise ScenarioError(source, f"{key}.value", f"missing: {meaning}")
            if not _is_number(value):
                raise ScenarioError(source, f"{key}.value", f"must be a number ({meaning}), got {value!r}")
            if kind in ("ir_dropout", "camera_dropout") and not 0 <= value <= 1:
                raise ScenarioError(source, f"{key}.value", f"must be in [0, 1] ({meaning}), got {value!r}")
            if value < 0:
                raise ScenarioError(source, f"{key}.value", f"must be >= 0 ({meaning}), got {value!r}")
        robots = fault["robots"]
        if not isinstance(robots, list) or not robots:
            raise ScenarioError(source, f"{key}.robots", f"must be a non-empty list, got {robots!r}")
        normalised: list[str | int] = []
        for j, robot in enumerate(robots):
            where = f"{key}.robots[{j}]"
            if kind == "target_speed":
                if isinstance(robot, bool) or not isinstance(robot, int) or not 0 <= robot < n_targets:
                    raise ScenarioError(source, where, f"must be a target index in [0, {n_targets}), got {robot!r}")
                if target_speeds is not None and target_speeds[robot] <= 0:
                    raise ScenarioError(source, where, f"target {robot} does not move: its speed cannot be retimed")
                normalised.append(robot)
                continue
            if isinstance(robot, int) and not isinstance(robot, bool):
                robot = f"robot_{robot}"
            if not isinstance(robot, str) or not _ROBOT_NAME.fullmatch(robot):
                raise ScenarioError(source, where, f"must be a robot name such as robot_2, got {robot!r}")
            index = robot_index(robot)
            if kind == "add":
                expected = count + len(added)
                if len(robots) != 1:
                    raise ScenarioError(source, f"{key}.robots", "an add fault adds one robot")
                if index != expected:
                    raise ScenarioError(
                        source, where, f"the next added robot is robot_{expected} (robots.count {count}), got {robot}"
                    )
                if added and start < max(added.values()):
                    raise ScenarioError(source, f"{key}.start", "adds must come in time order")
                added[index] = float(start)
            elif index >= count:
                if index not in added:
                    raise ScenarioError(
                        source, where, f"no such robot: robots.count is {count} and no earlier fault adds {robot}"
                    )
                if start < added[index]:
                    raise ScenarioError(source, f"{key}.start", f"{robot} enters only at {added[index]} s")
            normalised.append(robot)
        out.append(
            {
                "kind": kind,
                "robots": normalised,
                "start": float(start),
                "end": None if end is None else float(end),
                "value": None if value is None else float(value),
            }
        )
    return out


# --------------------------------------------------------------------------- the schedule


def first_tick_at(t: float, dt_ns: int) -> int:
    """The first tick k with t_k = k dt >= t (ticks are exact integers of ns)."""
    t_ns = int(round(t * 1e9))
    return -(-t_ns // dt_ns)


@dataclass(frozen=True)
class FaultState:
    """What the faults do at one tick, by robot index."""

    dead: frozenset[int] = frozenset()
    frozen: frozenset[int] = frozenset()
    ir_dropout: Mapping[int, float] | None = None
    camera_dropout: Mapping[int, float] | None = None
    noise: Mapping[int, float] | None = None


class FaultSchedule:
    """Which faults act at tick k (``t_k = k dt_ns``); pure, built once from the scenario's faults.

    A fault acts from its start tick (the first tick with t_k >= start) through the last tick
    with t_k <= end. Several dropouts of one robot combine as independent drops; noise factors
    multiply.
    """

    def __init__(self, faults: Sequence[Fault], dt_ns: int, robot_count: int):
        self.faults = tuple(faults)
        self.dt_ns = int(dt_ns)
        self.robot_count = int(robot_count)
        self.start_ticks = [first_tick_at(f.start, self.dt_ns) for f in self.faults]
        self.end_ticks = [None if f.end is None else int(round(f.end * 1e9)) // self.dt_ns for f in self.faults]
        self.has_camera_dropout = any(f.kind == "camera_dropout" for f in self.faults)

    def __bool__(self) -> bool:
        return bool(self.faults)

    def acting(self, tick: int) -> list[int]:
        """Indices of the faults acting at ``tick``."""
        return [
            i
            for i, (s, e) in enumerate(zip(self.start_ticks, self.end_ticks))
            if tick >= s and (e is None or tick <= e)
        ]

    def starting(self, tick: int) -> list[int]:
        """Indices of the faults whose first tick is ``tick``."""
        return [i for i, s in enumerate(self.start_ticks) if s == tick]

    def kill_ticks(self) -> dict[int, int]:
        """Robot index -> the tick it dies at (its first kill)."""
        out: dict[int, int] = {}
        for fault, tick in zip(self.faults, self.start_ticks):
            if fault.kind == "kill":
                for r in fault.robot_indices:
                    out[r] = min(out.get(r, tick), tick)
        return out

    def adds(self) -> list[tuple[int, int]]:
        """(tick, robot index) of every add, in order."""
        return [(tick, f.robot_indices[0]) for f, tick in zip(self.faults, self.start_ticks) if f.kind == "add"]

    def state(self, tick: int) -> FaultState:
        dead: set[int] = set()
        frozen: set[int] = set()
        keep_ir: dict[int, float] = {}
        keep_cam: dict[int, float] = {}
        noise: dict[int, float] = {}
        for i in self.acting(tick):
            fault = self.faults[i]
            if fault.kind == "target_speed" or fault.kind == "add":
                continue
            for r in fault.robot_indices:
                if fault.kind == "kill":
                    dead.add(r)
                elif fault.kind == "freeze":
                    frozen.add(r)
                elif fault.kind == "ir_dropout":
                    keep_ir[r] = keep_ir.get(r, 1.0) * (1.0 - float(fault.value or 0.0))
                elif fault.kind == "camera_dropout":
                    keep_cam[r] = keep_cam.get(r, 1.0) * (1.0 - float(fault.value or 0.0))
                elif fault.kind == "noise":
                    noise[r] = noise.get(r, 1.0) * float(fault.value if fault.value is not None else 1.0)
        return FaultState(
            frozenset(dead),
            frozenset(frozen),
            {r: 1.0 - k for r, k in keep_ir.items()} or None,
            {r: 1.0 - k for r, k in keep_cam.items()} or None,
            noise or None,
        )


def per_robot(values: Mapping[int, float] | None, count: int, default: float) -> np.ndarray | None:
    """(count,) array of ``values`` by robot index, ``default`` elsewhere; None when ``values`` is empty."""
    if not values:
        return None
    out = np.full(count, float(default))
    for r, v in values.items():
        if 0 <= r < count:
            out[r] = v
    return out

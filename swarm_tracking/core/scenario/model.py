"""The loaded scenario as frozen dataclasses: one field per key of ``config/default.yaml``
(docs/architecture.md §6).

:func:`~swarm_tracking.core.scenario.load.load_scenario` validates the merged mapping, then builds a
:class:`Scenario` from it; readers use attributes (``scenario.robot.radius``). Lists of the YAML become
tuples, a target's trajectory spec a read-only mapping. :meth:`Scenario.to_dict` gives the YAML layout
back (what the launcher writes beside a run); :meth:`Scenario.with_overrides` applies dotted keys and
validates again, as ``load_scenario(name, overrides)`` does.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass
from types import MappingProxyType
from typing import Any

from swarm_tracking.core.scenario.faults import Fault


def _freeze(value: Any) -> Any:
    if isinstance(value, Mapping):
        return MappingProxyType({k: _freeze(v) for k, v in value.items()})
    if isinstance(value, (list, tuple)):
        return tuple(_freeze(v) for v in value)
    return value


def _thaw(value: Any) -> Any:
    if isinstance(value, Mapping):
        return {k: _thaw(v) for k, v in value.items()}
    if isinstance(value, tuple):
        return [_thaw(v) for v in value]
    return value


class _Section:
    """A ``key: mapping`` section of the scenario; fields named as its keys."""

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]):
        return cls(**{f.name: _freeze(data[f.name]) for f in dataclasses.fields(cls)})  # type: ignore[arg-type]

    def to_dict(self) -> dict[str, Any]:
        return {f.name: _thaw(getattr(self, f.name)) for f in dataclasses.fields(self)}  # type: ignore[arg-type]


@dataclass(frozen=True)
class Arena(_Section):
    width: float
    height: float
    wall_height: float


@dataclass(frozen=True)
class Robot(_Section):
    radius: float
    height: float
    mass: float
    inertia: float
    wheel_radius: float
    wheel_distance: float
    max_wheel_speed: float
    max_speed: float
    max_torque: float
    wheel_friction: float
    wheel_slip: float


@dataclass(frozen=True)
class Robots(_Section):
    count: int
    placement: str
    placement_box: tuple[float, ...]
    min_separation: float
    poses: tuple[Any, ...]


@dataclass(frozen=True)
class Target(_Section):
    appearance: str
    radius: float
    #: the trajectory spec (read-only mapping: type and its keys, core.scenario.trajectories)
    trajectory: Mapping[str, Any]

    def trajectory_spec(self) -> dict[str, Any]:
        """The trajectory as the YAML mapping (lists), what make_trajectory reads."""
        return _thaw(self.trajectory)


@dataclass(frozen=True)
class Ir(_Section):
    cells: int
    height: float
    d_min: float
    d_max: float
    range_noise_std: float
    dropout_prob: float


@dataclass(frozen=True)
class Camera(_Section):
    width: int
    height: int
    hfov: float
    mount_x: float
    mount_z: float
    pixel_noise_std: float
    max_range: float


@dataclass(frozen=True)
class Swarm(_Section):
    d_u: float
    target_feedforward: bool
    standoff: float
    virtual_distance: float
    attraction_gain: float
    split_targets: bool
    split_margin: float
    filter: str


@dataclass(frozen=True)
class Encoders(_Section):
    speed_noise_std: float


@dataclass(frozen=True)
class Mismatch(_Section):
    enabled: bool
    wheel_radius_error: float
    wheel_slip: float
    encoder_scale_error: float


_SECTIONS: dict[str, type[_Section]] = {
    "arena": Arena,
    "robot": Robot,
    "robots": Robots,
    "ir": Ir,
    "camera": Camera,
    "swarm": Swarm,
    "encoders": Encoders,
    "mismatch": Mismatch,
}


@dataclass(frozen=True)
class Scenario:
    """A validated scenario (config/default.yaml layout); ``source`` is the file it was read from."""

    name: str
    seed: int
    duration: float
    mode: str
    real_time_factor: float
    tick_rate: float
    physics_substeps: int
    lockstep_timeout: float
    wait_for_robots: int
    startup_timeout: float
    arena: Arena
    robot: Robot
    robots: Robots
    targets: tuple[Target, ...]
    ir: Ir
    camera: Camera
    swarm: Swarm
    encoders: Encoders
    mismatch: Mismatch
    #: robot node parameters the scenario sets, node -> name -> value (core.scenario.robot_parameters)
    robot_parameters: Mapping[str, Mapping[str, Any]] = dataclasses.field(default_factory=lambda: MappingProxyType({}))
    #: injected faults (core.scenario.faults), in the order of the file then of --fault
    faults: tuple[Fault, ...] = ()
    source: str = "scenario"

    @property
    def tick_count(self) -> int:
        """The ticks of a whole run: ``duration`` s at ``tick_rate`` Hz, to the nearest tick."""
        return int(round(self.duration * self.tick_rate))

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], source: str) -> Scenario:
        """From a validated mapping (core.scenario.validate has checked every key)."""
        values: dict[str, Any] = {}
        for f in dataclasses.fields(cls):
            if f.name == "source":
                continue
            if f.name == "targets":
                values["targets"] = tuple(Target.from_dict(t) for t in data.get("targets") or [])
            elif f.name == "faults":
                values["faults"] = tuple(Fault.from_dict(x) for x in data.get("faults") or [])
            elif f.name == "robot_parameters":
                values["robot_parameters"] = _freeze(data.get("robot_parameters") or {})
            elif f.name in _SECTIONS:
                values[f.name] = _SECTIONS[f.name].from_dict(data[f.name])
            else:
                values[f.name] = data[f.name]
        return cls(source=source, **values)

    def to_dict(self) -> dict[str, Any]:
        """The YAML layout of config/default.yaml (plain dicts and lists, no ``source``)."""
        out: dict[str, Any] = {}
        for f in dataclasses.fields(self):
            value = getattr(self, f.name)
            if f.name == "source":
                continue
            if f.name == "targets":
                out["targets"] = [t.to_dict() for t in value]
            elif f.name == "faults":
                out["faults"] = [x.to_dict() for x in value]
            elif f.name == "robot_parameters":
                out["robot_parameters"] = _thaw(value)
            elif isinstance(value, _Section):
                out[f.name] = value.to_dict()
            else:
                out[f.name] = value
        return out

    def with_overrides(self, overrides: Mapping[str, Any], source: str = "overrides") -> Scenario:
        """A new scenario with dotted keys set (``{"robots.count": 3}``), validated again."""
        from swarm_tracking.core.scenario.load import apply_overrides, key_reference
        from swarm_tracking.core.scenario.validate import validate

        data = apply_overrides(self.to_dict(), overrides, source=source, reference=key_reference())
        validate(data, source)
        return Scenario.from_dict(data, self.source)

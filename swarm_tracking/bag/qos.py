"""QoS profiles as rosbag2 stores them (``offered_qos_profiles``), in both encodings.

rosbag2 metadata version 8 (humble, iron) writes the rmw enums as integers
(``reliability: 1``); version 9 (jazzy on, rosbag2 PR #1476) writes their rmw string names
(``reliability: reliable``, those of ``rmw/qos_string_conversions.h``). In metadata.yaml v9 the
profiles are a YAML list; in v8 and in every MCAP channel's ``offered_qos_profiles`` metadata they
are that list dumped to one YAML string. :func:`parse_profiles` reads any of these; the writer
writes version 9 (:data:`QOS_VERSION`).
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import Any

import yaml

#: the metadata version whose QoS encoding :func:`profile_dict` writes (jazzy's)
QOS_VERSION = 9

INFINITE = {"sec": 9223372036, "nsec": 854775807}  # rmw's "infinite" duration, as rosbag2 writes it

#: rmw enum value -> v9 string name, per policy (rmw/types.h, rmw/qos_string_conversions.c)
NAMES: dict[str, dict[int, str]] = {
    "history": {0: "system_default", 1: "keep_last", 2: "keep_all", 3: "unknown"},
    "reliability": {0: "system_default", 1: "reliable", 2: "best_effort", 3: "unknown", 4: "best_available"},
    "durability": {0: "system_default", 1: "transient_local", 2: "volatile", 3: "unknown", 4: "best_available"},
    "liveliness": {
        0: "system_default",
        1: "automatic",
        2: "manual_by_node",
        3: "manual_by_topic",
        4: "unknown",
        5: "best_available",
    },
}
VALUES: dict[str, dict[str, int]] = {policy: {v: k for k, v in names.items()} for policy, names in NAMES.items()}

#: rosbag2's default offer when a publisher's QoS is unknown: reliable, volatile, keep last 10
DEFAULT_QOS = {
    "history": "keep_last",
    "depth": 10,
    "reliability": "reliable",
    "durability": "volatile",
    "deadline": dict(INFINITE),
    "lifespan": dict(INFINITE),
    "liveliness": "automatic",
    "liveliness_lease_duration": dict(INFINITE),
    "avoid_ros_namespace_conventions": False,
}


def enum_value(policy: str, value: Any, default: int = 0) -> int:
    """The rmw enum number of a policy value in either encoding (``1`` or ``'reliable'``);
    ``default`` for a value neither knows."""
    if isinstance(value, bool):
        return default
    if isinstance(value, int):
        return value
    if isinstance(value, str):
        text = value.strip().lower()
        if text.lstrip("-").isdigit():
            return int(text)
        return VALUES[policy].get(text, default)
    return default


def enum_name(policy: str, value: Any) -> str:
    """The v9 string name of a policy value in either encoding."""
    return NAMES[policy].get(enum_value(policy, value, 3 if policy != "liveliness" else 4), "unknown")


def normalise_profile(profile: Mapping[str, Any]) -> dict:
    """One profile in the v9 encoding (string enums), whatever it came in."""
    out = dict(profile)
    for policy in NAMES:
        if policy in out:
            out[policy] = enum_name(policy, out[policy])
    return out


def parse_profiles(value: Any) -> list[dict]:
    """``offered_qos_profiles`` as found in a bag (a YAML string, a list, '' or None) -> a list of
    profile dicts, as written (integers or strings). Unparsable text gives []."""
    if isinstance(value, str):
        if not value.strip():
            return []
        try:
            value = yaml.safe_load(value)
        except yaml.YAMLError:
            return []
    if not isinstance(value, list):
        return []
    return [dict(p) for p in value if isinstance(p, Mapping)]


def profiles_yaml(profiles: Iterable[Mapping[str, Any]] | str | None) -> str:
    """The v9 ``offered_qos_profiles`` string of an MCAP channel (the list dumped to YAML)."""
    items = [
        normalise_profile(p) for p in parse_profiles(list(profiles) if not isinstance(profiles, str) else profiles)
    ]
    if not items:
        return ""
    return yaml.safe_dump(items, default_flow_style=False, sort_keys=False).strip()


def profile_dict(profile) -> dict:
    """An rclpy QoSProfile as a rosbag2 v9 QoS dict (string enums)."""

    def duration(d) -> dict:
        ns = d.nanoseconds if hasattr(d, "nanoseconds") else int(d)
        if ns <= 0 or ns >= 9223372036854775807:
            return dict(INFINITE)
        sec, nsec = divmod(ns, 1_000_000_000)
        return {"sec": int(sec), "nsec": int(nsec)}

    return {
        "history": enum_name("history", int(profile.history.value)),
        "depth": int(profile.depth),
        "reliability": enum_name("reliability", int(profile.reliability.value)),
        "durability": enum_name("durability", int(profile.durability.value)),
        "deadline": duration(profile.deadline),
        "lifespan": duration(profile.lifespan),
        "liveliness": enum_name("liveliness", int(profile.liveliness.value)),
        "liveliness_lease_duration": duration(profile.liveliness_lease_duration),
        "avoid_ros_namespace_conventions": bool(profile.avoid_ros_namespace_conventions),
    }


def replay_policy(value: Any) -> tuple[bool, bool, int]:
    """(reliable, transient_local, depth) to publish with, from a bag's offered profiles in either
    encoding: reliable if every recorded publisher was, transient local if every one was, the
    deepest depth (at least 10). Reliable, volatile, 10 when the bag says nothing."""
    profiles = parse_profiles(value)
    if not profiles:
        return True, False, 10
    reliable = all(enum_value("reliability", p.get("reliability"), 1) == 1 for p in profiles)
    transient = all(enum_value("durability", p.get("durability"), 2) == 1 for p in profiles)
    depths = []
    for p in profiles:
        try:
            depths.append(int(p.get("depth", 10)))
        except (TypeError, ValueError):
            pass
    return reliable, transient, max([10, *depths])

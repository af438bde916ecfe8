"""The topics of a run (docs/architecture.md §2) with their message types, and what the bag tools need to
know about a type: its message definition, its RIHS01 hash, where its stamp lies in the CDR.

The types were checked against the publishers in ``swarm_tracking/nodes/*.py``.
``servo/status`` (hybrid_servo's DiagnosticArray) is in the table but not required for the
recorder's readiness, since robots of older versions do not publish it.
"""

from __future__ import annotations

import functools
import importlib
import re
import struct
from dataclasses import dataclass

from swarm_tracking.interfaces import (  # noqa: F401  (the topic table's home; re-exported here)
    OPTIONAL_TOPICS,
    ROBOT_TOPICS,
    SENSOR_TOPICS,
    WORLD_TOPICS,
    robot_namespace,
)

IMAGE_TYPE = "sensor_msgs/msg/Image"


@dataclass(frozen=True)
class TopicSpec:
    name: str
    type: str
    required: bool = True


def expected_topics(robots: int) -> dict[str, TopicSpec]:
    """Every topic of a run with ``robots`` robots (docs/architecture.md §2), by name."""
    table = {name: TopicSpec(name, typ) for name, typ in WORLD_TOPICS.items()}
    for i in range(robots):
        ns = robot_namespace(i)
        for rel, typ in ROBOT_TOPICS.items():
            name = f"{ns}/{rel}"
            table[name] = TopicSpec(name, typ, rel not in OPTIONAL_TOPICS)
    return table


def normalise_topic(name: str) -> str:
    return "/" + name.strip().lstrip("/")


@functools.lru_cache(maxsize=1)
def typestore():
    """The ROS 2 Jazzy type store of ``rosbags``: message definitions and hashes of the standard
    message packages, without any .msg files on disk."""
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS2_JAZZY)


def _ensure_type(typename: str) -> None:
    """Add a type the store lacks from the installed Python message class (fields and types)."""
    store = typestore()
    if typename in store.fielddefs:
        return
    from rosbags.typesys import get_types_from_msg

    cls = message_class(typename)
    lines = []
    for field, ftype in cls.get_fields_and_field_types().items():
        lines.append(f"{_msg_field_type(ftype)} {field}")
    store.register(get_types_from_msg("\n".join(lines), typename))
    for ftype in cls.get_fields_and_field_types().values():
        base = re.sub(r"^sequence<(.*?)(, \d+)?>$", r"\1", ftype).split("[")[0]
        if "/" in base:
            pkg, name = base.split("/")
            _ensure_type(f"{pkg}/msg/{name}")


def _msg_field_type(ftype: str) -> str:
    """rosidl python field type (``sequence<geometry_msgs/Point>``, ``double[3]``) to .msg syntax."""
    names = {
        "double": "float64",
        "float": "float32",
        "long": "int32",
        "unsigned long": "uint32",
        "long long": "int64",
        "unsigned long long": "uint64",
        "short": "int16",
        "unsigned short": "uint16",
        "octet": "byte",
        "boolean": "bool",
    }
    match = re.match(r"^sequence<(.*?)(?:, (\d+))?>$", ftype)
    if match:
        inner, bound = match.groups()
        return f"{_msg_field_type(inner)}[{'<=' + bound if bound else ''}]"
    match = re.match(r"^(.*)\[(\d+)\]$", ftype)
    if match:
        return f"{_msg_field_type(match.group(1))}[{match.group(2)}]"
    if ftype.startswith("string<="):
        return ftype
    return names.get(ftype, ftype)


@functools.cache
def message_definition(typename: str) -> str:
    """The full ros2msg definition text (the type's own fields, then every nested type after a
    ``MSG: pkg/Type`` separator), as rosbag2 stores it in an MCAP schema."""
    _ensure_type(typename)
    return typestore().generate_msgdef(typename, ros_version=2)[0]


@functools.cache
def type_hash(typename: str) -> str:
    """The type's RIHS01 hash (REP-2011), rosbag2's ``type_description_hash``."""
    _ensure_type(typename)
    return typestore().hash_rihs01(typename)


@functools.cache
def stamped(typename: str) -> bool:
    """True when the message's first field is a ``std_msgs/Header`` or a ``builtin_interfaces/Time``
    (e.g. rosgraph_msgs/Clock): its stamp is then the first 8 bytes of the CDR payload."""
    try:
        _ensure_type(typename)
        fields = typestore().fielddefs[typename][1]
    except Exception:  # noqa: BLE001 - an unknown type simply has no stamp we can find
        return False
    return bool(fields) and fields[0][1][1] in ("std_msgs/msg/Header", "builtin_interfaces/msg/Time")


def cdr_stamp_ns(data: bytes) -> int | None:
    """The stamp of a stamped message read from its raw CDR bytes, without decoding it:
    4 bytes of encapsulation header (byte 1: 0 big-, 1 little-endian), then int32 sec and
    uint32 nanosec. None when the buffer is too short or the values are impossible."""
    if len(data) < 12:
        return None
    fmt = "<iI" if data[1] & 1 else ">iI"
    sec, nanosec = struct.unpack_from(fmt, data, 4)
    if sec < 0 or nanosec >= 1_000_000_000:
        return None
    return sec * 1_000_000_000 + nanosec


def message_class(typename: str):
    """The rclpy message class of ``pkg/msg/Type``."""
    pkg, kind, name = typename.split("/")
    return getattr(importlib.import_module(f"{pkg}.{kind}"), name)

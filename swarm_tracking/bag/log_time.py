"""The log time swarm_record gives a message (docs/architecture.md §5). Pure: no rclpy.

Our choice (docs/algorithms.md is silent): the message's own stamp, read from the raw CDR
without decoding, by the rule of its type (:func:`stamp_rule`):

- ``header``: the type starts with a std_msgs/Header (stamp at CDR offset 4);
- ``time``: it starts with a builtin_interfaces/Time (rosgraph_msgs/Clock: its own value;
  rcl_interfaces/Log);
- ``first_element``: it starts with a sequence of a header-stamped type (visualization_msgs/MarkerArray,
  tf2_msgs/TFMessage): the stamp of its first element (offset 8), when it has one;
- ``none``: no stamp anywhere (a foreign std_msgs/String; geometry_msgs/Twist).

A message without a stamp, with an unreadable one, or with one more than ``STAMP_TOLERANCE_NS``
ahead of the simulated time at receipt (a foreign wall-clock stamp) is logged at the simulated
time at receipt: the last /clock value the recorder took. Every type of the topic table carries
a stamp (cmd_vel is geometry_msgs/TwistStamped), so the publish-time heuristic the recorder
once had for unstamped cmd_vel (the /clock current at the DDS source timestamp) is gone.
"""

from __future__ import annotations

import functools
import struct

STAMP_TOLERANCE_NS = 1_000_000_000

HEADER = "std_msgs/msg/Header"
TIME = "builtin_interfaces/msg/Time"


def _first_field(typename: str):
    from swarm_tracking.bag.topics import _ensure_type, typestore

    _ensure_type(typename)
    fields = typestore().fielddefs[typename][1]
    return fields[0][1] if fields else None


@functools.cache
def stamp_rule(typename: str) -> str:
    """``header``, ``time``, ``first_element`` or ``none`` (module docstring)."""
    try:
        first = _first_field(typename)
    except Exception:  # noqa: BLE001 - a type we cannot describe has no stamp we can find
        return "none"
    if first is None:
        return "none"
    kind, detail = first
    if kind == 2 and detail == HEADER:  # a nested message: (NAME, type name)
        return "header"
    if kind == 2 and detail == TIME:
        return "time"
    if kind == 4:  # a sequence: detail = ((kind, name), bound)
        element = detail[0]
        if element[0] == 2 and stamp_rule(element[1]) == "header":
            return "first_element"
    return "none"


def header_stamped(typename: str) -> bool:
    """The type's first field is a std_msgs/Header."""
    return stamp_rule(typename) == "header"


def _stamp_at(data: bytes, offset: int) -> int | None:
    if len(data) < offset + 8:
        return None
    fmt = "<iI" if data[1] & 1 else ">iI"
    sec, nanosec = struct.unpack_from(fmt, data, offset)
    if sec < 0 or nanosec >= 1_000_000_000:
        return None
    return sec * 1_000_000_000 + nanosec


def stamp_ns(data: bytes, rule: str) -> int | None:
    """The message's stamp by ``rule``, from its raw CDR (4 bytes of encapsulation header, byte 1:
    0 big-, 1 little-endian); None when it has none or it is unreadable."""
    if rule in ("header", "time"):
        return _stamp_at(data, 4)
    if rule == "first_element":
        if len(data) < 8:
            return None
        (count,) = struct.unpack_from("<I" if data[1] & 1 else ">I", data, 4)
        return _stamp_at(data, 8) if count > 0 else None
    return None


def log_time_ns(data: bytes, rule: str | bool, clock_ns: int) -> int:
    """The log time of a message received at simulated time ``clock_ns`` (module docstring).
    ``rule`` True/False: ``header``/``none``."""
    if rule is True:
        rule = "header"
    elif rule is False:
        rule = "none"
    stamp = stamp_ns(data, rule)
    if stamp is not None and stamp <= clock_ns + STAMP_TOLERANCE_NS:
        return stamp
    return clock_ns

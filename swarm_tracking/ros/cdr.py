"""Serialised messages built straight from numpy, for publishers with no in-process receiver
(world_sim's sensors, /clock and ground truth; issue 9 §3 "message construction").

``Publisher.publish`` of a message object converts it field by field into a C struct and then
serialises it; ``publish(bytes)`` hands serialised CDR to the middleware as it is. The functions
here write the same bytes rmw_fastrtps would (classic CDR, little endian, with its 4-byte
encapsulation header; alignment counted from the end of that header), so every receiver decodes
the same message as before. test_cdr.py compares each with ``rclpy.serialization.serialize_message``.

Measured on the 7-robot recorded run (py-spy, world_sim): building and publishing the robots'
sensor messages was about a quarter of world_sim's CPU.
"""

from __future__ import annotations

import struct

import numpy as np

from swarm_tracking.core.geometry import yaw_quaternion

#: CDR, little endian (what rmw_fastrtps writes on this host)
HEADER = b"\x00\x01\x00\x00"
_STAMP = struct.Struct("<iI")


class Writer:
    """Appends CDR primitives with their alignment (relative to the end of the encapsulation header)."""

    __slots__ = ("parts", "size")

    def __init__(self):
        self.parts: list[bytes] = [HEADER]
        self.size = 0  # bytes after the header

    def _align(self, n: int) -> None:
        pad = -self.size % n
        if pad:
            self.parts.append(b"\x00" * pad)
            self.size += pad

    def raw(self, data: bytes, align: int = 1) -> None:
        if align > 1:
            self._align(align)
        self.parts.append(data)
        self.size += len(data)

    def pack(self, fmt: struct.Struct, *values, align: int = 4) -> None:
        self.raw(fmt.pack(*values), align)

    def string(self, text: str) -> None:
        data = text.encode() + b"\x00"
        self.raw(struct.pack("<I", len(data)), 4)
        self.raw(data)

    def header(self, stamp_ns: int, frame_id: str) -> None:
        """std_msgs/Header (builtin_interfaces/Time + frame_id)."""
        self.pack(_STAMP, stamp_ns // 1_000_000_000, stamp_ns % 1_000_000_000)
        self.string(frame_id)

    def array(self, values: np.ndarray, dtype: str, sequence: bool = True) -> None:
        """A sequence (with its uint32 count) or a fixed-size array of a numeric type."""
        data = np.ascontiguousarray(values, dtype=dtype)
        if sequence:
            self.raw(struct.pack("<I", data.size), 4)
        if data.size:
            self.raw(data.tobytes(), data.dtype.itemsize)

    def bytes(self) -> bytes:
        return b"".join(self.parts)


def restamp(serialised: bytes, stamp_ns: int) -> bytes:
    """The serialised message with its first field, a header's stamp, replaced (a constant message
    such as CameraInfo is serialised once and restamped on every tick)."""
    return serialised[:4] + _STAMP.pack(stamp_ns // 1_000_000_000, stamp_ns % 1_000_000_000) + serialised[12:]


def clock(stamp_ns: int) -> bytes:
    """rosgraph_msgs/Clock."""
    return HEADER + _STAMP.pack(stamp_ns // 1_000_000_000, stamp_ns % 1_000_000_000)


_SCAN_FIELDS = struct.Struct("<7f")


def laser_scan(ranges: np.ndarray, stamp_ns: int, frame_id: str, range_min, range_max, scan_time) -> bytes:
    """sensor_msgs/LaserScan of a 360 deg sweep, as convert.laser_scan (0 or less: no return, +inf on the wire)."""
    cells = len(ranges)
    increment = 2 * np.pi / cells
    w = Writer()
    w.header(stamp_ns, frame_id)
    scan_time = float(scan_time)
    w.pack(
        _SCAN_FIELDS,
        -np.pi,
        -np.pi + (cells - 1) * increment,
        increment,
        scan_time / cells,
        scan_time,
        float(range_min),
        float(range_max),
    )
    ranges = np.asarray(ranges, np.float32)
    w.array(np.where(ranges > 0, ranges, np.float32(np.inf)), "<f4")
    w.array(np.zeros(0), "<f4")  # intensities
    return w.bytes()


def image_rgb8(pixels: np.ndarray, stamp_ns: int, frame_id: str) -> bytes:
    """sensor_msgs/Image, rgb8, as convert.image_rgb8."""
    height, width = int(pixels.shape[0]), int(pixels.shape[1])
    w = Writer()
    w.header(stamp_ns, frame_id)
    w.pack(struct.Struct("<II"), height, width)
    w.string("rgb8")
    w.raw(b"\x00")  # is_bigendian
    w.pack(struct.Struct("<I"), width * 3)
    w.array(np.ascontiguousarray(pixels, np.uint8).ravel(), "u1")
    return w.bytes()


def joint_state(stamp_ns: int, names, position=None, velocity=None, effort=None) -> bytes:
    """sensor_msgs/JointState (frame_id empty), as convert.joint_state."""
    w = Writer()
    w.header(stamp_ns, "")
    w.raw(struct.pack("<I", len(names)), 4)
    for name in names:
        w.string(name)
    for values in (position, velocity, effort):
        w.array(np.zeros(0) if values is None else values, "<f8")
    return w.bytes()


_POSE = np.dtype([("p", "<f8", 3), ("q", "<f8", 4)])


def pose_array(xy_yaw: np.ndarray, stamp_ns: int, frame_id: str) -> bytes:
    """geometry_msgs/PoseArray of planar poses (z 0, yaw about z), as convert.pose_array."""
    xy_yaw = np.asarray(xy_yaw, float).reshape(-1, 3)
    rows = np.zeros(len(xy_yaw), _POSE)
    rows["p"][:, :2] = xy_yaw[:, :2]
    if len(rows):
        rows["q"] = [yaw_quaternion(float(yaw)) for yaw in xy_yaw[:, 2]]  # math.sin, bit for bit as convert's
    w = Writer()
    w.header(stamp_ns, frame_id)
    w.raw(struct.pack("<I", len(rows)), 4)
    if len(rows):
        w.raw(rows.tobytes(), 8)
    return w.bytes()

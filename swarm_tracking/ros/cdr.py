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
        self.raw(_string(text), 4)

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
_U32 = struct.Struct("<I")
_U32X2 = struct.Struct("<II")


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
    w.pack(_U32X2, height, width)
    w.string("rgb8")
    w.raw(b"\x00")  # is_bigendian
    w.pack(_U32, width * 3)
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


def _stamp(stamp_ns: int) -> bytes:
    return _STAMP.pack(stamp_ns // 1_000_000_000, stamp_ns % 1_000_000_000)


class LaserScanWriter:
    """:func:`laser_scan` of one sensor (its frame, cell count, limits and scan time fixed):
    everything but the stamp and the ranges serialised once, so a tick's message is one join
    (issue 9: world_sim writes one per robot and tick; the same bytes, test_cdr)."""

    __slots__ = ("cells", "_middle", "_tail")

    def __init__(self, frame_id: str, cells: int, range_min, range_max, scan_time) -> None:
        self.cells = int(cells)
        whole = laser_scan(np.zeros(self.cells, np.float32), 0, frame_id, range_min, range_max, scan_time)
        end = len(whole) - 4  # the empty intensities: their count
        self._middle, self._tail = whole[12 : end - 4 * self.cells], whole[end:]

    def __call__(self, ranges: np.ndarray, stamp_ns: int) -> bytes:
        ranges = np.asarray(ranges, np.float32)
        if ranges.shape != (self.cells,):
            raise ValueError(f"LaserScanWriter of {self.cells} cells: ranges of shape {ranges.shape}")
        data = np.where(ranges > 0, ranges, np.float32(np.inf)).astype("<f4", copy=False)
        return b"".join((HEADER, _stamp(stamp_ns), self._middle, data.tobytes(), self._tail))


class ImageWriter:
    """:func:`image_rgb8` of one camera (frame and size fixed): the fields before the pixels
    serialised once; a tick's message joins the stamp, them and the pixels (no copy of the pixels
    before the join)."""

    __slots__ = ("shape", "_middle")

    def __init__(self, frame_id: str, height: int, width: int) -> None:
        self.shape = (int(height), int(width), 3)
        whole = image_rgb8(np.zeros(self.shape, np.uint8), 0, frame_id)
        self._middle = whole[12 : len(whole) - self.shape[0] * self.shape[1] * 3]

    def __call__(self, pixels: np.ndarray, stamp_ns: int) -> bytes:
        pixels = np.ascontiguousarray(pixels, np.uint8)
        if pixels.shape != self.shape:
            raise ValueError(f"ImageWriter of {self.shape}: pixels of shape {pixels.shape}")
        return b"".join((HEADER, _stamp(stamp_ns), self._middle, memoryview(pixels).cast("B")))


class JointStateWriter:
    """:func:`joint_state` with position, velocity and effort of fixed joints (frame_id empty):
    the names, counts and padding serialised once; a tick's message joins the stamp and the three
    float64 arrays between them."""

    __slots__ = ("joints", "_parts")

    def __init__(self, names) -> None:
        self.joints = len(names)
        if not self.joints:
            raise ValueError("JointStateWriter needs at least one joint")
        zeros = np.zeros(self.joints)
        whole = joint_state(0, names, zeros, zeros, zeros)
        # the three arrays are the message's last 3 x (count, padding, data) fields: find their
        # data offsets as Writer aligns them (from the end of the encapsulation header)
        w = Writer()
        w.header(0, "")
        w.raw(struct.pack("<I", self.joints), 4)
        for name in names:
            w.string(name)
        size, cuts = w.size, []
        for _ in range(3):
            size += -size % 4 + 4  # the count
            size += -size % 8  # float64 alignment
            cuts.append(size + 4)  # + the encapsulation header
            size += 8 * self.joints
        data = 8 * self.joints
        bounds = [12, *[c for cut in cuts for c in (cut, cut + data)], len(whole)]
        self._parts = [whole[bounds[k] : bounds[k + 1]] for k in range(0, len(bounds), 2)]

    def __call__(self, stamp_ns: int, position, velocity, effort) -> bytes:
        head, between_pv, between_ve, tail = self._parts
        arrays = []
        for values in (position, velocity, effort):
            values = np.ascontiguousarray(values, "<f8")
            if values.shape != (self.joints,):
                raise ValueError(f"JointStateWriter of {self.joints} joints: values of shape {values.shape}")
            arrays.append(values.tobytes())
        p, v, e = arrays
        return b"".join((HEADER, _stamp(stamp_ns), head, p, between_pv, v, between_ve, e, tail))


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


def joint_state_effort(data: bytes) -> tuple[int, str, np.ndarray]:
    """(stamp ns, frame_id, effort) of a serialised sensor_msgs/JointState (the inverse of joint_state
    for what world_sim reads); ValueError if ``data`` is not one."""
    view = body(data)
    stamp_ns, frame_id, pos = read_header(view)
    _, _, effort = read_joint_state(view, pos)
    return stamp_ns, frame_id, effort.copy()


# ---------------------------------------------------------------------- reading serialised inputs
# A robot's inputs from world_sim taken raw (ros.robot_node.subscribe_input's raw_parse): rclpy's take
# of a message object converts every field into Python (~30-45 us for an Image, a LaserScan, a
# JointState or a CameraInfo, hot caches); these read the fields a node uses straight from the bytes.
# Offsets are relative to the end of the encapsulation header, as CDR aligns them.

_F32X7 = struct.Struct("<7f")


def body(data: bytes) -> memoryview:
    """The message after its encapsulation header; ValueError unless little-endian CDR."""
    if len(data) < 12 or data[:4] != HEADER:
        raise ValueError("not little-endian CDR")
    return memoryview(data)[4:]


def read_u32(view: memoryview, pos: int) -> tuple[int, int]:
    pos += -pos % 4
    if pos + 4 > len(view):
        raise ValueError("truncated message")
    return _U32.unpack_from(view, pos)[0], pos + 4


def read_string(view: memoryview, pos: int) -> tuple[str, int]:
    n, pos = read_u32(view, pos)
    if pos + n > len(view):
        raise ValueError("truncated string")
    return (bytes(view[pos : pos + n - 1]).decode() if n else ""), pos + n


def read_header(view: memoryview) -> tuple[int, str, int]:
    """(stamp ns, frame_id, position after it) of a message that starts with a std_msgs/Header."""
    sec, nanosec = _STAMP.unpack_from(view, 0)
    frame_id, pos = read_string(view, 8)
    return sec * 1_000_000_000 + nanosec, frame_id, pos


def read_array(view: memoryview, pos: int, dtype: str) -> tuple[np.ndarray, int]:
    """A numeric sequence (uint32 count, then the values aligned to their size), as a read-only view."""
    n, pos = read_u32(view, pos)
    size = np.dtype(dtype).itemsize
    if n:
        pos += -pos % size
    end = pos + size * n
    if end > len(view):
        raise ValueError("truncated sequence")
    return np.frombuffer(view[pos:end], dtype), end


def read_joint_state(view: memoryview, pos: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(position, velocity, effort) of a sensor_msgs/JointState from ``pos`` (after its header), read-only
    float64 views; its names are skipped."""
    names, pos = read_u32(view, pos)
    for _ in range(names):
        _, pos = read_string(view, pos)
    position, pos = read_array(view, pos, "<f8")
    velocity, pos = read_array(view, pos, "<f8")
    effort, _ = read_array(view, pos, "<f8")
    return position, velocity, effort


def read_f32x7(view: memoryview, pos: int) -> tuple[tuple, int]:
    pos += -pos % 4
    if pos + 28 > len(view):
        raise ValueError("truncated message")
    return _F32X7.unpack_from(view, pos), pos + 28


def read_u8(view: memoryview, pos: int) -> tuple[int, int]:
    if pos >= len(view):
        raise ValueError("truncated message")
    return view[pos], pos + 1


# ---------------------------------------------------------------------- from message objects
# The DDS copy of a robot's per-tick messages (ros.intra: the in-process receivers get the object,
# the recorder these bytes). rclpy's own publish(msg) converts a message field by field through
# its C typesupport: ~80 us for a PoseArray of 12 poses, ~40 us for an Odometry (micro-benchmark,
# hot caches); these write the same bytes in a few struct calls.

_D3 = struct.Struct("<3d")
_D6 = struct.Struct("<6d")
_D7 = struct.Struct("<7d")


def _header_of(w: Writer, header) -> None:
    stamp = header.stamp
    w.pack(_STAMP, stamp.sec, stamp.nanosec)
    w.string(header.frame_id)


def _pose_values(pose) -> tuple:
    p, q = pose.position, pose.orientation
    return p.x, p.y, p.z, q.x, q.y, q.z, q.w


def _twist_values(twist) -> tuple:
    v, a = twist.linear, twist.angular
    return v.x, v.y, v.z, a.x, a.y, a.z


def _count(w: Writer, n: int) -> None:
    w.pack(_U32, n)


def encode_pose_array(msg) -> bytes:
    """geometry_msgs/PoseArray."""
    w = Writer()
    _header_of(w, msg.header)
    poses = msg.poses
    _count(w, len(poses))
    if poses:
        w.raw(b"".join([_D7.pack(*_pose_values(pose)) for pose in poses]), 8)
    return w.bytes()


def encode_point_stamped(msg) -> bytes:
    """geometry_msgs/PointStamped."""
    w = Writer()
    _header_of(w, msg.header)
    p = msg.point
    w.pack(_D3, p.x, p.y, p.z, align=8)
    return w.bytes()


def encode_twist_stamped(msg) -> bytes:
    """geometry_msgs/TwistStamped."""
    w = Writer()
    _header_of(w, msg.header)
    w.pack(_D6, *_twist_values(msg.twist), align=8)
    return w.bytes()


def _covariance(w: Writer, values) -> None:
    w.raw(np.asarray(values, "<f8").tobytes(), 8)  # float64[36]: a fixed array, no count


def encode_odometry(msg) -> bytes:
    """nav_msgs/Odometry."""
    w = Writer()
    _header_of(w, msg.header)
    w.string(msg.child_frame_id)
    w.pack(_D7, *_pose_values(msg.pose.pose), align=8)
    _covariance(w, msg.pose.covariance)
    w.pack(_D6, *_twist_values(msg.twist.twist), align=8)
    _covariance(w, msg.twist.covariance)
    return w.bytes()


def encode_diagnostic_array(msg) -> bytes:
    """diagnostic_msgs/DiagnosticArray."""
    w = Writer()
    _header_of(w, msg.header)
    _count(w, len(msg.status))
    for status in msg.status:
        w.raw(status.level)  # byte: one octet, no alignment
        w.string(status.name)
        w.string(status.message)
        w.string(status.hardware_id)
        _count(w, len(status.values))
        for kv in status.values:
            w.string(kv.key)
            w.string(kv.value)
    return w.bytes()


def encode_tf_message(msg) -> bytes:
    """tf2_msgs/TFMessage."""
    w = Writer()
    _count(w, len(msg.transforms))
    for t in msg.transforms:
        _header_of(w, t.header)
        w.string(t.child_frame_id)
        v, q = t.transform.translation, t.transform.rotation
        w.pack(_D7, v.x, v.y, v.z, q.x, q.y, q.z, q.w, align=8)
    return w.bytes()


def _float32s(w: Writer, values) -> None:
    data = np.asarray(values, "<f4")
    _count(w, data.size)
    if data.size:
        w.raw(data.tobytes(), 4)


def scan_fields(msg) -> tuple:
    """A LaserScan's fields between header and ranges, in their order (:func:`scan` takes them)."""
    return (
        msg.angle_min,
        msg.angle_max,
        msg.angle_increment,
        msg.time_increment,
        msg.scan_time,
        msg.range_min,
        msg.range_max,
    )


def encode_laser_scan(msg) -> bytes:
    """sensor_msgs/LaserScan."""
    w = Writer()
    _header_of(w, msg.header)
    w.pack(_SCAN_FIELDS, *scan_fields(msg))
    _float32s(w, msg.ranges)
    _float32s(w, msg.intensities)
    return w.bytes()


#: id(a tuple of PointFields) -> (the tuple, its serialised sequence): convert.FEATURE_POINT_FIELDS is
#: serialised once, not on every features cloud (~12 strings and 36 numbers; a third of the encoding)
_FIELDS_CACHE: dict[int, tuple] = {}


def _point_fields(fields) -> bytes:
    """sensor_msgs/PointField[] with its count, from a 4-aligned position (its bytes do not depend on it)."""
    if isinstance(fields, tuple):  # a tuple shared by many messages (a list may be changed in place)
        cached = _FIELDS_CACHE.get(id(fields))
        if cached is not None and cached[0] is fields:
            return cached[1]
    w = Writer()
    _count(w, len(fields))
    for field in fields:
        w.string(field.name)
        w.pack(_U32, field.offset)
        w.raw(struct.pack("<B", field.datatype))
        w.pack(_U32, field.count)
    data = w.bytes()[len(HEADER) :]
    if isinstance(fields, tuple) and len(_FIELDS_CACHE) < 16:
        _FIELDS_CACHE[id(fields)] = (fields, data)  # kept alive here, so its id is never reused
    return data


def encode_point_cloud2(msg) -> bytes:
    """sensor_msgs/PointCloud2."""
    w = Writer()
    _header_of(w, msg.header)
    w.pack(_U32X2, msg.height, msg.width)
    w.raw(_point_fields(msg.fields), 4)
    w.raw(b"\x01" if msg.is_bigendian else b"\x00")
    w.pack(_U32X2, msg.point_step, msg.row_step)
    data = memoryview(msg.data).cast("B") if not isinstance(msg.data, list) else bytes(msg.data)
    _count(w, len(data))
    w.raw(bytes(data))
    w.raw(b"\x01" if msg.is_dense else b"\x00")
    return w.bytes()


# ---------------------------------------------------------------------- record outputs from numpy
# Messages nobody in a robot subscribes to (the shadow filter's odometry, TF, servo/status): their only
# receivers are outside the process (the recorder, tools), so they are built as CDR straight from the
# numbers, with no message object (building an Odometry object and encoding it cost ~65 us, hot caches).

PLANAR = (0, 1, 5)  # x, y, yaw inside the 6x6 (x, y, z, roll, pitch, yaw)
#: their 3x3 block's places in the row-major 36 (np.ix_ per message cost more than the rest of the conversion)
PLANAR_FLAT = np.array([6 * r + c for r in PLANAR for c in PLANAR])


def planar_covariance_bytes(cov3) -> bytes:
    """The row-major 6x6 covariance (float64 bytes) holding a 3x3 (x, y, yaw) one (None: zeros)."""
    if cov3 is None:
        return _ZERO_COVARIANCE
    full = np.zeros(36)
    full[PLANAR_FLAT] = np.asarray(cov3, float).reshape(9)
    return full.tobytes()


_ZERO_COVARIANCE = bytes(8 * 36)  # 36 float64 zeros


def odometry(
    stamp_ns: int, frame_id: str, child_frame_id: str, xy_yaw, twist_xyw, pose_cov3=None, twist_cov3=None
) -> bytes:
    """nav_msgs/Odometry of a planar state, as convert.odometry (3x3 covariances over x, y, yaw)."""
    x, y, yaw = (float(v) for v in xy_yaw)
    vx, vy, wz = (float(v) for v in twist_xyw)
    return b"".join(
        (
            HEADER,
            _stamp(stamp_ns),
            _after_stamp(frame_id, child_frame_id, 8),
            _D7.pack(x, y, 0.0, *yaw_quaternion(yaw)),
            planar_covariance_bytes(pose_cov3),
            _D6.pack(vx, vy, 0.0, 0.0, 0.0, wz),
            planar_covariance_bytes(twist_cov3),
        )
    )


def planar_tf(stamp_ns: int, parent: str, child: str, pose) -> bytes:
    """tf2_msgs/TFMessage of one transform parent -> child of a planar pose (x, y, yaw), as
    ``TFMessage(transforms=[convert.planar_transform(...)])``."""
    transform = _D7.pack(float(pose[0]), float(pose[1]), 0.0, *yaw_quaternion(float(pose[2])))
    return b"".join((HEADER, _ONE, _stamp(stamp_ns), _after_stamp(parent, child, 8, lead=4), transform))


_ONE = _U32.pack(1)

#: _after_stamp's results by (frame_id, child_frame_id, align, lead): a publisher's frames never change (bounded)
_FRAMED: dict[tuple, bytes] = {}


def _after_stamp(frame_id: str, child_frame_id: str | None, align: int, lead: int = 0) -> bytes:
    """What follows a header's stamp up to the next field: frame_id (and child_frame_id) serialised,
    padded so that a field aligned to ``align`` comes next; ``lead``: the bytes before the stamp
    (after the encapsulation header). Kept per publisher's frames: the same bytes as Writer's
    header and string (speed, issue 9: odom, the estimates, tf, the chain's PoseArrays and points,
    ~10 a robot and tick)."""
    key = (frame_id, child_frame_id, align, lead)
    data = _FRAMED.get(key)
    if data is None:
        w = Writer()
        w.parts, w.size = [], lead + _STAMP.size
        w.string(frame_id)
        if child_frame_id is not None:
            w.string(child_frame_id)
        w._align(align)
        data = b"".join(w.parts)
        if len(_FRAMED) < 1024:
            _FRAMED[key] = data
    return data


def diagnostic_array(stamp_ns: int, statuses) -> bytes:
    """diagnostic_msgs/DiagnosticArray of ``(level (bytes), name, message, hardware_id, [(key, value), ...])``.

    Speed (issue 9: servo/status, 18 key/value strings a tick): one loop over the strings with the
    padding counted inline, and each key's, name's and hardware_id's serialisation (length, text, NUL)
    kept once (:func:`_cached_string`); the same bytes as Writer.string of each (test_cdr)."""
    w = Writer()
    w.header(stamp_ns, "")
    parts, size = w.parts, w.size
    size += -size % 4
    parts.append(b"\x00" * (size - w.size))
    parts.append(_U32.pack(len(statuses)))
    size += 4
    for level, name, message, hardware_id, values in statuses:
        parts.append(level)
        size += 1
        for data in (_cached_string(name), _string(message), _cached_string(hardware_id)):
            pad = -size % 4
            if pad:
                parts.append(_PADS[pad])
            parts.append(data)
            size += pad + len(data)
        pad = -size % 4
        if pad:
            parts.append(_PADS[pad])
        parts.append(_U32.pack(len(values)))
        size += pad + 4
        for key, value in values:
            for data in (_cached_string(key), _string(value)):
                pad = -size % 4
                if pad:
                    parts.append(_PADS[pad])
                parts.append(data)
                size += pad + len(data)
    return b"".join(parts)


_PADS = (b"", b"\x00", b"\x00\x00", b"\x00\x00\x00")


def _string(text: str) -> bytes:
    """A CDR string (uint32 length with its NUL, the UTF-8 text, NUL), from a 4-aligned position."""
    data = text.encode()
    return _U32.pack(len(data) + 1) + data + b"\x00"


#: _string of the keys, names and hardware ids diagnostic_array writes again and again (bounded)
_STRINGS: dict[str, bytes] = {}


def _cached_string(text: str) -> bytes:
    data = _STRINGS.get(text)
    if data is None:
        data = _string(text)
        if len(_STRINGS) < 1024:
            _STRINGS[text] = data
    return data


# ---------------------------------------------------------------------- the robot chain's messages as CDR
# A chain output built as its serialised bytes (issue 9, docs/architecture.md §5 performance notes): the
# in-process receivers get these bytes (ros.intra hands a raw subscription the bytes as they are) and read
# them with ros.parse's ``*_cdr`` parsers; the recorder's DDS copy is the same bytes, written with no
# encoding. Building the message objects, encoding them at the flush and reading their fields back cost
# four Python passes over each pose; these are one numpy fill and one frombuffer. The same bytes as
# ``encode_pose_array(convert.points_pose_array(...))`` (test_cdr).

_POSE_IDENTITY = (0.0, 0.0, 0.0, 1.0)
#: convert.OCCLUDED_ORIENTATION's quaternion (x, y, z, w): a half-turn about x
_POSE_OCCLUDED = (1.0, 0.0, 0.0, 0.0)


def occlusion_flags(orientation_x) -> np.ndarray:
    """1.0 where a pose's orientation x marks observation/targets' occlusion flag (the half-turn about x
    has x = 1, the identity 0), else 0.0: how every reader of those poses tells the two apart."""
    return (np.asarray(orientation_x, float) > 0.5).astype(float)


def points_pose_array(points, stamp_ns: int, frame_id: str, z=None, occluded=None) -> bytes:
    """geometry_msgs/PoseArray of (n, 2) points, as convert.points_pose_array: position.z the tag ``z``
    (zeros if None), orientation the identity, or the occlusion half-turn where ``occluded``."""
    points = np.asarray(points, float).reshape(-1, 2)
    n = len(points)
    rows = np.zeros(n, _POSE)
    rows["p"][:, :2] = points
    if z is not None:
        tags = np.asarray(z, float).reshape(-1)
        if len(tags) != n:
            raise ValueError(f"points_pose_array: {len(tags)} tags for {n} points")
        rows["p"][:, 2] = tags
    rows["q"] = _POSE_IDENTITY
    if occluded is not None:
        flags = np.asarray(occluded, bool).reshape(-1)
        if len(flags) != n:
            raise ValueError(f"points_pose_array: {len(flags)} occlusion flags for {n} points")
        rows["q"][flags] = _POSE_OCCLUDED
    head = _after_stamp(frame_id, None, 4)
    if not n:
        return b"".join((HEADER, _stamp(stamp_ns), head, _U32.pack(0)))
    pad = -(_STAMP.size + len(head) + 4) % 8  # the poses are float64: 8-aligned after their count
    return b"".join((HEADER, _stamp(stamp_ns), head, _U32.pack(n), b"\x00" * pad, rows.tobytes()))


def scan(stamp_ns: int, frame_id: str, fields, ranges, intensities) -> bytes:
    """sensor_msgs/LaserScan of ``fields`` (angle_min, angle_max, angle_increment, time_increment,
    scan_time, range_min, range_max) and float32 ranges and intensities, as encode_laser_scan of that
    message (ir_scanner's ir/scan)."""
    w = Writer()
    w.header(stamp_ns, frame_id)
    w.pack(_SCAN_FIELDS, *fields)
    _float32s(w, ranges)
    _float32s(w, intensities)
    return w.bytes()


def cloud(stamp_ns: int, frame_id: str, rows: np.ndarray, fields: tuple) -> bytes:
    """sensor_msgs/PointCloud2 of one row of structured ``rows`` (their bytes as the points, little endian,
    dense) described by ``fields`` (a tuple of PointField, serialised once: _point_fields), as
    encode_point_cloud2 of that message (the camera's features: convert.features_cloud)."""
    data = np.ascontiguousarray(rows).tobytes()
    step = rows.dtype.itemsize
    w = Writer()
    w.header(stamp_ns, frame_id)
    w.pack(_U32X2, 1, len(rows))
    w.raw(_point_fields(fields), 4)
    w.raw(b"\x00")  # is_bigendian
    w.pack(_U32X2, step, step * len(rows))
    _count(w, len(data))
    w.raw(data)
    w.raw(b"\x01")  # is_dense
    return w.bytes()


def point_stamped(stamp_ns: int, frame_id: str, x: float, y: float, z: float) -> bytes:
    """geometry_msgs/PointStamped, as encode_point_stamped of that message."""
    return b"".join((HEADER, _stamp(stamp_ns), _after_stamp(frame_id, None, 8), _D3.pack(float(x), float(y), float(z))))


def encoder_for(msg_type):
    """A function message object -> serialised CDR for ``msg_type``, or None (rclpy serialises it)."""
    return ENCODERS.get(msg_type)


def _encoders() -> dict:
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import PointStamped, PoseArray, TwistStamped
    from nav_msgs.msg import Odometry
    from sensor_msgs.msg import LaserScan, PointCloud2

    found = {
        PoseArray: encode_pose_array,
        PointStamped: encode_point_stamped,
        TwistStamped: encode_twist_stamped,
        Odometry: encode_odometry,
        DiagnosticArray: encode_diagnostic_array,
        LaserScan: encode_laser_scan,
        PointCloud2: encode_point_cloud2,
    }
    try:
        from tf2_msgs.msg import TFMessage  # built by scripts/setup; optional (ros.tf)
    except ImportError:
        pass
    else:
        found[TFMessage] = encode_tf_message
    return found


#: message type -> encoder of its objects (the types a robot publishes every tick)
ENCODERS: dict = _encoders()

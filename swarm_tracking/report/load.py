"""A recorded bag -> numpy time series (docs/architecture.md §5, §7).

Reads a rosbag2 directory (``metadata.yaml`` + one or more ``.mcap`` files, profile ros2,
``ros2msg`` schemas, ``cdr`` messages; every file of a split bag, in order) or a bare ``.mcap`` file
with the project's one bag reader (:class:`swarm_tracking.bag.reader.BagReader`), in one
streaming pass. It also reads a file whose writer was killed (no summary, no end magic) up to the
truncation (docs/dependency-costs.md), and it sees the recorder's metadata records wherever they
are (metadata.yaml's ``custom_data`` is the fallback). Every topic of a type in
:data:`EXTRACTORS` is decoded, whatever its name, so figures written outside the report find any
recorded topic in ``Run.series`` / ``Run.topic(name)``; images, IR sweeps, camera_info and markers
are counted, never decoded. Decoded means the fields the report uses read straight from the
message's little-endian CDR (:data:`RAW_EXTRACTORS`, with ros.cdr's readers): rclpy's C deserializer
(docs/dependency-costs.md: twice as fast as mcap_ros2's) still built every message object, 60 % of
load_run's CPU on the main job's bag (7 robots, 60 s: 6.0 s -> 2.7 s of CPU, the same Run bit for
bit); it reads any other encapsulation.

Generic forms: DiagnosticArray KeyValues become columns (:func:`diagnostic_columns`: e.g.
``run.robot[i]["servo/status"]["feature_error_px"]`` as float with NaN, ``["mode"]`` as
strings, ``["hybrid_servo/message"]``), PointCloud2 points structured arrays with their
named fields (``["points"][k]["u"]``), PoseArray poses (K, 4) x, y, z, yaw arrays.

Bad input: a message that does not deserialize, or carries NaN/inf where a number is needed, is
dropped and counted per topic and reason (``Run.dropped``), never a crash.

Nothing here imports the controllers (docs/architecture.md §7).
"""

from __future__ import annotations

import importlib
import math
import re
import struct
from collections import Counter, defaultdict
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from swarm_tracking.bag.reader import BagError, BagReader  # noqa: F401  (BagError: report.cli catches it)
from swarm_tracking.core.geometry import yaw_from_quaternion
from swarm_tracking.ros import cdr

#: the recorder's mcap metadata record naming what it left out (thinned images, ...)
RECORDER_METADATA = "swarm_tracking"

ROBOT_TOPIC = re.compile(r"^/robot_(\d+)/(.+)$")


@dataclass
class Series:
    """One topic's decoded messages, sorted by header stamp (or log time when there is none).

    ``stamp`` header stamps in ns (int64; for header-less types such as Twist, the stamp of the
    tick the message answers, see :func:`assign_ticks`), ``log`` the bag's log time in ns, and
    named value arrays, one row per message."""

    stamp: np.ndarray
    log: np.ndarray
    values: dict[str, np.ndarray]
    #: the MCAP publish time in ns (swarm_record: simulated time at receipt)
    pub: np.ndarray | None = None

    def __len__(self) -> int:
        return len(self.stamp)

    def __getitem__(self, key: str) -> np.ndarray:
        return self.values[key]

    @property
    def t(self) -> np.ndarray:
        """Stamps in seconds."""
        return self.stamp * 1e-9


@dataclass
class Run:
    """Everything the report reads from one bag."""

    path: Path
    files: list[Path]
    topics: dict[str, dict]  # topic -> {"type", "count", "decoded"}
    truth_ns: np.ndarray  # (T,) int64 stamps of the ticks with ground truth of both robots and targets
    robots: np.ndarray  # (T, N, 3) x, y, yaw in world
    targets: np.ndarray  # (T, M, 3) x, y, heading in world
    robot: dict[int, dict[str, Series]]  # robot index -> relative topic name -> series
    diagnostics: list[tuple[int, dict[str, dict[str, str]]]]  # (stamp ns, status name -> key -> value)
    clock: Series | None  # /clock: stamp = sim time, log = wall time
    recorder_metadata: dict[str, str] | None
    dropped: dict[str, Counter]
    truncated: bool
    notes: list[str] = field(default_factory=list)
    #: every decoded topic by its full name (the robot topics are the same objects as in ``robot``)
    series: dict[str, Series] = field(default_factory=dict)

    @property
    def truth_t(self) -> np.ndarray:
        """Ground-truth tick times in seconds."""
        return self.truth_ns * 1e-9

    def topic(self, name: str) -> Series | None:
        """The decoded series of a topic by its full name (``/robot_3/servo/status``), or None."""
        return self.series.get(name)

    @property
    def robot_count(self) -> int:
        return self.robots.shape[1] if self.robots.ndim == 3 else 0

    @property
    def target_count(self) -> int:
        return self.targets.shape[1] if self.targets.ndim == 3 else 0


# ---------------------------------------------------------------------------------------------
# Field extraction per message type: (stamp_ns | None, dict of values) or raise ValueError (dropped,
# counted by its message). Two readers feed each: the raw one (``_raw_*``, the fast path) reads the fields
# straight from the message's little-endian CDR bytes with ros.cdr's readers (what rmw_fastrtps and
# swarm_record write), and the object one (``_pose_array`` ...) reads them from rclpy's deserialised
# message, for any other encapsulation (big-endian CDR) and as the raw readers' reference in
# test_report (the same values from the same bytes, the same drops). Both end in the same ``_*_values``
# (one home for what the report keeps and what it refuses). The raw path was measured on the main job's
# bag (7 robots, 60 s, 125 000 decoded messages): load_run 15.0 s of CPU with rclpy's deserialiser,
# most of it building the message objects.


class Malformed(Exception):
    """A message the raw reader cannot parse (truncated, a bad string): counted ``undecodable``, as a
    message rclpy cannot deserialise."""


#: what a malformed CDR message raises inside the raw readers (ros.cdr's ValueError, struct's error
#: on a short buffer, a bad UTF-8 string's UnicodeDecodeError, a ValueError too)
_PARSE_ERRORS = (ValueError, struct.error, IndexError)
_D3 = struct.Struct("<3d")
_D6 = struct.Struct("<6d")
_D7 = struct.Struct("<7d")
_COVARIANCE = 36 * 8  # float64[36]
_POSE = 7  # float64 x, y, z, qx, qy, qz, qw


class _Quaternion(NamedTuple):
    x: float
    y: float
    z: float
    w: float


def _stamp(msg) -> int:
    s = msg.header.stamp
    return int(s.sec) * 1_000_000_000 + int(s.nanosec)


def _finite(*values) -> None:
    for v in values:
        if not np.all(np.isfinite(v)):
            raise ValueError("not_finite")


def _aligned(view: memoryview, pos: int, size: int, align: int = 8) -> int:
    """``pos`` aligned for a field of ``size`` bytes, which must fit in ``view``."""
    pos += -pos % align
    if pos + size > len(view):
        raise ValueError("truncated message")
    return pos


def _pose_array_values(stamp: int, raw: np.ndarray):
    """raw: (K, 7) x, y, z, qx, qy, qz, qw -> ``poses`` (K, 4) x, y, z, yaw and ``occluded`` (K,) 1.0 where
    the orientation is observation/targets' occlusion flag (a half-turn about x, which reads as yaw 0:
    cdr.occlusion_flags), else 0.0."""
    poses = np.array([[r[0], r[1], r[2], yaw_from_quaternion(_Quaternion(*r[3:7]))] for r in raw.tolist()], float)
    poses = poses.reshape(-1, 4)
    _finite(poses)
    return stamp, {"poses": poses, "occluded": cdr.occlusion_flags(raw[:, 3])}


def _pose_array(msg):
    raw = [
        (p.position.x, p.position.y, p.position.z, p.orientation.x, p.orientation.y, p.orientation.z, p.orientation.w)
        for p in msg.poses
    ]
    return _pose_array_values(_stamp(msg), np.array(raw, float).reshape(-1, _POSE))


def _raw_pose_array(view: memoryview):
    try:
        stamp, _, pos = cdr.read_header(view)
        n, pos = cdr.read_u32(view, pos)
        pos = _aligned(view, pos, 8 * _POSE * n) if n else pos
        raw = np.frombuffer(view[pos : pos + 8 * _POSE * n], "<f8").reshape(n, _POSE)
    except _PARSE_ERRORS as err:
        raise Malformed(str(err)) from err
    return _pose_array_values(stamp, raw)


def _joint_state_values(stamp: int, position, velocity, effort):
    values = {}
    for name, raw in (("position", position), ("velocity", velocity), ("effort", effort)):
        arr = np.array(raw, float)
        _finite(arr)
        values[name] = arr
    return stamp, values


def _joint_state(msg):
    return _joint_state_values(_stamp(msg), msg.position, msg.velocity, msg.effort)


def _raw_joint_state(view: memoryview):
    try:
        stamp, _, pos = cdr.read_header(view)
        arrays = cdr.read_joint_state(view, pos)
    except _PARSE_ERRORS as err:
        raise Malformed(str(err)) from err
    return _joint_state_values(stamp, *arrays)


def _twist_values(stamp: int | None, linear_x: float, linear_y: float, angular_z: float):
    v = np.array([linear_x, linear_y, angular_z], float)
    _finite(v)
    return stamp, {"twist": v}


def _twist(msg, stamp: int | None = None):
    return _twist_values(stamp, msg.linear.x, msg.linear.y, msg.angular.z)


def _raw_twist_at(view: memoryview, pos: int) -> tuple[float, float, float]:
    lx, ly, _, _, _, az = _D6.unpack_from(view, _aligned(view, pos, _D6.size))
    return lx, ly, az


def _raw_twist(view: memoryview):
    try:
        fields = _raw_twist_at(view, 0)
    except _PARSE_ERRORS as err:
        raise Malformed(str(err)) from err
    return _twist_values(None, *fields)


def _twist_stamped(msg):
    """cmd_vel since it is a TwistStamped: its own stamp is the tick it answers."""
    return _twist(msg.twist, _stamp(msg))


def _raw_twist_stamped(view: memoryview):
    try:
        stamp, _, pos = cdr.read_header(view)
        fields = _raw_twist_at(view, pos)
    except _PARSE_ERRORS as err:
        raise Malformed(str(err)) from err
    return _twist_values(stamp, *fields)


def _odometry_values(stamp: int, child_frame_id: str, pose7, twist6):
    x, y, _, qx, qy, qz, qw = pose7
    pose = np.array([x, y, yaw_from_quaternion(_Quaternion(qx, qy, qz, qw))], float)
    twist = np.array([twist6[0], twist6[1], twist6[5]], float)
    valid = bool(child_frame_id)
    if valid:
        _finite(pose, twist)
    return stamp, {"pose": pose, "twist": twist, "valid": valid}


def _odometry(msg):
    p, q, tw = msg.pose.pose.position, msg.pose.pose.orientation, msg.twist.twist
    pose7 = (p.x, p.y, p.z, q.x, q.y, q.z, q.w)
    twist6 = (tw.linear.x, tw.linear.y, tw.linear.z, tw.angular.x, tw.angular.y, tw.angular.z)
    return _odometry_values(_stamp(msg), msg.child_frame_id, pose7, twist6)


def _raw_odometry(view: memoryview):
    try:
        stamp, _, pos = cdr.read_header(view)
        child, pos = cdr.read_string(view, pos)
        pos = _aligned(view, pos, _D7.size + _COVARIANCE)
        pose7 = _D7.unpack_from(view, pos)
        pos = _aligned(view, pos + _D7.size + _COVARIANCE, _D6.size + _COVARIANCE)
        twist6 = _D6.unpack_from(view, pos)
    except _PARSE_ERRORS as err:
        raise Malformed(str(err)) from err
    return _odometry_values(stamp, child, pose7, twist6)


def _point_values(stamp: int, xyz):
    v = np.array(xyz, float)
    if not np.all(np.isfinite(v)):
        raise ValueError("not_finite")
    return stamp, {"point": v}


def _point(msg):
    return _point_values(_stamp(msg), (msg.point.x, msg.point.y, msg.point.z))


def _raw_point(view: memoryview):
    try:
        stamp, _, pos = cdr.read_header(view)
        xyz = _D3.unpack_from(view, _aligned(view, pos, _D3.size))
    except _PARSE_ERRORS as err:
        raise Malformed(str(err)) from err
    return _point_values(stamp, xyz)


def _diagnostics(msg):
    table = {status.name: {kv.key: kv.value for kv in status.values} for status in msg.status}
    messages = {status.name: status.message for status in msg.status}
    return _stamp(msg), {"table": table, "message": messages}


def _raw_diagnostics(view: memoryview):
    read_string, read_u32 = cdr.read_string, cdr.read_u32
    table: dict[str, dict[str, str]] = {}
    messages: dict[str, str] = {}
    try:
        stamp, _, pos = cdr.read_header(view)
        count, pos = read_u32(view, pos)
        for _ in range(count):
            _, pos = cdr.read_u8(view, pos)  # level
            name, pos = read_string(view, pos)
            message, pos = read_string(view, pos)
            _, pos = read_string(view, pos)  # hardware_id
            n, pos = read_u32(view, pos)
            kv = {}
            for _ in range(n):
                key, pos = read_string(view, pos)
                kv[key], pos = read_string(view, pos)
            table[name] = kv
            messages[name] = message
    except _PARSE_ERRORS as err:
        raise Malformed(str(err)) from err
    return stamp, {"table": table, "message": messages}


#: PointField datatype -> numpy dtype (sensor_msgs/PointField constants)
_POINT_FIELD_DTYPES = {1: "i1", 2: "u1", 3: "i2", 4: "u2", 5: "i4", 6: "u4", 7: "f4", 8: "f8"}


def _point_cloud_values(stamp: int, fields, is_bigendian: bool, width: int, height: int, point_step: int, raw):
    """Every point with its named fields (a structured array; camera/features holds one point
    per detected target). ``fields``: (name, offset, datatype, count) of each PointField."""
    names, formats, offsets = [], [], []
    for name, offset, datatype, count in fields:
        if datatype in _POINT_FIELD_DTYPES and count == 1:
            names.append(name)
            formats.append(("<" if not is_bigendian else ">") + _POINT_FIELD_DTYPES[datatype])
            offsets.append(offset)
    count = int(width) * int(height)
    if not names or count == 0 or point_step == 0:
        return stamp, {"points": np.zeros(0, dtype=[(n, "f4") for n in names] or [("x", "f4")])}
    dtype = np.dtype({"names": names, "formats": formats, "offsets": offsets, "itemsize": int(point_step)})
    if len(raw) < count * point_step:
        raise ValueError("short_data")
    points = np.frombuffer(raw, dtype=dtype, count=count).copy()
    return stamp, {"points": points}


def _point_cloud(msg):
    fields = [(f.name, f.offset, f.datatype, f.count) for f in msg.fields]
    return _point_cloud_values(
        _stamp(msg), fields, msg.is_bigendian, msg.width, msg.height, msg.point_step, bytes(msg.data)
    )


def _raw_point_cloud(view: memoryview):
    read_u32, read_u8 = cdr.read_u32, cdr.read_u8
    try:
        stamp, _, pos = cdr.read_header(view)
        height, pos = read_u32(view, pos)
        width, pos = read_u32(view, pos)
        n, pos = read_u32(view, pos)
        fields = []
        for _ in range(n):
            name, pos = cdr.read_string(view, pos)
            offset, pos = read_u32(view, pos)
            datatype, pos = read_u8(view, pos)
            count, pos = read_u32(view, pos)
            fields.append((name, offset, datatype, count))
        is_bigendian, pos = read_u8(view, pos)
        point_step, pos = read_u32(view, pos)
        _, pos = read_u32(view, pos)  # row_step
        data, pos = cdr.read_array(view, pos, "u1")
        read_u8(view, pos)  # is_dense: present, as rclpy's deserialiser requires
    except _PARSE_ERRORS as err:
        raise Malformed(str(err)) from err
    return _point_cloud_values(stamp, fields, bool(is_bigendian), width, height, point_step, data.tobytes())


_CLOCK = struct.Struct("<iI")


def _clock(msg):
    c = msg.clock
    return int(c.sec) * 1_000_000_000 + int(c.nanosec), {}


def _raw_clock(view: memoryview):
    try:
        sec, nanosec = _CLOCK.unpack_from(view, 0)
    except _PARSE_ERRORS as err:
        raise Malformed(str(err)) from err
    return sec * 1_000_000_000 + nanosec, {}


#: type name -> extractor of a deserialised message; topics of other types are counted but not decoded
EXTRACTORS: dict[str, Callable] = {
    "geometry_msgs/msg/PoseArray": _pose_array,
    "sensor_msgs/msg/JointState": _joint_state,
    "geometry_msgs/msg/Twist": _twist,
    "geometry_msgs/msg/TwistStamped": _twist_stamped,
    "nav_msgs/msg/Odometry": _odometry,
    "geometry_msgs/msg/PointStamped": _point,
    "diagnostic_msgs/msg/DiagnosticArray": _diagnostics,
    "rosgraph_msgs/msg/Clock": _clock,
    "sensor_msgs/msg/PointCloud2": _point_cloud,
}

#: type name -> extractor of the message's little-endian CDR body (ros.cdr.body); the same keys
RAW_EXTRACTORS: dict[str, Callable] = {
    "geometry_msgs/msg/PoseArray": _raw_pose_array,
    "sensor_msgs/msg/JointState": _raw_joint_state,
    "geometry_msgs/msg/Twist": _raw_twist,
    "geometry_msgs/msg/TwistStamped": _raw_twist_stamped,
    "nav_msgs/msg/Odometry": _raw_odometry,
    "geometry_msgs/msg/PointStamped": _raw_point,
    "diagnostic_msgs/msg/DiagnosticArray": _raw_diagnostics,
    "rosgraph_msgs/msg/Clock": _raw_clock,
    "sensor_msgs/msg/PointCloud2": _raw_point_cloud,
}


def extract(type_name: str, data: bytes, classes: dict[str, Any]):
    """(stamp_ns | None, values) of one serialised message of a type in EXTRACTORS: read raw when it
    is little-endian CDR and the type has a raw reader, else deserialised by rclpy (``classes``: type
    name -> message class, filled as needed). Raises :class:`Malformed` when the bytes are not such a
    message, ValueError (the reason) when it carries what the report refuses; ImportError and friends
    when the type is not installed (only the rclpy path needs it)."""
    raw = RAW_EXTRACTORS.get(type_name)
    if raw is not None and data[:4] == cdr.HEADER:
        return raw(memoryview(data)[4:])
    from rclpy.serialization import deserialize_message

    cls = classes.get(type_name)
    if cls is None:
        cls = classes[type_name] = message_class(type_name)
    try:
        decoded = deserialize_message(data, cls)
    except Exception as err:  # noqa: BLE001 - whatever rclpy raises for bytes that are not the message
        raise Malformed(str(err)) from err
    return EXTRACTORS[type_name](decoded)


def wanted(topic: str, type_name: str) -> bool:
    """Every topic of a type with an extractor is decoded, whatever its name (so that figures
    written separately, e.g. servo_figures on ``servo/status``, find any recorded topic in
    ``Run.series``); images, IR sweeps, camera_info and markers are only counted."""
    return type_name in EXTRACTORS


def message_class(type_name: str):
    pkg, _, name = type_name.split("/")
    return getattr(importlib.import_module(f"{pkg}.msg"), name)


# ---------------------------------------------------------------------------------------------


def load_run(path: str | Path) -> Run:
    """Read a bag into a :class:`Run` (ground truth as (T, N, 3) arrays, robot topics as
    :class:`Series`)."""
    path = Path(path)
    reader = BagReader(path)
    files = reader.files
    classes: dict[str, Any] = {}
    missing_types: set[str] = set()
    topics: dict[str, dict] = {}
    rows: dict[str, list] = defaultdict(list)
    dropped: dict[str, Counter] = defaultdict(Counter)
    notes: list[str] = []
    for msg in reader.messages():
        entry = topics.get(msg.topic)
        if entry is None:
            entry = topics[msg.topic] = {"type": msg.type, "count": 0, "decoded": 0}
        entry["count"] += 1
        type_name = msg.type
        if not wanted(msg.topic, type_name) or type_name in missing_types:
            continue
        try:
            stamp, values = extract(type_name, msg.data, classes)
        except Malformed:
            dropped[msg.topic]["undecodable"] += 1
            continue
        except ValueError as err:
            dropped[msg.topic][str(err) or "invalid"] += 1
            continue
        except (ImportError, AttributeError):
            missing_types.add(type_name)
            notes.append(
                f"{msg.topic}: type {type_name} is not installed (package {type_name.split('/')[0]}); "
                "its messages are counted, not decoded"
            )
            continue
        rows[msg.topic].append((stamp, msg.log_time, values, msg.publish_time))
        entry["decoded"] += 1
    for name, info in reader.topics.items():  # topics without messages
        topics.setdefault(name, {"type": info.type, "count": 0, "decoded": 0})
    truncated = reader.truncated
    for state in reader.states:
        if state.truncated:
            notes.append(f"{state.path.name}: truncated ({state.error}); read the messages before the truncation")
    record = reader.metadata.get(RECORDER_METADATA)
    metadata = decode_metadata(record) if record is not None else None
    if metadata is None:
        metadata = _custom_data(path)
    series = {topic: _series(r) for topic, r in rows.items()}
    for s in series.values():
        if "table" in s.values:
            s.values.update(diagnostic_columns(s))
    truth_ns, robots, targets = _ground_truth(series, notes)
    robot: dict[int, dict[str, Series]] = defaultdict(dict)
    for topic, s in series.items():
        m = ROBOT_TOPIC.match(topic)
        if m:
            robot[int(m.group(1))][m.group(2)] = s
    for topics_of in robot.values():
        if "cmd_vel" in topics_of and np.all(topics_of["cmd_vel"].stamp < 0):  # an old bag's Twist
            reference = topics_of.get("wheels/state") or topics_of.get("wheels/command")
            assign_ticks(topics_of["cmd_vel"], reference)
    diag = series.get("/diagnostics")
    diagnostics = (  # world_sim's reports (the robots' nodes report on /diagnostics too)
        [(int(st), table) for st, table in zip(diag.stamp, diag.values["table"]) if "world_sim" in table]
        if diag is not None and len(diag)
        else []
    )
    return Run(
        path=path,
        files=files,
        topics=topics,
        truth_ns=truth_ns,
        robots=robots,
        targets=targets,
        robot=dict(robot),
        diagnostics=diagnostics,
        clock=series.get("/clock"),
        recorder_metadata=metadata,
        dropped={k: v for k, v in dropped.items()},
        truncated=truncated,
        notes=notes,
        series=series,
    )


def decode_metadata(values) -> dict:
    """The recorder's metadata record: string values, JSON-encoded where they are not strings
    (swarm_tracking.bag.writer); decoded back where they parse as JSON objects, lists or numbers."""
    import json

    out = {}
    for key, value in dict(values).items():
        try:
            decoded = json.loads(value) if isinstance(value, str) else value
        except ValueError:
            decoded = value
        out[key] = decoded if isinstance(decoded, (dict, list, int, float)) or decoded is None else value
    return out


def _custom_data(path: Path) -> dict | None:
    """Fallback when the mcap has no ``swarm_tracking`` metadata record: metadata.yaml's
    ``custom_data.swarm_tracking`` (the recorder writes both)."""
    meta = path / "metadata.yaml" if path.is_dir() else path.parent / "metadata.yaml"
    if not meta.is_file():
        return None
    try:
        import yaml

        info = yaml.safe_load(meta.read_text()) or {}
        custom = (info.get("rosbag2_bagfile_information") or {}).get("custom_data") or {}
    except Exception:  # noqa: BLE001 - a broken metadata.yaml only loses the recorder's note
        return None
    value = custom.get(RECORDER_METADATA)
    if value is None:
        return None
    decoded = decode_metadata({"_": value})["_"]
    return decoded if isinstance(decoded, dict) else {"value": value}


def _as_number(text) -> float | None:
    try:
        return float(text)
    except (TypeError, ValueError):
        return None


def diagnostic_columns(series: Series) -> dict[str, np.ndarray]:
    """A DiagnosticArray series' KeyValues as columns, one row per message: ``"<status name>/<key>"``
    for every status, and the bare ``"<key>"`` too where only one status name carries that key
    (e.g. ``servo/status``'s ``feature_error_px``). A column is float (NaN where the message lacks
    the key or says "nan") when every present value parses as a number, else an object array
    of strings (None where missing); ``"<status name>/message"`` holds each status' message."""
    tables = series.values["table"]
    messages = series.values.get("message")
    keys: dict[str, set] = defaultdict(set)
    for table in tables:
        for name, kv in table.items():
            for key in kv:
                keys[key].add(name)
    out: dict[str, np.ndarray] = {}

    def column(getter) -> np.ndarray:
        raw = [getter(k) for k in range(len(tables))]
        present = [v for v in raw if v is not None]
        numbers = [_as_number(v) for v in present]
        if present and all(x is not None for x in numbers) and not all(v.lower() in ("true", "false") for v in present):
            return np.array([math.nan if v is None else float(v) for v in raw], float)
        arr = np.empty(len(raw), object)
        arr[:] = raw
        return arr

    for key, names in keys.items():
        for name in names:
            out[f"{name}/{key}"] = column(lambda k, n=name, key=key: tables[k].get(n, {}).get(key))
        if len(names) == 1 and key not in ("table", "message"):
            out[key] = out[f"{next(iter(names))}/{key}"]
    if messages is not None:
        for name in {n for table in messages for n in table}:
            out[f"{name}/message"] = column(lambda k, n=name: messages[k].get(n))
    return out


#: value keys kept as one object per message (their length varies from message to message)
RAGGED = ("poses", "occluded", "points", "table", "message")


def _series(rows: list) -> Series:
    stamps = np.array([-1 if r[0] is None else r[0] for r in rows], np.int64)
    logs = np.array([r[1] for r in rows], np.int64)
    pubs = np.array([r[3] for r in rows], np.int64)
    order = (
        np.argsort(np.where(stamps >= 0, stamps, logs), kind="stable")
        if (stamps >= 0).all()
        else np.argsort(logs, kind="stable")
    )
    values: dict[str, np.ndarray] = {}
    if rows:
        for key in rows[0][2]:
            column = [rows[i][2][key] for i in order]
            try:
                if key in RAGGED:
                    raise ValueError
                arr = np.array(column)
                if arr.dtype == object:
                    raise ValueError
            except ValueError:  # ragged (PoseArray of varying length, dicts): keep a list
                arr = np.empty(len(column), object)
                arr[:] = column
            values[key] = arr
    return Series(stamp=stamps[order], log=logs[order], values=values, pub=pubs[order])


def assign_ticks(twist: Series, reference: Series | None) -> None:
    """Header-less messages (cmd_vel: geometry_msgs/Twist) get the stamp of the tick they answer:
    the last ``reference`` message (the robot's wheels/state, the tick's sensor input) logged
    before them. (choice: the bag's log time is the only clock a Twist carries; in lockstep each
    tick's cmd_vel follows that tick's sensors and precedes the next tick's.) Without a
    reference, the stamp stays -1 and the series is matched by log time only."""
    if reference is None or not len(reference) or not len(twist):
        return
    by_log = np.argsort(reference.log, kind="stable")
    idx = np.searchsorted(reference.log[by_log], twist.log, side="right") - 1
    stamps = np.where(idx >= 0, reference.stamp[by_log][np.clip(idx, 0, None)], -1)
    twist.stamp = stamps.astype(np.int64)


def _ground_truth(series: dict[str, Series], notes: list[str]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(T,) ns, (T, N, 3), (T, M, 3) at the stamps both /world/robots and /world/targets have
    (robots only when the targets topic is missing); duplicate stamps keep the first message.
    A PoseArray grows when a robot is added mid-run (world_sim appends it, issue 11's ``add``
    fault): N (M) is the longest message, and a robot is NaN at the ticks before it appears."""
    rob = series.get("/world/robots")
    if rob is None or not len(rob):
        notes.append("/world/robots missing: no ground truth, the metrics that need it are skipped")
        return np.zeros(0, np.int64), np.zeros((0, 0, 3)), np.zeros((0, 0, 3))

    def table(s: Series) -> dict[int, np.ndarray]:
        out: dict[int, np.ndarray] = {}
        for stamp, poses in zip(s.stamp, s.values["poses"]):
            if int(stamp) not in out:
                out[int(stamp)] = np.asarray(poses, float).reshape(-1, 4)[:, [0, 1, 3]]
        width = max((len(v) for v in out.values()), default=0)
        for stamp, rows in out.items():
            if len(rows) < width:
                out[stamp] = np.vstack([rows, np.full((width - len(rows), 3), np.nan)])
        return out

    rt = table(rob)
    tgt = series.get("/world/targets")
    if tgt is None or not len(tgt):
        notes.append("/world/targets missing: target metrics are skipped")
        stamps = sorted(rt)
        targets = np.zeros((len(stamps), 0, 3))
    else:
        tt = table(tgt)
        stamps = sorted(set(rt) & set(tt))
        targets = np.array([tt[s] for s in stamps], float).reshape(len(stamps), -1, 3)
    robots = np.array([rt[s] for s in stamps], float).reshape(len(stamps), -1, 3)
    return np.array(stamps, np.int64), robots, targets

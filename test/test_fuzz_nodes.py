"""Bad input never crashes a node (issue 11, deliverable 2): a property test with hypothesis.

The eight robot nodes and world_sim are created in this process as their executables create them
(``cls(namespace=...)``, one rclpy context for the module). Each case is one lockstep tick whose
messages went through real CDR serialisation and into the nodes' real subscription callbacks,
one of them malformed: NaN and inf; empty, oversized and wrong-size arrays; wrong encodings and
image sizes; stamps from the past and the future; wrong frame ids. Then a valid tick follows.
Lockstep (the default mode) gets 200 cases per node, realtime 50 more; world_sim's command input
200, each followed by a physics step and the next tick's publication.

For every case: no exception escapes the callbacks; a malformed message is dropped and counted
(RobotNode.drops by kind, a stale stamp as one of StampJoin's incomplete ticks, world_sim's
per-robot ``dropped``); the valid tick after it gets the node's outputs, stamped with that
tick, and nothing the node publishes carries NaN or inf. Odd but well-formed input (an
oversized valid scan, 200 poses, far-away points) needs no count, only the same survival.
"""

from __future__ import annotations

import array
import itertools
import math
import struct
from collections import defaultdict
from dataclasses import dataclass

import numpy as np
import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PointStamped, PoseArray, Twist, TwistStamped
from hypothesis import HealthCheck, given, note, reject, settings
from hypothesis import strategies as st
from nav_msgs.msg import Odometry
from rclpy.context import Context
from rclpy.parameter import Parameter
from rclpy.serialization import deserialize_message, serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import CameraInfo, Image, JointState, LaserScan, PointCloud2, PointField

from swarm_tracking.core.scenario import load_scenario
from swarm_tracking.core.world import World
from swarm_tracking.ros import convert

#: The message type of every topic driven or read here: the one table to change when a topic
#: changes type (e.g. cmd_vel to geometry_msgs/TwistStamped). The nodes' own subscriptions are
#: checked against it, so a change in a node shows up here first.
TOPIC_TYPES = {
    "ir/sweep": LaserScan,
    "ir/scan": LaserScan,
    "camera/image_raw": Image,
    "camera/camera_info": CameraInfo,
    "camera/features": PointCloud2,
    "observation/neighbors": PoseArray,
    "observation/targets": PoseArray,
    "tracking/neighbors": PoseArray,
    "tracking/target": PointStamped,
    "interaction/goal": PointStamped,
    "tracking/target_estimate": Odometry,
    "odom": Odometry,
    "wheels/state": JointState,
    "cmd_vel": TwistStamped,
    "wheels/command": JointState,
    "servo/status": DiagnosticArray,
}
assert TOPIC_TYPES["cmd_vel"] in (Twist, TwistStamped)  # twist_message() and twist_of() build and read both

#: node -> the outputs a valid tick must produce.
NODE_OUTPUTS = {
    "ir_scanner": ["ir/scan"],
    "camera": ["camera/features"],
    "observation": ["observation/neighbors", "observation/targets"],
    "target_tracker": ["tracking/neighbors", "tracking/target"],
    "local_interaction": ["interaction/goal"],
    "nekf_estimator": ["odom", "tracking/target_estimate"],
    "hybrid_servo": ["cmd_vel", "servo/status"],
    "base_driver": ["wheels/command"],
}
NS = "robot_0"
TICK_NS = 50_000_000
INT32_MIN, INT32_MAX = -(2**31), 2**31 - 1
BAD_FLOATS = st.sampled_from([math.nan, -math.nan, math.inf, -math.inf])

#: the frame each input is expressed in (its header.frame_id, prefixed with the robot's namespace)
FRAMES = {
    "ir/sweep": "ir_link",
    "ir/scan": "ir_link",
    "camera/image_raw": "camera_optical_frame",
    "camera/camera_info": "camera_optical_frame",
    "camera/features": "camera_optical_frame",
    "observation/neighbors": "base_link",
    "observation/targets": "base_link",
    "tracking/neighbors": "base_link",
    "tracking/target": "base_link",
    "tracking/target_estimate": "base_link",
    "interaction/goal": "base_link",
    "odom": "odom",
    "cmd_vel": "base_link",
}


def frame(topic: str) -> str:
    return f"{NS}/{FRAMES[topic]}" if topic in FRAMES else ""


def stamp(tick: int):
    return convert.stamp_from_ns(tick * TICK_NS)


def wire(msg):
    """What a subscriber receives: the message through CDR and back."""
    return deserialize_message(serialize_message(msg), type(msg))


# ---------------------------------------------------------------------------------------------
# valid messages of one tick


@pytest.fixture(scope="module")
def world():
    """Robot 0 faces a red target 1.5 m ahead, two neighbours beside it (as in test_robot_nodes)."""
    scenario = load_scenario("default", {"robots.count": 3, "targets.count": 1, "ir.dropout_prob": 0.0})
    scenario = scenario.with_overrides(
        {
            "robots.placement": "explicit",
            "robots.poses": [[3.0, 4.0, 0.0], [3.0, 5.0, 0.0], [3.0, 3.0, 0.0]],
            "targets": [
                {
                    **scenario.targets[0].to_dict(),
                    "trajectory": {"type": "line", "start": [4.5, 4.0], "velocity": [0.0, 0.0]},
                }
            ],
        }
    )
    w = World.from_scenario(scenario)
    return w, w.sense(), scenario


def twist_message(vx: float, vy: float, wz: float, tick: int):
    msg = TOPIC_TYPES["cmd_vel"]()
    twist = getattr(msg, "twist", msg)  # Twist or TwistStamped
    twist.linear.x, twist.linear.y, twist.angular.z = vx, vy, wz
    if hasattr(msg, "header"):
        msg.header.stamp, msg.header.frame_id = stamp(tick), frame("cmd_vel")
    return msg


def twist_of(msg):
    return getattr(msg, "twist", msg)


class Valid:
    """The valid message of each topic at a tick."""

    def __init__(self, world):
        self.world, self.frame, self.scenario = world
        ir = self.scenario.ir
        self.d_min, self.d_max = ir.d_min, ir.d_max
        features = np.zeros(1, convert.FEATURE_DTYPE)
        features["u"], features["v"], features["radius"], features["class_id"] = 0.5, 3.0, 8.0, 0
        features["area"], features["fit"], features["x"], features["y"] = 200.0, 1.0, 1.5, 0.0
        features["xn"], features["yn"] = 0.5 / self.world.camera.fx, 3.0 / self.world.camera.fy
        self.features = features

    def __call__(self, topic: str, tick: int):
        s, f = stamp(tick), frame(topic)
        if topic in ("ir/sweep", "ir/scan"):
            return convert.laser_scan(self.frame.ir_ranges[0], s, f, self.d_min, self.d_max, 0.05)
        if topic == "camera/image_raw":
            return convert.image_rgb8(self.frame.images[0], s, f)
        if topic == "camera/camera_info":
            return convert.camera_info(self.world.camera, s, f)
        if topic == "camera/features":
            return convert.features_cloud(self.features, s, f)
        if topic == "observation/neighbors":
            return convert.points_pose_array(np.array([[0.0, 1.0], [0.0, -1.0]]), s, f)
        if topic == "observation/targets":
            return convert.points_pose_array(np.array([[1.5, 0.0]]), s, f, z=np.array([0.0]))
        if topic == "tracking/neighbors":
            c, h = math.cos(math.pi / 6), math.sin(math.pi / 6)
            return convert.points_pose_array(np.array([[c, h], [c, -h]]), s, f, z=np.zeros(2))
        if topic == "tracking/target":
            return convert.point_stamped([1.5, 0.0], s, f, tag=0.0)
        if topic == "interaction/goal":
            return convert.point_stamped([0.3, 0.1], s, f)
        if topic == "tracking/target_estimate":
            return convert.odometry(s, f, f"{NS}/target", [1.5, 0.0, 0.0], [0.1, 0.0, 0.0], np.eye(3) * 0.01)
        if topic == "odom":
            return convert.odometry(s, f, f"{NS}/base_link", [0.2, 0.1, 0.3], [0.1, 0.0, 0.05], np.eye(3) * 0.01)
        if topic == "wheels/state":
            return convert.joint_state(s, [0.0, 0.1, 0.2], [0.5, 0.0, -0.5], [0.01, 0.0, -0.01])
        if topic == "cmd_vel":
            return twist_message(0.2, 0.05, 0.3, tick)
        if topic == "wheels/command":
            return convert.joint_state(s, velocity=[1.0, 0.0, -1.0], effort=[0.05, 0.0, -0.05])
        raise KeyError(topic)


# ---------------------------------------------------------------------------------------------
# malformations: each returns (message, must it be counted?)


@dataclass
class Bad:
    msg: object
    counted: bool  # a malformed message: must be dropped and counted
    what: str


def mutate_not_finite(draw, msg, topic, node):
    bad = draw(BAD_FLOATS)
    if isinstance(msg, LaserScan):
        where = draw(st.sampled_from(["ranges", "angle_min", "angle_increment", "range_min", "range_max"]))
        if where == "ranges":
            if math.isinf(bad):  # +-inf in ranges are REP-117's "no return" / "too close", well formed
                bad = math.nan
            i = draw(st.integers(0, len(msg.ranges) - 1))
            msg.ranges[i] = bad
        else:
            setattr(msg, where, bad)
        return Bad(msg, True, f"{where} = {bad}")
    if isinstance(msg, PointCloud2):
        rows = msg.width * msg.height
        if rows == 0:
            return None
        name = draw(st.sampled_from(convert.FEATURE_FIELDS))
        offset = {f.name: f.offset for f in msg.fields}[name] + msg.point_step * draw(st.integers(0, rows - 1))
        data = bytearray(msg.data)
        data[offset : offset + 4] = struct.pack("<f", bad)
        msg.data = bytes(data)
        return Bad(msg, True, f"feature {name} = {bad}")
    if isinstance(msg, PoseArray):
        if not msg.poses:
            return None
        pose = msg.poses[draw(st.integers(0, len(msg.poses) - 1))]
        axis = draw(st.sampled_from("xyz"))
        setattr(pose.position, axis, bad)
        return Bad(msg, True, f"pose position.{axis} = {bad}")
    if isinstance(msg, PointStamped):
        axis = draw(st.sampled_from("xyz"))
        setattr(msg.point, axis, bad)
        return Bad(msg, True, f"point.{axis} = {bad}")
    if isinstance(msg, Odometry):
        where = draw(
            st.sampled_from(
                [
                    "pose.pose.position.x",
                    "pose.pose.position.y",
                    "pose.pose.orientation.z",
                    "pose.pose.orientation.w",
                    "pose.pose.orientation.x",
                    "twist.twist.linear.x",
                    "twist.twist.linear.y",
                    "twist.twist.angular.z",
                ]
            )
        )
        *path, last = where.split(".")
        target = msg
        for part in path:
            target = getattr(target, part)
        setattr(target, last, bad)
        return Bad(msg, True, f"{where} = {bad}")
    if isinstance(msg, CameraInfo):
        i = draw(st.sampled_from([0, 2, 4, 5]))
        k = np.array(msg.k, float)
        k[i] = bad
        msg.k = k
        return Bad(msg, True, f"K[{i}] = {bad}")
    if isinstance(msg, JointState):
        field = "effort" if topic == "wheels/command" else "velocity"
        values = np.array(getattr(msg, field), float)
        values[draw(st.integers(0, 2))] = bad
        setattr(msg, field, array.array("d", values.tobytes()))
        return Bad(msg, True, f"{field} contains {bad}")
    if topic == "cmd_vel":
        twist = twist_of(msg)
        part, axis = draw(st.sampled_from([("linear", "x"), ("linear", "y"), ("angular", "z")]))
        setattr(getattr(twist, part), axis, bad)
        return Bad(msg, True, f"{part}.{axis} = {bad}")
    return None


def mutate_extreme(draw, msg, topic, node):
    """Finite but odd values: far away, huge, negative. Not malformed: survive, no count needed."""
    value = draw(st.one_of(st.floats(-1e6, 1e6, width=32), st.sampled_from([0.0, -0.0, 1e-30, -1e30, 1e30])))
    if isinstance(msg, LaserScan):
        ranges = np.array(msg.ranges, np.float32)
        ranges[draw(st.integers(0, len(ranges) - 1))] = value
        msg.ranges = array.array("f", ranges.tobytes())
        return Bad(msg, False, f"a range of {value}")
    if isinstance(msg, PointStamped):
        setattr(msg.point, draw(st.sampled_from("xyz")), value)
        return Bad(msg, False, f"point coordinate {value}")
    if isinstance(msg, PoseArray) and msg.poses:
        setattr(msg.poses[0].position, draw(st.sampled_from("xyz")), value)
        return Bad(msg, False, f"pose coordinate {value}")
    if isinstance(msg, Odometry):
        msg.pose.pose.position.x = value
        msg.twist.twist.linear.y = draw(st.floats(-1e3, 1e3))
        return Bad(msg, False, f"odometry x {value}")
    if isinstance(msg, PointCloud2) and msg.width:
        name = draw(st.sampled_from(convert.FEATURE_FIELDS))
        offset = {f.name: f.offset for f in msg.fields}[name]
        data = bytearray(msg.data)
        data[offset : offset + 4] = struct.pack("<f", value)
        msg.data = bytes(data)
        return Bad(msg, False, f"feature {name} = {value}")
    if isinstance(msg, JointState):
        field = "effort" if topic == "wheels/command" else "velocity"
        values = np.array(getattr(msg, field), float)
        values[draw(st.integers(0, 2))] = value
        setattr(msg, field, array.array("d", values.tobytes()))
        return Bad(msg, False, f"{field} value {value}")
    if topic == "cmd_vel":
        twist_of(msg).linear.x = value
        return Bad(msg, False, f"linear.x {value}")
    return None


def mutate_size(draw, msg, topic, node):
    """Empty, oversized and wrong-size arrays."""
    if isinstance(msg, LaserScan):
        kind = draw(st.sampled_from(["empty", "wrong", "oversized", "intensities"]))
        if kind == "empty":
            msg.ranges = array.array("f")
            return Bad(msg, True, "empty ranges")
        if kind == "wrong":  # a cell count that does not match the angle increment
            n = draw(st.integers(1, 2000).filter(lambda n: abs(n - len(msg.ranges)) > 1))
            msg.ranges = array.array("f", np.full(n, 1.0, np.float32).tobytes())
            return Bad(msg, True, f"{n} ranges for an increment of {len(msg.ranges)} cells")
        if kind == "oversized":  # a consistent but much finer sweep
            n = draw(st.integers(361, 3000))
            values = draw(st.floats(0.0, 5.0, width=32))
            return Bad(
                convert.laser_scan(
                    np.full(n, values), msg.header.stamp, msg.header.frame_id, msg.range_min, msg.range_max, 0.05
                ),
                False,
                f"{n} cells of {values}",
            )
        n = draw(st.integers(0, 500))
        msg.intensities = array.array("f", np.ones(n, np.float32).tobytes())
        return Bad(msg, False, f"{n} intensities")
    if isinstance(msg, Image):
        kind = draw(st.sampled_from(["truncated", "extended", "zero", "step", "resized", "tiny"]))
        data = bytes(msg.data)
        if kind == "truncated":
            msg.data = data[: draw(st.integers(0, len(data) - 1))]
        elif kind == "extended":
            msg.data = data + bytes(draw(st.integers(1, 5000)))
        elif kind == "zero":
            setattr(msg, draw(st.sampled_from(["width", "height"])), 0)
        elif kind == "step":
            msg.step = draw(st.integers(0, msg.width * 3 - 1))
        else:  # a consistent image of another size than camera_info says
            w = draw(st.integers(1, 64)) if kind == "tiny" else draw(st.integers(161, 400))
            h = draw(st.integers(1, 48)) if kind == "tiny" else draw(st.integers(1, 240))
            if (w, h) == (msg.width, msg.height):
                return None
            pixels = np.full((h, w, 3), draw(st.integers(0, 255)), np.uint8)
            return Bad(
                convert.image_rgb8(pixels, msg.header.stamp, msg.header.frame_id), node == "camera", f"{w}x{h} image"
            )
        return Bad(msg, True, f"image {kind}")
    if isinstance(msg, CameraInfo):
        kind = draw(st.sampled_from(["zero", "resized"]))
        if kind == "zero":
            setattr(msg, draw(st.sampled_from(["width", "height"])), 0)
            return Bad(msg, True, "camera_info of no size")
        msg.width, msg.height = draw(st.integers(1, 4000)), draw(st.integers(1, 4000))
        # hybrid_servo takes the new size; the camera drops an image that does not match it, but in
        # realtime the image may meet the next (right) camera_info instead: no count required
        return Bad(msg, False, "camera_info resized")
    if isinstance(msg, PointCloud2):
        kind = draw(st.sampled_from(["truncated", "width", "step", "fields", "datatype", "empty", "oversized"]))
        if kind == "truncated":
            msg.data = bytes(msg.data)[: draw(st.integers(0, max(0, len(msg.data) - 1)))]
            if msg.width == 0:
                return None
        elif kind == "width":
            msg.width = draw(st.integers(msg.width + 1, 100000))
        elif kind == "step":
            msg.point_step = 0
            if msg.width == 0:
                return None
        elif kind == "fields":
            drop = draw(st.sampled_from(["u", "v", "radius", "class_id"]))
            msg.fields = [f for f in msg.fields if f.name != drop]
        elif kind == "datatype":
            name = draw(st.sampled_from(["u", "v", "radius", "class_id"]))
            msg.fields = [
                PointField(
                    name=f.name, offset=f.offset, datatype=PointField.FLOAT64 if f.name == name else f.datatype, count=1
                )
                for f in msg.fields
            ]
        else:
            n = 0 if kind == "empty" else draw(st.integers(2, 300))
            rows = np.zeros(n, convert.FEATURE_DTYPE)
            for name in convert.FEATURE_FIELDS:
                rows[name] = draw(st.floats(-50.0, 50.0, width=32))
            rows["class_id"] = draw(st.integers(-3, 12))
            rows["radius"] = np.abs(rows["radius"])
            return Bad(convert.features_cloud(rows, msg.header.stamp, msg.header.frame_id), False, f"{n} features")
        return Bad(msg, True, f"cloud {kind}")
    if isinstance(msg, PoseArray):
        n = draw(st.sampled_from([0, 1, 2, 3, 50, 200]))
        points = np.array(draw(st.lists(st.tuples(st.floats(-20, 20), st.floats(-20, 20)), min_size=n, max_size=n)))
        tags = np.array(draw(st.lists(st.sampled_from([0.0, 1.0, 2.0, 7.0, -1.0]), min_size=n, max_size=n)))
        return Bad(
            convert.points_pose_array(points.reshape(-1, 2), msg.header.stamp, msg.header.frame_id, z=tags),
            False,
            f"{n} poses",
        )
    if isinstance(msg, JointState):
        field = draw(st.sampled_from(["effort" if topic == "wheels/command" else "velocity", "position"]))
        n = draw(st.sampled_from([0, 1, 2, 4, 6, 1000]))
        setattr(msg, field, array.array("d", np.ones(n).tobytes()))
        # world_sim reads effort, the robot nodes velocity; a wrong-size position is not used
        return Bad(msg, field != "position", f"{n} {field} values")
    return None


ENCODINGS = ["mono8", "mono16", "rgba8", "bgra8", "16UC1", "32FC1", "yuv422", "bayer_rggb8", "", "RGB8", "rgb16"]


def mutate_encoding(draw, msg, topic, node):
    if not isinstance(msg, Image):
        return None
    msg.encoding = draw(st.one_of(st.sampled_from(ENCODINGS), st.text(st.characters(min_codepoint=32), max_size=20)))
    if msg.encoding in ("rgb8", "bgr8"):  # bgr8 is valid (colours swapped): no count
        return Bad(msg, False, f"encoding {msg.encoding}")
    return Bad(msg, True, f"encoding {msg.encoding!r}")


def mutate_stamp(draw, msg, topic, node, tick: int, answered: int):
    if not hasattr(msg, "header"):
        return None
    if draw(st.booleans()):
        ahead_ns = draw(st.one_of(st.integers(int(1.5e9), int(1e18)), st.just(None)))
        msg.header.stamp = (
            convert.stamp_from_ns(tick * TICK_NS + ahead_ns)
            if ahead_ns is not None
            else type(msg.header.stamp)(sec=INT32_MAX, nanosec=999_999_999)
        )
        return Bad(msg, True, f"stamp {convert.ns_from_stamp(msg.header.stamp) * 1e-9:.3f} s from the future")
    # from the past: at or before the last tick the node answered
    past = draw(st.one_of(st.integers(0, 50), st.just(None)))
    if past is not None:
        msg.header.stamp = stamp(answered - past)
    else:
        msg.header.stamp = type(msg.header.stamp)(
            sec=draw(st.integers(INT32_MIN, 0)), nanosec=draw(st.integers(0, 999_999_999))
        )
    if topic == "cmd_vel" and convert.ns_from_stamp(msg.header.stamp) == 0:  # 0 = unstamped (teleop): well formed
        msg.header.stamp = type(msg.header.stamp)(sec=0, nanosec=1)
    return Bad(msg, True, f"stamp {convert.ns_from_stamp(msg.header.stamp) * 1e-9:.3f} s from the past")


def mutate_frame(draw, msg, topic, node):
    if not hasattr(msg, "header") or topic not in FRAMES:
        return None
    right = frame(topic)
    wrong = draw(
        st.one_of(
            st.sampled_from(
                [
                    "",
                    "world",
                    "map",
                    "base_link_",
                    f"{right}/",
                    f"{NS}/{FRAMES[topic]}_2",
                    f"{NS}/" + ("odom" if FRAMES[topic] != "odom" else "base_link"),
                    "robot_0/ir_link",
                ]
            ),
            st.text(st.characters(min_codepoint=32, max_codepoint=0x2FFF), max_size=40),
        )
        .filter(lambda f: f.rsplit("/", 1)[-1] != FRAMES[topic])  # the robot prefix is not checked
        # a cmd_vel with no frame is a teleop tool's TwistStamped: taken as base_link
        .filter(lambda f: f or topic != "cmd_vel")
    )
    msg.header.frame_id = wrong
    return Bad(msg, True, f"frame {wrong!r} instead of {right!r}")


MUTATIONS = ["not_finite", "extreme", "size", "encoding", "stamp", "frame"]


def malformed(draw, valid, topics: list[str], node: str, tick: int, answered: int):
    """(topic, Bad): one input of the tick made malformed (or odd)."""
    mutators = {
        "not_finite": mutate_not_finite,
        "extreme": mutate_extreme,
        "size": mutate_size,
        "encoding": mutate_encoding,
        "stamp": lambda d, m, t, n: mutate_stamp(d, m, t, n, tick, answered),
        "frame": mutate_frame,
    }
    options = [(t, k) for t in topics for k in MUTATIONS]
    for _ in range(20):
        topic, kind = draw(st.sampled_from(options))
        bad = mutators[kind](draw, wire(valid(topic, tick)), topic, node)
        if bad is not None:
            return topic, kind, bad
    return topic, "none", Bad(wire(valid(topic, tick)), False, "valid")


# ---------------------------------------------------------------------------------------------
# the nodes in this process


def finite_everywhere(msg) -> bool:
    """No NaN or inf in any float field of a message (PointCloud2: in its features). A LaserScan's
    ranges may hold +inf, REP-117's "no return" (and -inf, "too close"), but never NaN."""
    if isinstance(msg, LaserScan):
        ranges = np.asarray(msg.ranges, float)
        if np.any(np.isnan(ranges)):
            return False
        rest = [np.asarray(msg.intensities, float), [msg.angle_min, msg.angle_max, msg.range_min, msg.range_max]]
        return all(np.all(np.isfinite(np.asarray(r, float))) for r in rest)
    if isinstance(msg, PointCloud2):
        rows = convert.features_from_cloud(msg)
        return all(np.all(np.isfinite(rows[name])) for name in convert.FEATURE_FIELDS)
    for name, kind in msg.get_fields_and_field_types().items():
        value = getattr(msg, name)
        if hasattr(value, "get_fields_and_field_types"):
            if not finite_everywhere(value):
                return False
        elif isinstance(value, (list, tuple)) and value and hasattr(value[0], "get_fields_and_field_types"):
            if not all(finite_everywhere(v) for v in value):
                return False
        elif "float" in kind or "double" in kind:
            if not np.all(np.isfinite(np.asarray(value, float))):
                return False
    return True


class Driven:
    """One node and the means to drive it: its subscription callbacks by topic, its outputs captured."""

    def __init__(self, node):
        self.node = node
        self.callbacks = {}
        for sub in node.subscriptions:
            relative = sub.topic_name.removeprefix(f"/{NS}/")
            if sub.topic_name == "/clock":
                self.clock = sub.callback
                continue
            assert sub.msg_type is TOPIC_TYPES.get(relative, sub.msg_type), (
                f"{node.get_name()} subscribes {relative} as {sub.msg_type.__name__}: update TOPIC_TYPES"
            )
            # a raw subscription (world_sim's inputs, RobotNode.subscribe_input's raw_parse) takes the bytes
            self.callbacks[relative] = self._serialised(sub.callback) if sub.raw else sub.callback
        self.published = defaultdict(list)
        for pub in node.publishers:
            pub.publish = self._recorder(pub.topic_name.removeprefix(f"/{NS}/"), pub.publish, pub.msg_type)
        # each case a fresh stretch of ticks: what a failed case left pending is in the past
        self.ticks = itertools.count(1000, 100)
        self.answered = 0  # the last valid tick answered

    @staticmethod
    def _serialised(callback):
        def deliver(msg):
            try:
                data = serialize_message(msg)
            except UnicodeEncodeError:  # a lone surrogate: no publisher can send it (DDS strings are UTF-8)
                reject()
            callback(data)

        return deliver

    def _recorder(self, topic, publish, msg_type):
        def record(msg):  # base_driver publishes serialised CDR (ros.cdr): what a receiver decodes
            self.published[topic].append(deserialize_message(msg, msg_type) if isinstance(msg, bytes) else msg)
            publish(msg)

        return record

    def set_clock(self, tick: int) -> None:
        self.clock(Clock(clock=stamp(tick)))

    def counted(self) -> int:
        joins = getattr(self.node, "_joins", [])
        return sum(self.node.drops.values()) + sum(j.incomplete_ticks for j in joins)


@pytest.fixture(scope="module")
def context():
    ctx = Context()
    rclpy.init(context=ctx)
    yield ctx
    rclpy.shutdown(context=ctx)


def make_robot_nodes(context, world, mode: str):
    """The eight nodes of a robot in ``mode`` (lockstep joins by exact stamp, realtime by latest value)."""
    from swarm_tracking.nodes.robot import node_classes

    valid = Valid(world)
    nodes = {}
    for cls in node_classes():
        node = cls(namespace=f"/{NS}", context=context, parameter_overrides=[Parameter("mode", value=mode)])
        assert node.mode == mode
        driven = Driven(node)
        nodes[node.get_name()] = driven
    assert sorted(nodes) == sorted(NODE_OUTPUTS)
    for driven in nodes.values():  # good ticks first: every input has a latest value, "past" has a meaning
        tick = next(driven.ticks)
        driven.set_clock(tick)
        feed(driven, {t: valid(t, tick) for t in driven.callbacks}, list(driven.callbacks))
        valid_tick(driven, valid, tick + 1)
    return nodes, valid


@pytest.fixture(scope="module")
def lockstep_nodes(context, world):
    nodes, valid = make_robot_nodes(context, world, "lockstep")
    yield nodes, valid
    for driven in nodes.values():
        driven.node.destroy_node()


@pytest.fixture(scope="module")
def realtime_nodes(context, world):
    nodes, valid = make_robot_nodes(context, world, "realtime")
    yield nodes, valid
    for driven in nodes.values():
        driven.node.destroy_node()


def feed(driven: Driven, messages: dict, order) -> None:
    for topic in order:
        driven.callbacks[topic](wire(messages[topic]) if not isinstance(messages[topic], Bad) else messages[topic].msg)


def valid_tick(driven: Driven, valid, tick: int, order=None) -> None:
    """A tick of valid input: every output appears, stamped with the tick, all finite."""
    before = {t: len(driven.published[t]) for t in NODE_OUTPUTS[driven.node.get_name()]}
    driven.set_clock(tick)
    topics = order or list(driven.callbacks)
    feed(driven, {t: valid(t, tick) for t in topics}, topics)
    for topic, count in before.items():
        new = driven.published[topic][count:]
        assert new, f"{driven.node.get_name()}: no {topic} for the valid tick {tick}"
        for msg in new:
            if hasattr(msg, "header"):
                assert convert.ns_from_stamp(msg.header.stamp) == tick * TICK_NS, f"{topic} stamped otherwise"
            assert finite_everywhere(msg), f"{driven.node.get_name()}: {topic} carries NaN or inf: {msg}"
    driven.answered = tick


@pytest.mark.parametrize("name", list(NODE_OUTPUTS))
@settings(max_examples=200, deadline=None, suppress_health_check=list(HealthCheck))
@given(data=st.data())
def test_a_robot_node_drops_and_counts_malformed_input_and_keeps_publishing(lockstep_nodes, name, data):
    """Lockstep, the default mode and the one every tick of a run depends on: 200 cases per node."""
    check_case(lockstep_nodes, name, data)


@pytest.mark.parametrize("name", list(NODE_OUTPUTS))
@settings(max_examples=50, deadline=None, suppress_health_check=list(HealthCheck))
@given(data=st.data())
def test_the_same_in_realtime_mode(realtime_nodes, name, data):
    """Realtime joins by latest value: other code paths (a stale stamp is a drop of kind 'past')."""
    check_case(realtime_nodes, name, data)


def check_case(robot_nodes, name: str, data) -> None:
    """One tick with one malformed input, then a valid tick."""
    nodes, valid = robot_nodes
    driven = nodes[name]
    tick = next(driven.ticks)
    topics = list(driven.callbacks)
    topic, kind, bad = malformed(data.draw, valid, topics, name, tick, driven.answered)
    order = data.draw(st.permutations(topics))
    messages = {t: valid(t, tick) for t in topics}
    messages[topic] = bad
    note(f"{name}: tick {tick} (last answered {driven.answered}), {topic} {kind}: {bad.what}; order {order}")
    before = driven.counted()
    before_outputs = {t: len(driven.published[t]) for t in NODE_OUTPUTS[name]}
    driven.set_clock(tick)
    feed(driven, messages, order)
    for t, count in before_outputs.items():  # whatever the malformed tick published is clean
        for msg in driven.published[t][count:]:
            assert finite_everywhere(msg), f"{name}: {t} carries NaN or inf after {bad.what}: {msg}"
            if hasattr(msg, "header") and kind == "stamp":
                assert convert.ns_from_stamp(msg.header.stamp) == tick * TICK_NS, "a bad stamp leaked into an output"
    valid_tick(driven, valid, tick + 1, data.draw(st.permutations(topics)))
    if bad.counted:
        assert driven.counted() > before, f"{name}: {topic} with {bad.what} was not counted"


# ---------------------------------------------------------------------------------------------
# world_sim's command input


@pytest.fixture(scope="module")
def world_sim(context):
    from swarm_tracking.nodes.world_sim import WorldSim

    overrides = [
        Parameter("robots.count", value=2),
        Parameter("targets.count", value=1),
        Parameter("print_summary", value=False),
    ]
    sim = WorldSim(context=context, parameter_overrides=overrides)
    callbacks = {
        sub.topic_name: sub.callback for sub in sim.subscriptions if sub.topic_name.endswith("/wheels/command")
    }
    assert sorted(callbacks) == ["/robot_0/wheels/command", "/robot_1/wheels/command"]
    published = defaultdict(list)

    def decoded(msg, msg_type):  # world_sim publishes serialised CDR (ros.cdr): what a receiver decodes
        return deserialize_message(msg, msg_type) if isinstance(msg, bytes) else msg

    for pub in sim.publishers:
        original = pub.publish
        pub.publish = lambda msg, topic=pub.topic_name, original=original, msg_type=pub.msg_type: (
            published[topic].append(decoded(msg, msg_type)),
            original(msg),
        )
    yield sim, callbacks, published
    sim.destroy_node()


def command(stamp_ns: int, effort=(0.05, 0.0, -0.05)) -> JointState:
    return wire(convert.joint_state(convert.stamp_from_ns(stamp_ns), velocity=[1.0, 0.0, -1.0], effort=list(effort)))


@settings(max_examples=200, deadline=None, suppress_health_check=list(HealthCheck))
@given(data=st.data())
def test_world_sim_drops_and_counts_malformed_commands_and_keeps_ticking(world_sim, data):
    sim, callbacks, published = world_sim
    robot = data.draw(st.integers(0, 1))
    slot = sim.commands[robot]
    now = sim.time_ns
    msg = command(now)
    kind = data.draw(st.sampled_from(["not_finite", "size", "future", "past", "extreme", "other_fields"]))
    counted = True
    if kind == "not_finite":
        effort = np.array(msg.effort)
        effort[data.draw(st.integers(0, 2))] = data.draw(BAD_FLOATS)
        msg.effort = array.array("d", effort.tobytes())
    elif kind == "size":
        msg.effort = array.array("d", np.zeros(data.draw(st.sampled_from([0, 1, 2, 4, 9, 10000]))).tobytes())
    elif kind == "future":
        msg.header.stamp = convert.stamp_from_ns(now + data.draw(st.integers(1, int(1e15))))
    elif kind == "past":  # older than the command it already holds
        msg.header.stamp = convert.stamp_from_ns(slot.stamp_ns - data.draw(st.integers(1, 10**12)))
    elif kind == "extreme":  # finite torques, clamped by the world: no count needed
        msg.effort = array.array(
            "d", np.array(data.draw(st.lists(st.floats(-1e300, 1e300), min_size=3, max_size=3))).tobytes()
        )
        counted = False
    else:  # velocity, position and names are not used: not malformed for world_sim
        msg.velocity = array.array("d", np.full(data.draw(st.integers(0, 20)), data.draw(BAD_FLOATS)).tobytes())
        msg.name = data.draw(st.lists(st.text(max_size=5), max_size=4))
        counted = False
    note(f"robot {robot}, {kind}: effort {list(msg.effort)[:4]} stamp {convert.ns_from_stamp(msg.header.stamp)}")
    before = sum(slot.dropped.values())
    topic = f"/robot_{robot}/wheels/command"
    callbacks[topic](wire(msg))
    if counted:
        assert sum(slot.dropped.values()) == before + 1, f"{kind} command not dropped and counted"
    # a valid command for this tick is then taken, the world steps and publishes the next tick
    received = slot.received
    callbacks[topic](command(now))
    assert slot.received == received + 1 and slot.stamp_ns == now
    assert np.array_equal(slot.torques, [0.05, 0.0, -0.05])
    torques = np.array([s.torques for s in sim.commands]).reshape(-1, 3)
    if kind == "extreme":
        callbacks[topic](msg)  # the extreme torques themselves are applied: the physics must cope
        torques[robot] = sim.commands[robot].torques
    sim.world.step(torques, sim.dt, sim.substeps)
    sim.time_ns += sim.dt_ns
    sim.ticks_done += 1
    clocks = len(published["/clock"])
    sim.publish_tick()
    assert len(published["/clock"]) == clocks + 1
    assert convert.ns_from_stamp(published["/clock"][-1].clock) == sim.time_ns
    assert np.all(np.isfinite(sim.world.poses())), "the world's poses went non-finite"
    for name in ("/robot_0/wheels/state", "/world/robots"):
        assert finite_everywhere(published[name][-1]), f"{name} carries NaN or inf"

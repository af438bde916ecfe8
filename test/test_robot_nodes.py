"""Each of the eight robot nodes as its own process (`<node> --ros-args -r __ns:=/robot_N`, what
`ros2 run` starts), fed real messages from this process: it answers each input tick with its
output, stamped with the input's stamp, and survives malformed input."""

from __future__ import annotations

import math
import threading
import time

import numpy as np
import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PointStamped, PoseArray, TwistStamped
from nav_msgs.msg import Odometry
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from rosproc import executable, start, stop
from sensor_msgs.msg import CameraInfo, Image, JointState, LaserScan, PointCloud2

from swarm_tracking.core.scenario import load_scenario
from swarm_tracking.core.world import World
from swarm_tracking.ros import convert
from swarm_tracking.ros.qos import RELIABLE

NODES = [
    "ir_scanner",
    "camera",
    "observation",
    "target_tracker",
    "local_interaction",
    "nekf_estimator",
    "hybrid_servo",
    "base_driver",
]
NAMESPACE = {name: f"/robot_{20 + i}" for i, name in enumerate(NODES)}
TICK_NS = 50_000_000


@pytest.fixture(scope="module")
def world_frame():
    """A world with robot 0 facing a target 1.5 m ahead and two neighbours beside it."""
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
    world = World.from_scenario(scenario)
    return world, world.sense()


@pytest.fixture(scope="module")
def node_processes(ros_env):
    # hybrid_servo without the default initial survey, whose first ticks turn at max_yaw_rate whatever the
    # law says (test_servo has the survey's own test): test_hybrid_servo_commands_a_velocity judges the law
    extra = {"hybrid_servo": ["-p", "initial_survey:=false"]}
    procs = {
        name: start(
            [executable(name), "--ros-args", "-r", f"__ns:={NAMESPACE[name]}", *extra.get(name, [])], env=ros_env
        )
        for name in NODES
    }
    yield procs
    for proc in procs.values():
        if proc.poll() is None:
            stop(proc)


class Harness:
    """Publishers and subscriptions of one node's namespace, spun in a background thread."""

    def __init__(self):
        rclpy.init()
        self.node = Node("node_test_harness")
        self.executor = SingleThreadedExecutor()
        self.executor.add_node(self.node)
        self.received: dict[str, list] = {}
        self.pubs: dict[str, object] = {}
        self.lock = threading.Lock()
        self.running = True
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()
        self.clock = self.node.create_publisher(Clock, "/clock", RELIABLE)

    def _spin(self):
        while self.running:
            self.executor.spin_once(timeout_sec=0.02)

    def publisher(self, msg_type, topic):
        with self.lock:
            if topic not in self.pubs:
                self.pubs[topic] = self.node.create_publisher(msg_type, topic, RELIABLE)
            return self.pubs[topic]

    def listen(self, msg_type, topic):
        with self.lock:
            self.received[topic] = []
            return self.node.create_subscription(
                msg_type, topic, lambda m, t=topic: self.received[t].append(m), RELIABLE
            )

    def wait(self, predicate, timeout=20.0) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if predicate():
                return True
            time.sleep(0.02)
        return False

    def connect(self, inputs: dict, outputs: dict, timeout=30.0):
        """Publishers of ``inputs`` and subscriptions of ``outputs``, once each is matched: the inputs'
        publishers and /clock's with the nodes' subscriptions (every node's TimeSource: a tick's
        /clock lost to a late match leaves a node's clock behind the stamps it is sent), the outputs'
        subscriptions with the node's publisher (an output published before its match is lost:
        volatile, and ros.intra writes to DDS only for a matched outside subscriber). CI once
        lost ir_scanner's first tick so: no output in 20 s, under the other worker's swarm."""
        subs = {topic: self.listen(msg_type, topic) for topic, msg_type in outputs.items()}
        pubs = {topic: self.publisher(msg_type, topic) for topic, msg_type in inputs.items()}
        ok = self.wait(
            lambda: (
                all(p.get_subscription_count() > 0 for p in pubs.values())
                and all(sub.get_publisher_count() > 0 for sub in subs.values())
                and self.clock.get_subscription_count() >= len(NODES)
            ),
            timeout,
        )
        assert ok, f"node did not connect: inputs {list(inputs)}, outputs {list(outputs)}"
        return pubs

    def close(self):
        self.running = False
        self.thread.join(timeout=5)
        self.node.destroy_node()
        rclpy.shutdown()


@pytest.fixture(scope="module")
def harness(node_processes):
    h = Harness()
    yield h
    h.close()


def stamp(tick: int):
    return convert.stamp_from_ns(tick * TICK_NS)


def sweep_msg(ranges, tick):
    return convert.laser_scan(ranges, stamp(tick), "ir_link", 0.05, 2.5, 0.05)


def tick_inputs(harness, pubs, messages: dict, tick: int):
    harness.clock.publish(Clock(clock=stamp(tick)))
    for topic, msg in messages.items():
        pubs[topic].publish(msg)


def outputs_for(harness, topic, tick, count=1, timeout=20.0):
    ok = harness.wait(
        lambda: sum(convert.ns_from_stamp(m.header.stamp) == tick * TICK_NS for m in harness.received[topic]) >= count,
        timeout,
    )
    assert ok, (
        f"no {topic} stamped tick {tick}; got stamps "
        f"{[convert.ns_from_stamp(m.header.stamp) for m in harness.received[topic]]}"
    )
    return [m for m in harness.received[topic] if convert.ns_from_stamp(m.header.stamp) == tick * TICK_NS]


# ---------------------------------------------------------------------------------------------


def test_ir_scanner_updates_the_sweep_and_survives_bad_scans(harness, world_frame, node_processes):
    ns = NAMESPACE["ir_scanner"]
    _, frame = world_frame
    pubs = harness.connect({f"{ns}/ir/sweep": LaserScan}, {f"{ns}/ir/scan": LaserScan})
    sweep = frame.ir_ranges[0]
    tick_inputs(harness, pubs, {f"{ns}/ir/sweep": sweep_msg(sweep, 1)}, 1)
    (scan,) = outputs_for(harness, f"{ns}/ir/scan", 1)
    assert len(scan.ranges) == 180 and len(scan.intensities) == 180
    returns = np.isfinite(np.array(scan.ranges))
    assert returns.sum() >= np.count_nonzero(sweep) - 3
    assert np.all(np.isposinf(np.array(scan.ranges)[~returns]))  # no return is +inf (REP-117), never 0
    assert np.all(np.isposinf(np.array(sweep_msg(sweep, 1).ranges)[sweep == 0]))  # world_sim's sweep too
    assert max(scan.intensities) > 0.02  # the Sobel edge strength marks the neighbours' edges
    # malformed sweeps are dropped and counted, the tick still gets an answer ("no returns")
    bad = sweep_msg(sweep, 2)
    bad.ranges[10] = math.nan
    tick_inputs(harness, pubs, {f"{ns}/ir/sweep": bad}, 2)
    (empty,) = outputs_for(harness, f"{ns}/ir/scan", 2)
    assert np.all(np.isposinf(np.array(empty.ranges)))
    empty_scan = sweep_msg(sweep, 3)
    empty_scan.ranges = []
    tick_inputs(harness, pubs, {f"{ns}/ir/sweep": empty_scan}, 3)
    future = sweep_msg(sweep, 4000)  # 200 s ahead of the clock: dropped without an answer
    pubs[f"{ns}/ir/sweep"].publish(future)
    tick_inputs(harness, pubs, {f"{ns}/ir/sweep": sweep_msg(sweep, 4)}, 4)
    outputs_for(harness, f"{ns}/ir/scan", 4)
    assert not [m for m in harness.received[f"{ns}/ir/scan"] if convert.ns_from_stamp(m.header.stamp) == 4000 * TICK_NS]
    assert node_processes["ir_scanner"].poll() is None, "ir_scanner died"


def test_camera_detects_the_target_and_rejects_bad_images(harness, world_frame, node_processes):
    ns = NAMESPACE["camera"]
    world, frame = world_frame
    pubs = harness.connect(
        {f"{ns}/camera/image_raw": Image, f"{ns}/camera/camera_info": CameraInfo},
        {f"{ns}/camera/features": PointCloud2},
    )
    image = convert.image_rgb8(frame.images[0], stamp(1), "camera_optical_frame")
    info = convert.camera_info(world.camera, stamp(1), "camera_optical_frame")
    tick_inputs(harness, pubs, {f"{ns}/camera/camera_info": info, f"{ns}/camera/image_raw": image}, 1)
    (cloud,) = outputs_for(harness, f"{ns}/camera/features", 1)
    features = convert.features_from_cloud(cloud)
    assert len(features) == 1 and features["class_id"][0] == 0  # the red ball
    assert abs(features["u"][0]) < 2.0  # straight ahead
    assert features["x"][0] == pytest.approx(1.5, abs=0.15) and abs(features["y"][0]) < 0.05
    # wrong encoding, truncated data: dropped, counted, the tick answered with no features
    wrong = convert.image_rgb8(frame.images[0], stamp(2), "camera_optical_frame")
    wrong.encoding = "mono16"
    truncated = convert.image_rgb8(frame.images[0], stamp(3), "camera_optical_frame")
    truncated.data = bytes(truncated.data[:1000])
    for tick, bad in ((2, wrong), (3, truncated)):
        info.header.stamp = stamp(tick)
        tick_inputs(harness, pubs, {f"{ns}/camera/camera_info": info, f"{ns}/camera/image_raw": bad}, tick)
        (cloud,) = outputs_for(harness, f"{ns}/camera/features", tick)
        assert cloud.width == 0
    assert node_processes["camera"].poll() is None


def test_observation_finds_neighbours_and_the_target(harness, world_frame):
    ns = NAMESPACE["observation"]
    world, frame = world_frame
    pubs = harness.connect(
        {f"{ns}/ir/scan": LaserScan, f"{ns}/camera/features": PointCloud2},
        {f"{ns}/observation/neighbors": PoseArray, f"{ns}/observation/targets": PoseArray},
    )
    features = np.zeros(1, convert.FEATURE_DTYPE)
    features["class_id"], features["x"], features["y"], features["radius"] = 0, 1.5, 0.0, 8.0
    tick_inputs(
        harness,
        pubs,
        {
            f"{ns}/ir/scan": sweep_msg(frame.ir_ranges[0], 1),
            f"{ns}/camera/features": convert.features_cloud(features, stamp(1), "camera_optical_frame"),
        },
        1,
    )
    (neighbours,) = outputs_for(harness, f"{ns}/observation/neighbors", 1)
    (targets,) = outputs_for(harness, f"{ns}/observation/targets", 1)
    centres = convert.points_from_pose_array(neighbours)[:, :2]
    assert len(centres) == 2
    expected = np.array([[0.0, 1.0], [0.0, -1.0]])  # the neighbours beside robot 0, in its frame
    assert np.abs(np.sort(centres, axis=0) - np.sort(expected, axis=0)).max() < 0.03
    located = convert.points_from_pose_array(targets)
    assert len(located) == 1 and located[0, 0] == pytest.approx(1.5, abs=0.05) and located[0, 2] == 0


def test_target_tracker_follows_the_target_its_assignment_gives_it(harness):
    """The neighbour at (0.5, 0.87) is nearer the target at (1.2, 0.5) than this robot (0.79 against 1.30 m),
    so the nearest-pair assignment (docs/algorithms.md C.6, the default target_choice) gives this robot the
    other target, 3 m ahead, which the paper's 1/d^2 would not; beyond assigned_lead_beyond (1.2 m) it leads:
    s1 is r_v, d_u along the target, and no neighbour bound for the other target is its s2."""
    ns = NAMESPACE["target_tracker"]
    pubs = harness.connect(
        {f"{ns}/observation/neighbors": PoseArray, f"{ns}/observation/targets": PoseArray, f"{ns}/odom": Odometry},
        {f"{ns}/tracking/neighbors": PoseArray, f"{ns}/tracking/target": PointStamped},
    )
    neighbours = convert.points_pose_array(np.array([[0.5, 0.87], [-1.0, 0.0]]), stamp(1), "base_link")
    targets = convert.points_pose_array(
        np.array([[3.0, 0.0], [1.2, 0.5]]), stamp(1), "base_link", z=np.array([0.0, 2.0])
    )
    odom = convert.odometry(stamp(1), "odom", "base_link", [0, 0, 0], [0, 0, 0])
    tick_inputs(
        harness,
        pubs,
        {f"{ns}/observation/neighbors": neighbours, f"{ns}/observation/targets": targets, f"{ns}/odom": odom},
        1,
    )
    (target,) = outputs_for(harness, f"{ns}/tracking/target", 1)
    (chosen,) = outputs_for(harness, f"{ns}/tracking/neighbors", 1)
    assert (target.point.x, target.point.y, target.point.z) == pytest.approx((3.0, 0.0, 0.0))
    points = convert.points_from_pose_array(chosen)
    assert len(points) == 1 and points[0] == pytest.approx([1.0, 0.0, 1.0])  # z = 1: the virtual point


def test_local_interaction_holds_an_equilateral_triangle_and_steps_out_of_its_targets_path(harness):
    """Ticks 1-2: the lattice goal of B (no target estimate). Ticks 3-4: robot_4's inputs of fast_line seed 2
    at 39.3 s (test_tracking has the scene): a wall 0.3 m behind, the target 0.57 m ahead coming at the
    robot. With the estimator's target velocity (tick 3) the goal steps out of the target's path (+y);
    with no estimate (tick 4) it does not: the velocity reaches the node from tracking/target_estimate."""
    from swarm_tracking.core.observation.measurement import cell_angles

    ns = NAMESPACE["local_interaction"]
    pubs = harness.connect(
        {
            f"{ns}/tracking/neighbors": PoseArray,
            f"{ns}/tracking/target": PointStamped,
            f"{ns}/tracking/target_estimate": Odometry,
            f"{ns}/ir/scan": LaserScan,
        },
        {f"{ns}/interaction/goal": PointStamped},
    )
    s1, s2 = (
        np.array([math.cos(math.pi / 6), math.sin(math.pi / 6)]),
        np.array([math.cos(math.pi / 6), -math.sin(math.pi / 6)]),
    )
    for tick, (points, scale) in enumerate([((s1, s2), 1.0), ((s1 * 1.3, s2 * 1.3), 1.3)], start=1):
        tick_inputs(
            harness,
            pubs,
            {
                f"{ns}/tracking/neighbors": convert.points_pose_array(np.array(points), stamp(tick), "base_link"),
                f"{ns}/tracking/target": convert.point_stamped(None, stamp(tick), "base_link"),
                f"{ns}/tracking/target_estimate": convert.odometry(stamp(tick), "base_link", "", [0, 0, 0], [0, 0, 0]),
                f"{ns}/ir/scan": sweep_msg(np.zeros(180), tick),
            },
            tick,
        )
        (goal,) = outputs_for(harness, f"{ns}/interaction/goal", tick)
        if scale == 1.0:  # side 1 = d_u: a fixed point
            assert math.hypot(goal.point.x, goal.point.y) < 1e-6
        else:  # too far: move towards the neighbours
            assert goal.point.x > 0.1 and abs(goal.point.y) < 1e-6
    cos = np.cos(cell_angles(180))
    wall = np.where(cos < -1e-9, -0.3 / np.where(cos < -1e-9, cos, -1.0), 0.0)
    wall[wall > 2.5] = 0.0
    neighbours = np.array([[0.49, -0.57], [0.54, 0.61]])
    goals = {}
    for tick, child in ((3, f"{ns[1:]}/target"), (4, "")):
        estimate = convert.odometry(stamp(tick), "base_link", child, [0.57, 0.0, 0.0], [-0.26, -0.13, 0.0])
        tick_inputs(
            harness,
            pubs,
            {
                f"{ns}/tracking/neighbors": convert.points_pose_array(neighbours, stamp(tick), "base_link"),
                f"{ns}/tracking/target": convert.point_stamped([0.57, 0.0], stamp(tick), "base_link", tag=0.0),
                f"{ns}/tracking/target_estimate": estimate,
                f"{ns}/ir/scan": sweep_msg(wall, tick),
            },
            tick,
        )
        (goals[tick],) = outputs_for(harness, f"{ns}/interaction/goal", tick)
    assert goals[3].point.y - goals[4].point.y > 0.1


def test_nekf_estimator_publishes_odometry_and_a_target_estimate(harness):
    ns = NAMESPACE["nekf_estimator"]
    pubs = harness.connect(
        {
            f"{ns}/wheels/state": JointState,
            f"{ns}/observation/targets": PoseArray,
            f"{ns}/observation/neighbors": PoseArray,  # the target assignment's (target_choice)
        },
        {f"{ns}/odom": Odometry, f"{ns}/tracking/target_estimate": Odometry},
    )
    for tick in range(1, 6):
        tick_inputs(
            harness,
            pubs,
            {
                f"{ns}/wheels/state": convert.joint_state(stamp(tick), velocity=[0.0, 0.0, 0.0]),
                f"{ns}/observation/targets": convert.points_pose_array(
                    np.array([[2.0, 0.5]]), stamp(tick), "base_link", z=np.array([1.0])
                ),
                f"{ns}/observation/neighbors": convert.points_pose_array(
                    np.array([[-1.0, 0.2]]), stamp(tick), "base_link"
                ),
            },
            tick,
        )
        outputs_for(harness, f"{ns}/odom", tick)
    (estimate,) = outputs_for(harness, f"{ns}/tracking/target_estimate", 5)
    assert estimate.child_frame_id.endswith("target")
    assert (estimate.pose.pose.position.x, estimate.pose.pose.position.y) == pytest.approx((2.0, 0.5), abs=0.1)


def test_hybrid_servo_commands_a_velocity(harness, world_frame):
    ns = NAMESPACE["hybrid_servo"]
    world, _ = world_frame
    inputs = {
        f"{ns}/interaction/goal": PointStamped,
        f"{ns}/tracking/target": PointStamped,
        f"{ns}/tracking/target_estimate": Odometry,
        f"{ns}/camera/features": PointCloud2,
        f"{ns}/odom": Odometry,
        f"{ns}/camera/camera_info": CameraInfo,
    }
    pubs = harness.connect(inputs, {f"{ns}/cmd_vel": TwistStamped})
    features = np.zeros(1, convert.FEATURE_DTYPE)
    features["u"], features["class_id"], features["x"], features["y"], features["radius"] = 20.0, 0, 2.0, -0.5, 6.0
    harness.clock.publish(Clock(clock=stamp(1)))
    messages = {
        f"{ns}/interaction/goal": convert.point_stamped([0.4, 0.0], stamp(1), "base_link"),
        f"{ns}/tracking/target": convert.point_stamped([2.0, -0.5], stamp(1), "base_link", tag=0.0),
        f"{ns}/tracking/target_estimate": convert.odometry(
            stamp(1), "base_link", NAMESPACE["hybrid_servo"] + "/target", [2.0, -0.5, 0], [0, 0, 0]
        ),
        f"{ns}/camera/features": convert.features_cloud(features, stamp(1), "camera_optical_frame"),
        f"{ns}/odom": convert.odometry(stamp(1), "odom", "base_link", [0, 0, 0], [0, 0, 0]),
        f"{ns}/camera/camera_info": convert.camera_info(world.camera, stamp(1), "camera_optical_frame"),
    }
    before = len(harness.received[f"{ns}/cmd_vel"])
    tick_inputs(harness, pubs, messages, 1)
    assert harness.wait(lambda: len(harness.received[f"{ns}/cmd_vel"]) > before)
    stamped = harness.received[f"{ns}/cmd_vel"][-1]
    assert convert.ns_from_stamp(stamped.header.stamp) == convert.ns_from_stamp(stamp(1))  # stamped with its tick
    assert stamped.header.frame_id == f"{ns[1:]}/base_link"
    cmd = stamped.twist
    assert cmd.linear.x > 0.1  # towards the goal
    assert cmd.angular.z < 0  # the target is right of centre (u > 0): turn right


def test_base_driver_turns_cmd_vel_into_wheel_torques(harness):
    ns = NAMESPACE["base_driver"]
    pubs = harness.connect(
        {f"{ns}/wheels/state": JointState, f"{ns}/cmd_vel": TwistStamped}, {f"{ns}/wheels/command": JointState}
    )
    harness.clock.publish(Clock(clock=stamp(1)))
    pubs[f"{ns}/wheels/state"].publish(convert.joint_state(stamp(1), position=[0, 0, 0], velocity=[0.0, 0.0, 0.0]))
    time.sleep(0.3)  # lockstep pairs cmd_vel with the latest wheels/state
    forward = convert.twist_stamped((0.3, 0.0, 0.0), stamp(1), "robot/base_link")
    pubs[f"{ns}/cmd_vel"].publish(forward)
    (command,) = outputs_for(harness, f"{ns}/wheels/command", 1)
    effort = np.array(command.effort)
    assert effort.shape == (3,) and np.all(np.abs(effort) <= 0.5 + 1e-9)
    assert effort[0] < 0 < effort[2] and abs(effort[1]) < 1e-6  # wheels 0 and 2 drive +x, wheel 1 idles
    nan = convert.twist_stamped((math.nan, 0.0, 0.0), stamp(2), "robot/base_link")
    harness.clock.publish(Clock(clock=stamp(2)))
    pubs[f"{ns}/wheels/state"].publish(convert.joint_state(stamp(2), position=[0, 0, 0], velocity=[0.0, 0.0, 0.0]))
    time.sleep(0.3)
    pubs[f"{ns}/cmd_vel"].publish(nan)
    (stopped,) = outputs_for(harness, f"{ns}/wheels/command", 2)
    assert np.all(np.isfinite(np.array(stopped.effort)))
    # the chain's cmd_vel may overtake world_sim's wheels/state: it waits for its own tick's
    # state instead of answering the previous tick again (cmd_vel is stamped with its tick)
    harness.clock.publish(Clock(clock=stamp(3)))
    pubs[f"{ns}/cmd_vel"].publish(convert.twist_stamped((0.3, 0.0, 0.0), stamp(3), "robot/base_link"))
    time.sleep(0.3)
    pubs[f"{ns}/wheels/state"].publish(convert.joint_state(stamp(3), position=[0, 0, 0], velocity=[0.0, 0.0, 0.0]))
    (overtaken,) = outputs_for(harness, f"{ns}/wheels/command", 3)
    assert overtaken.effort[0] < 0 < overtaken.effort[2]
    assert len(outputs_for(harness, f"{ns}/wheels/command", 2)) == 1  # tick 2 was not answered twice


def test_a_node_that_never_had_a_clock_takes_its_inputs_and_answers_them(harness, world_frame, ros_env):
    """A robot added mid-run can miss its first /clock (rclpy's TimeSource reads it best effort):
    before any /clock reached it, a node cannot judge a stamp ahead of its clock, so it takes the
    tick and answers it with the tick's stamp. Once its clock runs, a stamp 200 s ahead is dropped."""
    ns = "/robot_40"
    harness.listen(DiagnosticArray, "/diagnostics")
    proc = start([executable("ir_scanner"), "--ros-args", "-r", f"__ns:={ns}"], env=ros_env)
    try:
        pubs = harness.connect({f"{ns}/ir/sweep": LaserScan}, {f"{ns}/ir/scan": LaserScan})
        # the node's own word that its readers matched ours (sweep and /clock): a sample written while
        # only our side had matched is lost (CI lost tick 100 so, with the harness's match alone)
        name = f"{ns}/ir_scanner: connection"
        said = lambda: any(  # noqa: E731
            st.name == name and st.message == "connected" for a in harness.received["/diagnostics"] for st in a.status
        )
        assert harness.wait(said, 30.0), f"{name} never said connected"
        sweep = world_frame[1].ir_ranges[0]
        pubs[f"{ns}/ir/sweep"].publish(sweep_msg(sweep, 100))  # 5 s; no /clock since it started
        outputs_for(harness, f"{ns}/ir/scan", 100)
        tick_inputs(harness, pubs, {f"{ns}/ir/sweep": sweep_msg(sweep, 101)}, 101)
        outputs_for(harness, f"{ns}/ir/scan", 101)
        for _ in range(3):  # tick 101's /clock again (best effort: one copy may be lost under load)
            harness.clock.publish(Clock(clock=stamp(101)))
            time.sleep(0.1)
        pubs[f"{ns}/ir/sweep"].publish(sweep_msg(sweep, 4101))  # 200 s ahead of the clock now
        tick_inputs(harness, pubs, {f"{ns}/ir/sweep": sweep_msg(sweep, 102)}, 102)
        outputs_for(harness, f"{ns}/ir/scan", 102)
    finally:
        _, err = stop(proc)
    stamps = [convert.ns_from_stamp(m.header.stamp) for m in harness.received[f"{ns}/ir/scan"]]
    assert 4101 * TICK_NS not in stamps and stamps == [100 * TICK_NS, 101 * TICK_NS, 102 * TICK_NS]
    assert err.count("taken before any /clock") == 1 and err.count("kind 'future'") == 1, err[-2000:]


def test_a_writer_reports_the_readers_it_has_matched_for_the_launcher_to_check(harness, ros_env):
    """launcher.connection: ir_scanner's connection report shows, for ir/scan, the readers its own
    side has matched; observation's names ir/scan among its inputs. No reader yet: ir_scanner waits."""
    import json

    ns = "/robot_41"
    harness.listen(DiagnosticArray, "/diagnostics")

    def report(node: str, outputs: dict | None = None) -> dict | None:
        """The node's latest connection report (with these outputs' readers, if given; its other
        outputs, /diagnostics and tf_static, are the recorder's to match)."""
        name = f"{ns}/{node}: connection"
        for arr in reversed(harness.received["/diagnostics"]):
            for st in arr.status:
                values = {kv.key: json.loads(kv.value) for kv in st.values}
                reported = values.get("outputs", {})
                if st.name == name and (outputs is None or all(reported.get(t) == r for t, r in outputs.items())):
                    return {"message": st.message, **values}
        return None

    scanner = start([executable("ir_scanner"), "--ros-args", "-r", f"__ns:={ns}"], env=ros_env)
    observation = None
    try:
        harness.connect({f"{ns}/ir/sweep": LaserScan}, {})
        alone = {f"{ns}/ir/scan": []}

        def waits_for_its_reader_alone() -> bool:  # its inputs matched (a report may predate that), no reader
            latest = report("ir_scanner", outputs=alone)
            return latest is not None and latest["message"] == f"waiting for {ns}/ir/scan"

        assert harness.wait(waits_for_its_reader_alone, 30.0), report("ir_scanner")
        observation = start([executable("observation"), "--ros-args", "-r", f"__ns:={ns}"], env=ros_env)
        matched = {f"{ns}/ir/scan": [f"{ns}/observation"]}
        assert harness.wait(lambda: report("ir_scanner", outputs=matched), 30.0), report("ir_scanner")
        assert harness.wait(lambda: report("ir_scanner", outputs=matched)["message"] == "connected", 30.0)
        assert harness.wait(lambda: report("observation") is not None, 30.0)
        assert f"{ns}/ir/scan" in report("observation")["inputs"]
    finally:
        for proc in (scanner, observation):
            if proc is not None:
                stop(proc)


def test_the_robot_host_offers_its_command_only_once_it_knows_the_worlds_reader(harness, ros_env):
    """nodes.robot.wait_until_connected: base_driver's wheels/command writer is created only once this
    process's graph shows the world's reader (in the node that writes wheels/state: here the harness),
    so that it matches that reader as it is created (else world_sim can match the writer, send a tick,
    and the answer is written before the writer's side matched: a lost command, a lockstep_timeout
    stall). A reader elsewhere (a recorder's) is not the world's."""
    ns = "/robot_42"
    command = f"{ns}/wheels/command"
    harness.listen(DiagnosticArray, "/diagnostics")
    proc = start([executable("robot"), "--namespace", ns, "--connect-timeout", "120"], env=ros_env)
    recorder = None
    try:
        types = {"ir/sweep": LaserScan, "camera/image_raw": Image, "camera/camera_info": CameraInfo}
        harness.connect({f"{ns}/{topic}": t for topic, t in {**types, "wheels/state": JointState}.items()}, {})
        recorder = Node("recorder")
        recorder.create_subscription(JointState, command, lambda _m: None, RELIABLE)
        harness.executor.add_node(recorder)

        def connected() -> set:
            return {
                st.name
                for a in harness.received["/diagnostics"]
                for st in a.status
                if st.name.startswith(f"{ns}/") and st.name.endswith(": connection") and st.message == "connected"
            }

        assert harness.wait(lambda: len(connected()) == len(NODES), 60.0), sorted(connected())
        time.sleep(1.0)  # the chain has been connected for a while: still no command publisher
        assert harness.node.count_publishers(command) == 0
        harness.listen(JointState, command)  # the world's reader: the node that writes wheels/state
        assert harness.wait(lambda: harness.node.count_publishers(command) == 1, 30.0), "no command publisher"
    finally:
        stop(proc)
        if recorder is not None:
            harness.executor.remove_node(recorder)
            recorder.destroy_node()


def test_dropped_inputs_are_logged_once_per_kind(harness, node_processes):
    # runs last in this module: stop the nodes and read what they logged
    logs = {}
    for name, proc in node_processes.items():
        _, err = stop(proc)
        logs[name] = err
        assert "Traceback" not in err, f"{name}:\n{err[-2000:]}"
    scanner = logs["ir_scanner"]
    assert (
        scanner.count("kind 'not_finite'") == 1
        and scanner.count("kind 'empty'") == 1
        and scanner.count("kind 'future'") == 1
    )
    assert logs["camera"].count("kind 'encoding'") == 1 and logs["camera"].count("kind 'size'") == 1
    assert logs["base_driver"].count("kind 'not_finite'") == 1

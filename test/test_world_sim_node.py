"""world_sim as a real process, talking real DDS to a robot stand-in in the test process."""

from __future__ import annotations

import json
import subprocess
import threading
import time

import numpy as np
import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseArray
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from rosproc import executable, start, stop
from sensor_msgs.msg import CameraInfo, Image, JointState, LaserScan
from visualization_msgs.msg import MarkerArray

from swarm_tracking.executables import EXECUTABLES
from swarm_tracking.ros import convert
from swarm_tracking.ros.qos import RELIABLE, sensor_qos


class RobotStandIn(Node):
    """Answers robot_0's sensor ticks with fixed wheel torques, like a base_driver would, and
    records what world_sim publishes."""

    def __init__(self, torques, answer=True, bad=None, mode="lockstep"):
        super().__init__("robot_stand_in")
        qos = sensor_qos(mode)
        self.torques, self.answer, self.bad = np.asarray(torques, float), answer, bad
        self.received: dict[str, list] = {
            k: [] for k in ("sweep", "image", "info", "wheels", "clock", "robots", "targets", "markers", "diag")
        }
        self.command_pub = self.create_publisher(JointState, "/robot_0/wheels/command", RELIABLE)
        subs = [
            (LaserScan, "/robot_0/ir/sweep", "sweep"),
            (Image, "/robot_0/camera/image_raw", "image"),
            (CameraInfo, "/robot_0/camera/camera_info", "info"),
            (JointState, "/robot_0/wheels/state", "wheels"),
            (Clock, "/clock", "clock"),
            (PoseArray, "/world/robots", "robots"),
            (PoseArray, "/world/targets", "targets"),
            (MarkerArray, "/world/markers", "markers"),
            (DiagnosticArray, "/diagnostics", "diag"),
        ]
        for kind, topic, key in subs:
            self.create_subscription(
                kind, topic, lambda msg, key=key: self._on(key, msg), qos if "robot_" in topic else RELIABLE
            )
        # world_sim waits for a subscription on robot_1's sensors too; robot_1 never commands
        for kind, topic in (
            (LaserScan, "/robot_1/ir/sweep"),
            (Image, "/robot_1/camera/image_raw"),
            (JointState, "/robot_1/wheels/state"),
        ):
            self.create_subscription(kind, topic, lambda msg: None, qos)

    def _on(self, key, msg):
        self.received[key].append(msg)
        if key == "sweep" and self.answer:
            tick = len(self.received["sweep"])
            torques = self.bad(tick, self.torques) if self.bad else self.torques
            self.command_pub.publish(convert.joint_state(msg.header.stamp, effort=torques))


@pytest.fixture
def ros_context():
    rclpy.init()
    yield
    rclpy.shutdown()


def run_world_with(stand_in: Node, params: list[str], tmp_path, ros_env) -> tuple[dict, str, str]:
    summary_path = tmp_path / "summary.json"
    args = [
        executable("world_sim"),
        "--ros-args",
        "-p",
        "robots.count:=2",
        "-p",
        "wait_for_robots:=1",
        "-p",
        "startup_timeout:=20.0",
        "-p",
        f"summary_path:={summary_path}",
        *params,
    ]
    executor = SingleThreadedExecutor()
    executor.add_node(stand_in)
    spinning = threading.Event()
    spinning.set()
    thread = threading.Thread(
        target=lambda: [executor.spin_once(timeout_sec=0.05) for _ in iter(spinning.is_set, False)], daemon=True
    )
    thread.start()
    proc = start(args, env=ros_env)
    try:
        out, err = proc.communicate(timeout=120)
    except subprocess.TimeoutExpired:
        out, err = stop(proc)
        pytest.fail(f"world_sim did not finish:\n{err[-3000:]}")
    time.sleep(0.3)  # let the last messages arrive
    spinning.clear()
    thread.join(timeout=5)
    executor.remove_node(stand_in)
    stand_in.destroy_node()  # its subscriptions would make the next world_sim think a robot is ready
    assert proc.returncode == 0, err[-3000:]
    return json.loads(summary_path.read_text()), out, err


FORWARD = np.array([-0.2, 0.0, 0.2])  # wheels 0 and 2 push the robot along +x


def test_lockstep_run_publishes_sensors_and_obeys_commands(ros_context, tmp_path, ros_env):
    stand_in = RobotStandIn(FORWARD)
    summary, out, _ = run_world_with(stand_in, ["-p", "duration:=1.0"], tmp_path, ros_env)
    got = stand_in.received
    ticks = 20
    assert summary["ticks"] == ticks
    # one sensor message per tick, stamped with the tick time; /clock from 0 to the end
    assert (
        len(got["sweep"]) == ticks
        and len(got["image"]) == ticks
        and len(got["info"]) == ticks
        and len(got["wheels"]) == ticks
    )
    stamps = [convert.ns_from_stamp(m.header.stamp) for m in got["sweep"]]
    assert stamps == [k * 50_000_000 for k in range(ticks)]
    assert convert.ns_from_stamp(got["clock"][-1].clock) == ticks * 50_000_000
    sweep = got["sweep"][0]
    assert len(sweep.ranges) == 180 and sweep.header.frame_id == "robot_0/ir_link"
    assert sweep.angle_min == pytest.approx(-np.pi) and sweep.angle_increment == pytest.approx(2 * np.pi / 180)
    ranges = np.array(sweep.ranges)
    assert np.all(np.isposinf(ranges) | ((ranges >= sweep.range_min) & (ranges <= sweep.range_max)))  # REP-117
    assert np.isposinf(ranges).any() and not (ranges == 0).any()
    image = got["image"][0]
    assert (image.width, image.height, image.encoding, len(image.data)) == (160, 120, "rgb8", 160 * 120 * 3)
    info = got["info"][0]
    assert info.width == 160 and info.k[0] > 0 and info.k[2] == pytest.approx(80.0, abs=1)
    assert list(got["wheels"][0].name) == convert.WHEEL_NAMES
    assert len(got["robots"][-1].poses) == 2 and got["robots"][-1].header.frame_id == "world"
    assert len(got["targets"][-1].poses) == 2
    assert got["markers"] and any(m.ns == "targets" for m in got["markers"][0].markers)
    assert got["diag"] and got["diag"][0].status[0].name == "world_sim"
    # robot_0 followed its commands, robot_1 had none and stayed still; nobody was late
    r0, r1 = summary["robots"]
    assert r0["commands"] == ticks and r0["late_ticks"] == 0 and r0["distance_travelled"] > 0.01
    assert r1["distance_travelled"] == 0.0 and r1["commands"] == 0
    first, last = convert.xy_yaw_from_pose_array(got["robots"][0]), convert.xy_yaw_from_pose_array(got["robots"][-1])
    np.testing.assert_allclose(first[1], last[1])
    assert "robot_0" in out and "ticks" in out  # the printed summary


def test_lockstep_runs_are_identical(ros_context, tmp_path, ros_env):
    a, _, _ = run_world_with(RobotStandIn(FORWARD), ["-p", "duration:=0.5", "-p", "seed:=4"], tmp_path, ros_env)
    b, _, _ = run_world_with(RobotStandIn(FORWARD), ["-p", "duration:=0.5", "-p", "seed:=4"], tmp_path, ros_env)
    assert a["robots"][0]["late_ticks"] == b["robots"][0]["late_ticks"] == 0
    assert [r["final_pose"] for r in a["robots"]] == [r["final_pose"] for r in b["robots"]]


def test_bad_commands_are_dropped_and_counted(ros_context, tmp_path, ros_env):
    def bad(tick, torques):
        return {3: [np.nan, 0.0, 0.0], 5: [0.1, 0.2]}.get(tick, torques)

    summary, _, err = run_world_with(
        RobotStandIn(FORWARD, bad=bad), ["-p", "duration:=0.5", "-p", "lockstep_timeout:=0.2"], tmp_path, ros_env
    )
    dropped = summary["robots"][0]["dropped_commands"]
    assert dropped == {"not_finite": 1, "wrong_length": 1}
    assert summary["robots"][0]["late_ticks"] == 2  # the two ticks without a valid command
    assert summary["ticks"] == 10
    assert err.count("dropping wheel command") == 2  # logged once per kind


def test_silent_robot_is_counted_late_and_the_world_goes_on(ros_context, tmp_path, ros_env):
    summary, _, _ = run_world_with(
        RobotStandIn(FORWARD, answer=False), ["-p", "duration:=0.3", "-p", "lockstep_timeout:=0.05"], tmp_path, ros_env
    )
    # issue 11: a robot that never answers costs one lockstep_timeout, then counts as dead
    assert summary["ticks"] == 6 and summary["robots"][0]["late_ticks"] == 1
    assert summary["dead_robots"] == {"robot_0": 0.0}


def test_realtime_mode_paces_to_wall_time(ros_context, tmp_path, ros_env):
    summary, _, _ = run_world_with(
        RobotStandIn(FORWARD, mode="realtime"),
        ["-p", "duration:=1.0", "-p", "mode:=realtime", "-p", "real_time_factor:=2.0"],
        tmp_path,
        ros_env,
    )
    assert summary["ticks"] == 20
    assert summary["wall_time"] == pytest.approx(0.5, abs=0.25)
    assert summary["robots"][0]["distance_travelled"] > 0.0


def test_the_held_start_reports_the_readers_each_writer_has_matched(ros_context, tmp_path, ros_env):
    """ros.links from world_sim: before tick 0, with a start gate set, world_sim reports per output the
    reader nodes its writer has matched, and the robots' commands as its inputs. A reader that
    appears only then (a recorder after the robots) shows up in the report, and once it has, it
    gets /world/robots from tick 0: what swarm_launch waits for before it opens the gate
    (a ready recorder lost /world/robots' first 10 ticks without it, test_faults_launch 2026-12-24)."""
    from std_msgs.msg import Empty

    from swarm_tracking.launcher.connection import NodeLinks
    from swarm_tracking.ros.qos import LATCHED

    stand_in = RobotStandIn(FORWARD)
    reports: list[NodeLinks] = []

    def on_diagnostics(msg):
        reports.extend(NodeLinks.from_values(st.values) for st in msg.status if st.name == "/world_sim: connection")

    stand_in.create_subscription(DiagnosticArray, "/diagnostics", on_diagnostics, RELIABLE)
    gate = stand_in.create_publisher(Empty, "/test/start", LATCHED)
    executor = SingleThreadedExecutor()
    executor.add_node(stand_in)
    summary_path = tmp_path / "summary.json"
    args = [executable("world_sim"), "--ros-args", "-p", "robots.count:=2", "-p", "wait_for_robots:=1"]
    args += ["-p", "startup_timeout:=20.0", "-p", "start_gate:=/test/start", "-p", "duration:=0.5"]
    proc = start([*args, "-p", f"summary_path:={summary_path}"], env=ros_env)
    late = None
    try:
        deadline = time.monotonic() + 60

        def shows(reader: str, topic: str) -> bool:
            return bool(reports) and reader in reports[-1].outputs.get(topic, ())

        while not shows("/robot_stand_in", "/robot_0/ir/sweep") and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        assert shows("/robot_stand_in", "/robot_0/ir/sweep"), reports[-1:] or "no connection report"
        assert set(reports[-1].inputs) == {"/robot_0/wheels/command", "/robot_1/wheels/command"}
        assert not shows("/late_reader", "/world/robots")
        late = Node("late_reader")
        ground_truth: list = []
        late.create_subscription(PoseArray, "/world/robots", ground_truth.append, RELIABLE)
        executor.add_node(late)
        while not shows("/late_reader", "/world/robots") and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        assert shows("/late_reader", "/world/robots"), reports[-1]
        gate.publish(Empty())
        while proc.poll() is None and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        end = time.monotonic() + 1.0
        while time.monotonic() < end:  # the last messages
            executor.spin_once(timeout_sec=0.05)
    finally:
        out, err = stop(proc)
        for node in (stand_in, late):
            if node is not None:
                executor.remove_node(node)
                node.destroy_node()
    assert proc.returncode == 0, err[-3000:]
    ticks = json.loads(summary_path.read_text())["ticks"]
    stamps = [convert.ns_from_stamp(m.header.stamp) for m in ground_truth]
    assert stamps == [k * 50_000_000 for k in range(ticks + 1)]  # tick 0 to the final state


@pytest.mark.parametrize(
    "params, words",
    [
        (["-p", "robot.radius:=-1.0"], "robot.radius: must be > 0"),
        (["-p", "scenario:=/nonexistent/scenario.yaml"], "no such file or scenario"),
        (["-p", "mode:=warp"], "mode: must be 'lockstep' or 'realtime'"),
    ],
)
def test_scenario_errors_stop_before_anything_starts(params, words, ros_env):
    proc = subprocess.run(
        [executable("world_sim"), "--ros-args", *params], env=ros_env, capture_output=True, text=True, timeout=60
    )
    assert proc.returncode == 2
    assert words in proc.stderr
    assert "Traceback" not in proc.stderr


@pytest.mark.parametrize("name", ["swarm_launch", "swarm_record", "swarm_replay", "swarm_report", "robot"])
def test_command_line_tools_explain_their_options(name):
    proc = subprocess.run([executable(name), "--help"], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0 and "usage:" in proc.stdout and "--" in proc.stdout, proc.stderr[-2000:]


def test_every_executable_points_at_a_main():
    import importlib

    for name, target in EXECUTABLES.items():
        module, function = target.split(":")
        assert callable(getattr(importlib.import_module(module), function)), name

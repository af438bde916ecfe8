"""ROS conventions (issue 12): parameters reach namespaced nodes, read_only vs dynamic
parameters, stamped cmd_vel, health on /diagnostics, TF, LaserScan +inf, --help, no import side
effects, world_sim alone waits for its robots. Real processes, read back over real services
and topics (ros2cli is not installed: rclpy's own parameter services are called instead)."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from rosproc import executable, start, stop

from swarm_tracking.executables import EXECUTABLES
from swarm_tracking.launcher.plan import ROBOT_NODES

NODE_EXECUTABLES = [*ROBOT_NODES, "world_sim", "robot"]


# ---------------------------------------------------------------------------------------------
# helpers: a client node that reads and sets parameters of a running node


class ParamClient:
    def __init__(self):
        import rclpy

        self.rclpy = rclpy
        rclpy.init()
        self.node = rclpy.create_node("conventions_param_client")

    def close(self):
        self.node.destroy_node()
        self.rclpy.shutdown()

    def _call(self, srv_type, service: str, request, timeout: float):
        client = self.node.create_client(srv_type, service)
        try:
            deadline = time.monotonic() + timeout
            while not client.wait_for_service(timeout_sec=0.5):
                if time.monotonic() > deadline:
                    raise AssertionError(f"{service} never appeared")
            future = client.call_async(request)
            self.rclpy.spin_until_future_complete(self.node, future, timeout_sec=max(1.0, deadline - time.monotonic()))
            assert future.done(), f"{service}: no answer"
            return future.result()
        finally:
            self.node.destroy_client(client)

    def get(self, node: str, names: list[str], timeout: float = 90.0) -> list:
        from rcl_interfaces.srv import GetParameters
        from rclpy.parameter import parameter_value_to_python

        response = self._call(GetParameters, f"{node}/get_parameters", GetParameters.Request(names=names), timeout)
        return [parameter_value_to_python(v) for v in response.values]

    def set(self, node: str, name: str, value, timeout: float = 30.0):
        from rcl_interfaces.srv import SetParameters
        from rclpy.parameter import Parameter

        request = SetParameters.Request(parameters=[Parameter(name, value=value).to_parameter_msg()])
        (result,) = self._call(SetParameters, f"{node}/set_parameters", request, timeout).results
        return result


@pytest.fixture
def params_client():
    client = ParamClient()
    yield client
    client.close()


# ---------------------------------------------------------------------------------------------
# 1. parameters


def test_params_file_reaches_a_namespaced_node_and_read_only_is_enforced(tmp_path, ros_env, params_client):
    params = tmp_path / "params.yaml"
    params.write_text("/**/target_tracker:\n  ros__parameters:\n    sensing_range: 1.3\n    moving_speed: 0.07\n")
    proc = start([executable("target_tracker"), "--ros-args", "-r", "__ns:=/robot_0", "--params-file", str(params)])
    try:
        node = "/robot_0/target_tracker"
        assert params_client.get(node, ["sensing_range", "moving_speed", "d_u"]) == [1.3, 0.07, 1.0]
        # dynamic: accepted through the set-parameters callback; read_only: refused by rclpy;
        # out of range: refused by the descriptor
        assert params_client.set(node, "sensing_range", 1.7).successful
        assert params_client.get(node, ["sensing_range"]) == [1.7]
        refused = params_client.set(node, "mode", "realtime")
        assert not refused.successful and "read-only" in refused.reason
        assert not params_client.set(node, "sensing_range", 500.0).successful
        assert params_client.get(node, ["sensing_range", "mode"]) == [1.7, "lockstep"]
    finally:
        _, err = stop(proc)
    assert "Traceback" not in err, err[-2000:]


def test_config_robot_yaml_sections_match_any_namespace():
    import yaml

    from swarm_tracking.core.config_files import config_dir, node_parameter_defaults

    data = yaml.safe_load((config_dir() / "robot.yaml").read_text())
    assert set(data) == {"/**"} | {f"/**/{n}" for n in ROBOT_NODES}
    assert node_parameter_defaults("target_tracker")["sensing_range"][0] == 2.5


def test_a_choice_parameter_refuses_an_unknown_value_at_run_time(tmp_path, ros_env, params_client):
    proc = start([executable("local_interaction"), "--ros-args", "-r", "__ns:=/robot_5"])
    try:
        node = "/robot_5/local_interaction"
        assert params_client.get(node, ["attraction_robots"]) == ["front"]
        bad = params_client.set(node, "attraction_robots", "some")
        assert not bad.successful and "front" in bad.reason
        assert params_client.set(node, "attraction_robots", "all").successful
        assert params_client.get(node, ["attraction_robots"]) == ["all"]
    finally:
        stop(proc)


@pytest.mark.e2e
def test_swarm_launch_set_reaches_the_robot_nodes_with_stamped_commands_and_diagnostics(
    tmp_path, ros_env, params_client
):
    """`swarm_launch --set ir.d_max=1.9` -> /robot_0/target_tracker sensing_range 1.9 (and the
    robot model reaches base_driver, and the scenario's robot_parameters their nodes); the live
    graph has /robot_0/cmd_vel as TwistStamped and the robot's health on /diagnostics with
    hardware_id robot_0, stamped with simulated time."""
    from diagnostic_msgs.msg import DiagnosticArray

    run_dir = tmp_path / "run"
    proc = start(
        [
            executable("swarm_launch"),
            "--quiet",
            "--robots",
            "1",
            "--duration",
            "120",
            "--set",
            "ir.d_max=1.9",
            "--set",
            "robot.mass=12.5",
            "--set",
            "robot_parameters.hybrid_servo.position_gain=2",
            "--set",
            "robot_parameters.local_interaction.front_goal=target",
            "--log-dir",
            str(run_dir),
        ],
        env=ros_env,
    )
    node = params_client.node
    reports = []
    node.create_subscription(DiagnosticArray, "/diagnostics", reports.append, 100)
    try:
        assert params_client.get("/robot_0/target_tracker", ["sensing_range"], timeout=120) == [1.9]
        assert params_client.get("/robot_0/base_driver", ["mass"]) == [12.5]
        # a scenario's robot_parameters: any robot node parameter of config/robot.yaml (YAML's 2 for a float)
        assert params_client.get("/robot_0/hybrid_servo", ["position_gain"]) == [2.0]
        assert params_client.get("/robot_0/local_interaction", ["front_goal"]) == ["target"]
        deadline = time.monotonic() + 90
        robot_ticks = []
        while time.monotonic() < deadline and not robot_ticks:
            params_client.rclpy.spin_once(node, timeout_sec=0.2)
            robot_ticks = [
                (a.header.stamp, s)
                for a in reports
                for s in a.status
                if s.hardware_id == "robot_0" and any(v.key == "ticks" for v in s.values)
            ]
        assert robot_ticks, "no tick report of robot_0 on /diagnostics"
        stamp, status = robot_ticks[0]
        assert stamp.sec * 10**9 + stamp.nanosec > 0 and status.name.startswith("/robot_0/")
        types = dict(node.get_topic_names_and_types())
        assert types["/robot_0/cmd_vel"] == ["geometry_msgs/msg/TwistStamped"]
        assert "/robot_0/diagnostics" not in types
    finally:
        stop(proc, timeout=30)


# ---------------------------------------------------------------------------------------------
# 2. TF


def test_transforms_follow_rep_105_and_103():
    from swarm_tracking.ros import convert

    stamp = convert.stamp_from_ns(5)
    odom = convert.planar_transform(stamp, "robot_0/odom", "robot_0/base_link", [1.0, 2.0, math.pi / 2])
    assert (odom.header.frame_id, odom.child_frame_id) == ("robot_0/odom", "robot_0/base_link")
    t, q = odom.transform.translation, odom.transform.rotation
    assert (t.x, t.y, t.z) == (1.0, 2.0, 0.0) and convert.yaw_from_quaternion(q) == pytest.approx(math.pi / 2)
    # the optical frame: its z axis is base_link's x (forward), its x is -y (right), its y is -z (down)
    x, y, z, w = convert.OPTICAL_ROTATION
    rot = np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )
    assert np.allclose(rot @ [0, 0, 1], [1, 0, 0]) and np.allclose(rot @ [1, 0, 0], [0, -1, 0])
    assert np.allclose(rot @ [0, 1, 0], [0, 0, -1])


def test_robot_broadcasts_odom_to_base_link_on_its_own_tf(tmp_path, ros_env):
    """/robot_0/tf carries robot_0/odom -> robot_0/base_link from nekf_estimator, and
    /robot_0/tf_static the IR and camera mounts (transient local: a late subscriber gets them)."""
    from swarm_tracking.ros.tf import TF_AVAILABLE

    assert TF_AVAILABLE, "tf2_msgs is missing: scripts/setup builds it from third_party/tf2_msgs"
    import rclpy
    from sensor_msgs.msg import JointState
    from tf2_msgs.msg import TFMessage

    from swarm_tracking.ros import convert
    from swarm_tracking.ros.qos import RELIABLE
    from swarm_tracking.ros.tf import TF_QOS, TF_STATIC_LISTENER_QOS

    procs = [
        start(
            [executable(n), "--ros-args", "-r", "__ns:=/robot_0", "-p", "filter:=ekf", "-p", "mode:=realtime"],
            env=ros_env,
        )
        if n == "nekf_estimator"
        else start([executable(n), "--ros-args", "-r", "__ns:=/robot_0"], env=ros_env)
        for n in ("nekf_estimator", "ir_scanner", "camera")
    ]
    rclpy.init()
    node = rclpy.create_node("tf_listener")
    try:
        got, static = [], []
        node.create_subscription(TFMessage, "/robot_0/tf", got.append, TF_QOS)
        wheels = node.create_publisher(JointState, "/robot_0/wheels/state", RELIABLE)
        deadline = time.monotonic() + 60
        tick = 0
        while time.monotonic() < deadline and not got:
            tick += 1
            wheels.publish(convert.joint_state(convert.stamp_from_ns(0), velocity=[0.0, 0.0, 0.0]))
            rclpy.spin_once(node, timeout_sec=0.2)
        time.sleep(1.0)
        node.create_subscription(TFMessage, "/robot_0/tf_static", static.append, TF_STATIC_LISTENER_QOS)
        wanted = {("robot_0/base_link", "robot_0/ir_link"), ("robot_0/base_link", "robot_0/camera_optical_frame")}

        def mounts() -> set:
            return {(t.header.frame_id, t.child_frame_id) for m in static for t in m.transforms}

        # One latched message per publisher, both delivered at once to this late joiner: a depth-1
        # reader kept only one of them (the CI failures of this test), so the listener QoS has depth 100.
        deadline = time.monotonic() + 90
        while time.monotonic() < deadline and not wanted <= mounts():
            rclpy.spin_once(node, timeout_sec=0.2)
        names = ("nekf_estimator", "ir_scanner", "camera")
        exited = {n: p.poll() for n, p in zip(names, procs) if p.poll() is not None}
    finally:
        node.destroy_node()
        rclpy.shutdown()
        outputs = [stop(p) for p in procs]
    pairs = {(t.header.frame_id, t.child_frame_id) for m in got for t in m.transforms}
    # a miss says what the children did (one 60 s miss in a loaded full run, 2026-12-24, not reproduced alone)
    estimator_err = outputs[0][1][-1500:]
    assert ("robot_0/odom", "robot_0/base_link") in pairs, (
        f"no odom -> base_link after {tick} wheel messages; exited early: {exited}; "
        f"nekf_estimator stderr: {estimator_err}"
    )
    assert wanted <= mounts(), f"latched mounts {mounts()}; exited early: {exited}"


# ---------------------------------------------------------------------------------------------
# 5. LaserScan


def test_laser_scan_no_return_is_inf_and_old_zeros_still_read():
    from sensor_msgs.msg import LaserScan

    from swarm_tracking.ros import convert, parse
    from swarm_tracking.ros.robot_node import DropInput

    ranges = np.full(180, 1.25)
    ranges[[3, 40]] = 0.0
    msg = convert.laser_scan(ranges, convert.stamp_from_ns(0), "robot_0/ir_link", 0.05, 2.5, 0.05)
    wire = np.array(msg.ranges)
    assert np.all(np.isposinf(wire[[3, 40]])) and np.all(wire[np.isfinite(wire)] == np.float32(1.25))
    _, back = parse.sweep_ranges(msg)
    assert np.array_equal(back, np.asarray(ranges, np.float32).astype(np.float64))  # inf read back as 0
    old = LaserScan(header=msg.header, angle_min=msg.angle_min, angle_increment=msg.angle_increment)
    old.range_min, old.range_max = msg.range_min, msg.range_max
    old.ranges = [float(v) for v in np.asarray(ranges, np.float32)]  # a bag from before: 0 = no return
    assert np.array_equal(parse.sweep_ranges(old)[1], back)
    msg.ranges[7] = math.nan
    with pytest.raises(DropInput):
        parse.sweep_ranges(msg)


# ---------------------------------------------------------------------------------------------
# 7. executables


@pytest.mark.parametrize("name", NODE_EXECUTABLES)
def test_every_node_executable_answers_help_without_starting(name, ros_env):
    assert name in EXECUTABLES
    env = dict(ros_env, ROS_DOMAIN_ID="300")  # an invalid domain: starting rclpy would fail
    for flag in ("--help", "-h"):
        result = subprocess.run([executable(name), flag], env=env, capture_output=True, text=True, timeout=60)
        assert result.returncode == 0, result.stderr[-2000:]
        out = result.stdout
        assert out.startswith("usage: " + name) and "--ros-args" in out and "--params-file" in out
    if name in ROBOT_NODES:
        from swarm_tracking.core.config_files import node_parameter_defaults

        for parameter in node_parameter_defaults(name):
            assert f"\n  {parameter} " in out, parameter
        assert "read_only" in out
    elif name == "world_sim":
        assert "robots.count" in out and "startup_timeout" in out and "start_gate" in out


def test_importing_the_core_leaves_the_environment_alone():
    """(OpenCV's own import edits LD_LIBRARY_PATH: not ours; the ROS / DDS variables are.)"""
    code = (
        "import os; os.environ.pop('ROS_AUTOMATIC_DISCOVERY_RANGE', None); "
        "ros = lambda: {k: v for k, v in os.environ.items() if k.startswith(('ROS_', 'RMW_', 'FASTDDS', 'SWARM'))}; "
        "before = ros(); "
        "import swarm_tracking, swarm_tracking.core.world, swarm_tracking.core.scenario, swarm_tracking.core.servo; "
        "print(ros() == before and 'ROS_AUTOMATIC_DISCOVERY_RANGE' not in os.environ)"
    )
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert result.stdout.strip() == "True", result.stderr


def test_default_scenario_duration_is_the_launchers_default_run():
    from swarm_tracking.core.scenario import load_scenario
    from swarm_tracking.launcher.cli import build_parser, scenario_overrides

    assert "duration" not in scenario_overrides(build_parser().parse_args([]))
    assert load_scenario("default").duration == 60.0


def test_world_sim_started_alone_waits_for_its_robot(tmp_path, ros_env):
    """The `ros2 run` workflow: world_sim in one terminal, the robot later in another; world_sim
    waits (wait_for_robots 0 = all robots.count) and then runs every tick with the robot."""
    summary_path = tmp_path / "summary.json"
    world = start(
        [
            executable("world_sim"),
            "--ros-args",
            "-p",
            "robots.count:=1",
            "-p",
            "duration:=1.0",
            "-p",
            "startup_timeout:=120.0",
            "-p",
            "lockstep_timeout:=60.0",
            "-p",
            f"summary_path:={summary_path}",
        ],
        env=ros_env,
    )
    robot = None
    try:
        time.sleep(4.0)
        assert world.poll() is None, "world_sim ran without its robot"
        assert not summary_path.exists()
        robot = start([executable("robot"), "--namespace", "/robot_0", "--ros-args", "-p", "filter:=ekf"], env=ros_env)
        out, err = world.communicate(timeout=240)
    finally:
        if world.poll() is None:
            stop(world)
        if robot is not None:
            stop(robot)
    assert world.returncode == 0, err[-3000:]
    summary = json.loads(Path(summary_path).read_text())
    (r,) = summary["robots"]
    assert summary["ticks"] == 20 and r["commands"] == 20 and r["late_ticks"] == 0
    assert "1 robots connected; starting" in err


def test_robot_yaml_documents_every_parameter_the_launcher_sets():
    from swarm_tracking.core.config_files import node_parameter_defaults
    from swarm_tracking.core.scenario import load_scenario
    from swarm_tracking.launcher.plan import robot_parameters

    for section, body in robot_parameters(load_scenario("default")).items():
        names = body["ros__parameters"]
        node = section.rsplit("/", 1)[-1]
        known = node_parameter_defaults(node) if node != "**" else node_parameter_defaults("target_tracker")
        assert set(names) <= set(known), (section, set(names) - set(known))


def test_launcher_fallback_command_line_runs_the_executable(tmp_path):
    """Without an installed script next to swarm_launch or on PATH, a child is started as
    `python -c ...`; its own argv must still be what the executable expects."""
    from swarm_tracking.launcher.plan import executable_argv

    argv = executable_argv("robot", search_dirs=[tmp_path])
    if argv[0] != sys.executable:
        pytest.skip(f"robot is on PATH here ({argv[0]}): the fallback is not used")
    result = subprocess.run([*argv, "--help"], capture_output=True, text=True, timeout=60)
    assert result.returncode == 0 and result.stdout.startswith("usage: robot"), result.stderr[-2000:]


if __name__ == "__main__":
    sys.exit(pytest.main([os.path.abspath(__file__), "-q"]))


def test_robot_yaml_lists_each_choice_parameter_as_its_node_accepts_it():
    """core.scenario.robot_parameters reads a parameter's choices from its config/robot.yaml description
    ("a | b: ..."), and validates a scenario's robot_parameters with them; each robot node declares its
    own (RobotNode.CHOICES). The two must agree, so a scenario the validator passes is one the node takes."""
    import importlib

    from swarm_tracking.core.scenario.robot_parameters import robot_parameter_specs
    from swarm_tracking.executables import EXECUTABLES
    from swarm_tracking.ros.robot_node import RobotNode

    specs = robot_parameter_specs()
    checked = 0
    for node, params in specs.items():
        module = importlib.import_module(EXECUTABLES[node].split(":")[0])
        classes = [
            c for c in vars(module).values() if isinstance(c, type) and issubclass(c, RobotNode) and c is not RobotNode
        ]
        assert len(classes) == 1, (node, classes)
        for name, (_, _, choices) in params.items():
            declared = classes[0].CHOICES.get(name)
            assert (None if declared is None else tuple(declared)) == choices, (node, name, choices, declared)
            checked += choices is not None
    assert checked >= 7  # strategy, ahead_rule, mutual_s1, attraction_robots, front_goal, filter, occluded_measurement

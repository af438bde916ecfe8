"""swarm_launch: the plan it makes (no processes), and real runs through it: process layouts give
the same lockstep trajectories, a dead child stops the run, Ctrl-C leaves nothing behind, and
the live graph keeps every robot inside its own namespace (docs/architecture.md §2)."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import time
from pathlib import Path

import pytest
from mcap.reader import make_reader
from rosbags.highlevel import AnyReader
from rosproc import executable, start, stop

from swarm_tracking.core.scenario import load_scenario
from swarm_tracking.launcher.connection import NodeLinks, unmatched_link
from swarm_tracking.launcher.plan import ROBOT_NODES, Isolation, plan_children, process_count, robot_parameters
from swarm_tracking.launcher.progress import milestones_passed, progress_line

# ---------------------------------------------------------------------------------------------
# The plan, without processes


def test_isolation_parses_the_three_layouts_and_rejects_others():
    assert Isolation.parse("node").kind == "node"
    assert Isolation.parse("robot").kind == "robot"
    assert Isolation.parse("group:4") == Isolation("group", 4)
    for bad in ("group:0", "group:", "groups:2", "process"):
        with pytest.raises(ValueError, match="--isolation"):
            Isolation.parse(bad)


@pytest.mark.parametrize("layout, robot_processes", [("node", 40), ("robot", 5), ("group:2", 3), ("group:8", 1)])
def test_plan_starts_every_robot_once_in_the_layout(tmp_path, layout, robot_processes):
    scenario = load_scenario("default", {"robots.count": 5})
    isolation = Isolation.parse(layout)
    children = plan_children(
        scenario,
        isolation,
        tmp_path / "s.yaml",
        tmp_path / "p.yaml",
        tmp_path / "summary.json",
        record_dir=tmp_path / "bag",
        search_dirs=[],
    )
    robots = [c for c in children if c.role == "robot"]
    assert len(robots) == robot_processes == process_count(5, isolation)
    hosted = sorted(ns for c in robots for ns in c.namespaces)
    expected = sorted(f"/robot_{i}" for i in range(5))
    assert hosted == (sorted(expected * len(ROBOT_NODES)) if layout == "node" else expected)
    assert children[0].role == "recorder" and children[-1].role == "world"  # world last: it waits for the others
    world = " ".join(children[-1].argv)
    assert "wait_for_robots:=5" in world and "start_gate:=" in world and f"scenario:={tmp_path / 's.yaml'}" in world


def test_robot_parameters_come_from_the_scenario():
    scenario = load_scenario("default", {"swarm.d_u": 1.4, "robot.radius": 0.2, "mode": "realtime", "ir.d_max": 3.0})
    params = robot_parameters(scenario)
    common = params["/**"]["ros__parameters"]
    assert common["d_u"] == 1.4 and common["robot_radius"] == 0.2 and common["mode"] == "realtime"
    assert params["/**/target_tracker"]["ros__parameters"]["sensing_range"] == 3.0
    assert params["/**/base_driver"]["ros__parameters"]["mass"] == scenario.robot.mass
    # rcl matches the keys against /robot_i/<node>: a bare node name would never reach a robot
    assert all(key.startswith("/**") for key in params), list(params)
    assert params["/**/hybrid_servo"]["ros__parameters"]["translation_feedforward"] is True
    assert "wheel_radius" not in json.dumps(params)  # the world's true radius stays unknown to the robot


def test_progress_line_shows_time_fraction_and_real_time_factor():
    line = progress_line(15.0, 60.0, 10.0)
    assert "15.0 / 60.0 s" in line and "25 %" in line and "RTF  1.50" in line and "ETA   30 s" in line
    assert milestones_passed(5.9, 6.0, 60.0) and not milestones_passed(6.0, 6.5, 60.0)


# ---------------------------------------------------------------------------------------------
# Real runs


def launch(args: list[str], env: dict, timeout: float = 240.0) -> subprocess.CompletedProcess:
    return subprocess.run(
        [executable("swarm_launch"), "--quiet", *args], env=env, capture_output=True, text=True, timeout=timeout
    )


def test_the_start_waits_for_every_writer_to_show_the_readers_that_say_they_matched_it():
    """launcher.connection: a reader's node says "connected" from its own match alone; the
    writer's report must show that reader too, else tick 0 can be written past it."""
    ns = "/robot_0"
    scan, targets, command = f"{ns}/ir/scan", f"{ns}/observation/targets", f"{ns}/wheels/command"
    reports = {
        f"{ns}/ir_scanner": NodeLinks((f"{ns}/ir/sweep", "/clock"), {scan: (f"{ns}/observation",)}),
        f"{ns}/observation": NodeLinks((scan, "/clock"), {targets: ("/recorder",)}),
        f"{ns}/nekf_estimator": NodeLinks((targets, f"{ns}/wheels/state", "/clock"), {}),
        f"{ns}/base_driver": NodeLinks((f"{ns}/wheels/state",), {command: ("/recorder",)}),
    }
    assert unmatched_link(reports) == f"{ns}/observation has not matched {ns}/nekf_estimator's reader of {targets}"
    reports[f"{ns}/observation"] = NodeLinks((scan, "/clock"), {targets: (f"{ns}/nekf_estimator", "/recorder")})
    assert unmatched_link(reports) is None  # the world's topics (ir/sweep, wheels/state, /clock) are the world's
    reports["/world_sim"] = NodeLinks((command,), {f"{ns}/wheels/state": (f"{ns}/nekf_estimator", f"{ns}/base_driver")})
    assert unmatched_link(reports) == f"{ns}/base_driver has not matched /world_sim's reader of {command}"
    reports[f"{ns}/base_driver"] = NodeLinks((f"{ns}/wheels/state",), {command: ("/recorder", "/world_sim")})
    assert unmatched_link(reports) is None


def test_the_start_waits_for_world_sim_to_show_the_recorder_on_every_topic_it_records():
    """A recorder says ready once its own readers are matched; world_sim's writer of /world/robots
    may not have matched it yet and then writes the first ticks past it (10 ticks lost,
    test_faults_launch, 2026-12-24). A topic several nodes write (/diagnostics) must show the
    reader in every writer's report; a node's own topic is not asked of it."""
    clock = {"/clock": ("/robot_0/base_driver", "/swarm_record")}
    world = {"/world/robots": (), "/diagnostics": ("/swarm_record",), **clock}
    reports = {
        "/world_sim": NodeLinks(("/robot_0/wheels/command",), world),
        "/robot_0/base_driver": NodeLinks(("/clock",), {"/diagnostics": ()}),
        "/swarm_record": NodeLinks(("/clock", "/diagnostics", "/world/robots"), {"/diagnostics": ("/swarm_launch",)}),
    }
    assert unmatched_link(reports) == "/robot_0/base_driver has not matched /swarm_record's reader of /diagnostics"
    reports["/robot_0/base_driver"] = NodeLinks(("/clock",), {"/diagnostics": ("/swarm_record",)})
    assert unmatched_link(reports) == "/world_sim has not matched /swarm_record's reader of /world/robots"
    reports["/world_sim"] = NodeLinks(("/robot_0/wheels/command",), {**world, "/world/robots": ("/swarm_record",)})
    assert unmatched_link(reports) is None


def test_a_connection_report_without_readable_links_reads_as_none():
    from diagnostic_msgs.msg import KeyValue

    assert NodeLinks.from_values([KeyValue(key="inputs", value="[not json")]) == NodeLinks()
    assert NodeLinks.from_values([]) == NodeLinks()
    links = NodeLinks.from_values(
        [KeyValue(key="inputs", value='["/a"]'), KeyValue(key="outputs", value='{"/b": ["/n"]}')]
    )
    assert links.inputs == ("/a",) and dict(links.outputs) == {"/b": ("/n",)}


def test_bad_options_and_scenario_keys_are_named(tmp_path, ros_env):
    result = launch(["--set", "robot.radiuss=0.2"], ros_env, timeout=60)
    assert result.returncode == 2 and "robot.radiuss" in result.stderr and "unknown key" in result.stderr
    result = launch(["--robots", "-1"], ros_env, timeout=60)
    assert result.returncode == 2 and "robots.count" in result.stderr
    result = launch(["--report"], ros_env, timeout=60)
    assert result.returncode == 2 and "--record" in result.stderr
    result = launch(["--isolation", "groups:3"], ros_env, timeout=60)
    assert result.returncode == 2 and "--isolation" in result.stderr


def final_poses(run_dir: Path) -> list:
    return [r["final_pose"] for r in json.loads((run_dir / "summary.json").read_text())["robots"]]


def test_process_layouts_give_the_same_lockstep_trajectories(tmp_path, ros_env):
    """docs/architecture.md §4: a lockstep run is a pure function of (scenario, seed), whatever the layout.
    (A generous barrier timeout: a loaded 2-core machine must not turn a slow tick into a late one.)"""
    poses = {}
    for layout in ("node", "robot", "group:2"):
        run_dir = tmp_path / layout.replace(":", "_")
        result = launch(
            [
                "--robots",
                "2",
                "--duration",
                "4",
                "--seed",
                "3",
                "--isolation",
                layout,
                "--set",
                "lockstep_timeout=60",
                "--log-dir",
                str(run_dir),
            ],
            ros_env,
        )
        assert result.returncode == 0, result.stderr[-3000:]
        summary = json.loads((run_dir / "summary.json").read_text())
        assert summary["ticks"] == 80 and all(r["late_ticks"] == 0 and r["commands"] == 80 for r in summary["robots"])
        poses[layout] = final_poses(run_dir)
        assert "world_sim: scenario 'default'" in result.stdout  # the summary table
    assert poses["node"] == poses["robot"] == poses["group:2"]
    travelled = [
        r["distance_travelled"] for r in json.loads((tmp_path / "robot" / "summary.json").read_text())["robots"]
    ]
    assert min(travelled) > 0.05  # the robots did move: equal trajectories are not equal stillness


def alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    stat = Path(f"/proc/{pid}/stat")
    return stat.exists() and stat.read_text().rsplit(")", 1)[1].split()[0] != "Z"


def children_of(run_dir: Path) -> list[dict]:
    return json.loads((run_dir / "launch.json").read_text())["children"]


def wait_for_ticks(run_dir: Path, proc: subprocess.Popen, timeout: float = 90.0) -> None:
    """Until world_sim has logged that it started ticking."""
    deadline = time.monotonic() + timeout
    log = run_dir / "logs" / "world_sim.log"
    while time.monotonic() < deadline:
        assert proc.poll() is None, proc.communicate()[1][-3000:]
        if log.exists() and "robots connected; starting" in log.read_text():
            time.sleep(1.0)
            return
        time.sleep(0.2)
    raise AssertionError("world_sim never started ticking")


def test_a_dead_robot_stops_the_run_and_says_which(tmp_path, ros_env):
    run_dir = tmp_path / "run"
    proc = start(
        [executable("swarm_launch"), "--quiet", "--robots", "2", "--duration", "60", "--log-dir", str(run_dir)],
        env=ros_env,
    )
    try:
        wait_for_ticks(run_dir, proc)
        victim = next(c["pid"] for c in children_of(run_dir) if c["name"] == "robot_1")
        os.kill(victim, signal.SIGKILL)
        out, err = proc.communicate(timeout=60)
    finally:
        stop(proc)
    assert proc.returncode == 1
    assert "robot_1" in err and "exited with status -9" in err and "stopped the other children" in err
    for child in children_of(run_dir):
        assert not alive(child["pid"]), child


def test_graph_audit_robots_only_talk_inside_their_namespace_and_ctrl_c_stops_all(tmp_path, ros_env):
    """docs/architecture.md §2, audited on the live graph of a run in which two robots share one process
    (the layout most likely to leak): a robot's nodes subscribe only to their own namespace and
    /clock, and publish only into it (plus /rosout, /parameter_events and their health on the
    standard /diagnostics, to which no robot node subscribes). Then SIGINT to the
    launcher mid-run leaves no process of the run alive and a finalised bag that both the mcap
    reader and rosbags open."""
    import rclpy

    run_dir = tmp_path / "run"
    proc = start(
        [
            executable("swarm_launch"),
            "--quiet",
            "--robots",
            "3",
            "--isolation",
            "group:2",
            "--duration",
            "120",
            "--record",
            str(run_dir),
        ],
        env=ros_env,
    )
    rclpy.init()
    node = rclpy.create_node("graph_auditor")
    try:
        wait_for_ticks(run_dir, proc)
        deadline = time.monotonic() + 30
        robot_nodes = []
        while time.monotonic() < deadline:
            # a set: a participant SIGKILLed by an earlier test stays in the graph until its lease
            # expires, and may carry the same names
            robot_nodes = sorted(
                {
                    (n, ns)
                    for n, ns in node.get_node_names_and_namespaces()
                    if ns in ("/robot_0", "/robot_1", "/robot_2")
                }
            )
            if len(robot_nodes) == 3 * len(ROBOT_NODES):
                break
            time.sleep(0.2)
        assert len(robot_nodes) == 3 * len(ROBOT_NODES), robot_nodes
        allowed_in, allowed_out = {"/clock", "/parameter_events"}, {"/rosout", "/parameter_events", "/diagnostics"}
        wanted_inputs = {
            "/robot_i/ir/sweep",
            "/robot_i/camera/image_raw",
            "/robot_i/wheels/state",
            "/robot_i/cmd_vel",
            "/clock",
        }
        tf = {"/robot_i/tf", "/robot_i/tf_static"}
        wanted_outputs = {"/diagnostics", "/robot_i/cmd_vel", *tf}
        # the graph is eventually consistent: a node's name can reach this participant before all of its
        # endpoints do (a CI run saw the robots' ir/sweep and camera/image_raw readers missing while the
        # run ticked), so the endpoints are read again until the wanted ones are in, within the deadline;
        # every endpoint read on every pass is held to the namespace rule
        deadline = time.monotonic() + 30
        while True:
            seen_outputs = set()
            seen_inputs = set()
            for name, ns in robot_nodes:
                for topic, _ in node.get_subscriber_names_and_types_by_node(name, ns):
                    assert topic.startswith(ns + "/") or topic in allowed_in, f"{ns}/{name} subscribes {topic}"
                    seen_inputs.add(topic.replace(ns, "/robot_i"))
                for topic, _ in node.get_publisher_names_and_types_by_node(name, ns):
                    assert topic.startswith(ns + "/") or topic in allowed_out, f"{ns}/{name} publishes {topic}"
                    seen_outputs.add(topic.replace(ns, "/robot_i"))
            if (wanted_inputs <= seen_inputs and wanted_outputs <= seen_outputs) or time.monotonic() > deadline:
                break
            time.sleep(0.2)
        assert wanted_inputs <= seen_inputs
        from swarm_tracking.ros.tf import TF_AVAILABLE

        assert TF_AVAILABLE, "tf2_msgs is missing: scripts/setup builds it from third_party/tf2_msgs"
        assert wanted_outputs <= seen_outputs
        from rosgraph_msgs.msg import Clock

        ticks = []
        node.create_subscription(Clock, "/clock", ticks.append, 50)
        deadline = time.monotonic() + 60
        while len(ticks) < 20 and time.monotonic() < deadline:  # well into the run
            rclpy.spin_once(node, timeout_sec=0.1)
        assert len(ticks) >= 20, "the run never got going"
        os.killpg(proc.pid, signal.SIGINT)  # what Ctrl-C in the launcher's terminal does
        stopped = time.monotonic()
        out, err = proc.communicate(timeout=60)
        assert time.monotonic() - stopped < 20
    finally:
        node.destroy_node()
        rclpy.shutdown()
        stop(proc)
    assert proc.returncode == 130, err[-3000:]
    assert "interrupted" in err
    children = children_of(run_dir)
    assert sorted(c["role"] for c in children) == ["recorder", "robot", "robot", "world"]  # robots 0+1 share a process
    for child in children:
        assert not alive(child["pid"]), child
    assert "bag finalised" in err
    mcaps = sorted(run_dir.glob("*.mcap"))
    with open(mcaps[0], "rb") as f:
        summary = make_reader(f).get_summary()  # a summary section exists only in a finalised file
    assert summary is not None and summary.statistics.message_count > 0
    ticks = [c for c in summary.channels.values() if c.topic == "/clock"]
    assert ticks and summary.statistics.channel_message_counts[ticks[0].id] > 10  # it was mid-run
    with AnyReader([run_dir]) as reader:
        assert reader.message_count == summary.statistics.message_count
        assert "/robot_2/cmd_vel" in reader.topics


# ---------------------------------------------------------------------------------------------
# --spawn fork (launcher/spawn.py) against --spawn exec


@pytest.mark.proc  # starts child processes
def test_a_launcher_with_another_thread_execs_instead_of_forking(tmp_path):
    """fork_blockers: a second Python thread (its lock state would be copied half-way) makes the
    launcher exec the child, and say why; a command that is not one of ours is exec'd too."""
    import sys
    import threading

    from swarm_tracking.launcher.children import start_child
    from swarm_tracking.launcher.plan import ChildSpec
    from swarm_tracking.launcher.spawn import entry_point, fork_blockers

    release = threading.Event()
    worker = threading.Thread(target=release.wait, name="worker")
    worker.start()
    try:
        assert "Python threads" in (fork_blockers() or "") and "worker" in fork_blockers()
        spec = ChildSpec("bag", [executable("swarm_bag"), "--help"], "robot", executable="swarm_bag")
        assert entry_point(spec) == ("swarm_tracking.bag.cli:main", spec.argv)
        child = start_child(spec, tmp_path, dict(os.environ), spawn="fork")
        assert child.spawn == "exec" and "Python threads" in child.spawn_note
        assert child.proc.wait(timeout=120) == 0
    finally:
        release.set()
        worker.join()
    other = ChildSpec("true", [sys.executable, "-c", "pass"], "robot")
    child = start_child(other, tmp_path, dict(os.environ), spawn="fork")
    assert child.spawn == "exec" and child.spawn_note == "not one of our executables"
    assert child.proc.wait(timeout=60) == 0


def test_fork_and_exec_spawned_runs_give_the_same_ground_truth_and_reap_every_child(tmp_path, ros_env):
    """The same short lockstep run, its children forked from the launcher and exec'd: the same
    ground-truth digest, every child forked (resp. exec'd) as asked, exited 0 and reaped by the
    launcher (its exit code read by waitpid), each log's command line written once, the
    launcher's own lines once, and a forked robot cheaper to start than an exec'd one."""
    digests, robot_cpu = {}, {}
    for spawn in ("fork", "exec"):
        run_dir = tmp_path / spawn
        args = ["--robots", "2", "--duration", "2", "--seed", "5", "--spawn", spawn]
        result = launch([*args, "--set", "lockstep_timeout=60", "--log-dir", str(run_dir)], ros_env)
        assert result.returncode == 0, result.stderr[-3000:]
        assert result.stdout.count("swarm_launch: scenario 'default'") == 1, result.stdout
        record = json.loads((run_dir / "launch.json").read_text())
        assert record["spawn"] == spawn
        assert [c["spawn"] for c in record["children"]] == [spawn] * 3, record["children"]
        for child in record["children"]:
            assert child["exit_code"] == 0 and not alive(child["pid"]), child
            log = Path(child["log"]).read_text()
            assert log.count("$ ") == 1 and "Traceback" not in log, log[-2000:]
        summary = json.loads((run_dir / "summary.json").read_text())
        assert summary["ticks"] == 40 and all(r["late_ticks"] == 0 for r in summary["robots"])
        digests[spawn] = summary["ground_truth_sha256"]
        robot_cpu[spawn] = [c["cpu_seconds"] for c in record["children"] if c["role"] == "robot"]
    assert digests["fork"] == digests["exec"]
    # a forked robot skips Python's start-up and the imports (~4 s of CPU an exec'd one spends)
    assert max(robot_cpu["fork"]) < min(robot_cpu["exec"]), robot_cpu

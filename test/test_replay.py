"""swarm_replay (docs/architecture.md §5): one robot's nodes re-run on a recorded sensor stream.

A lockstep run of 2 robots is recorded with every camera frame (``--images all``). Then a fresh
``robot --namespace /robot_0`` process gets only robot_0's sensor topics (ir/sweep,
camera/image_raw, camera/camera_info, wheels/state) and the /clock that swarm_replay generates
from the bag, in lockstep (tick k+1 only once the robot answered tick k on wheels/command). A
second swarm_record captures what the re-run robot commands. The re-run must reproduce the
recorded ``cmd_vel`` and ``wheels/command`` streams exactly: same values, tick for tick (the
system is a pure function of its inputs in lockstep, docs/architecture.md §4). Also: the player's topic
selection and remapping, and its clear failure when the robot never connects. Real processes,
real DDS, real bag files.
"""

from __future__ import annotations

import json
import subprocess
from pathlib import Path

import pytest
from bag_run import record_command, record_run, replay_command, wait_for_line
from geometry_msgs.msg import TwistStamped
from rclpy.serialization import deserialize_message
from rosproc import executable, start, stop
from sensor_msgs.msg import JointState

import swarm_tracking.bag  # noqa: F401  (zstd for mcap)
from swarm_tracking.bag.reader import BagReader, read_messages
from swarm_tracking.bag.topics import SENSOR_TOPICS

TICKS = 60  # 3 simulated s at 20 Hz
NS = "/robot_0"
SENSORS = [f"{NS}/{rel}" for rel in SENSOR_TOPICS]
OUTPUTS = [f"{NS}/cmd_vel", f"{NS}/wheels/command"]


@pytest.fixture(scope="module")
def original(tmp_path_factory, ros_env):
    run = record_run(
        tmp_path_factory.mktemp("original"), ros_env, robots=2, duration=TICKS / 20.0, record_args=["--images", "all"]
    )
    assert run.recorder_rc == 0, run.recorder_err[-3000:]
    assert run.summary["ticks"] == TICKS and all(r["late_ticks"] == 0 for r in run.summary["robots"])
    return run


def _twists(bag: Path) -> list[tuple[float, ...]]:
    out = []
    for m in BagReader(bag).messages([f"{NS}/cmd_vel"]):  # receipt order
        t = deserialize_message(m.data, TwistStamped).twist
        out.append((t.linear.x, t.linear.y, t.linear.z, t.angular.x, t.angular.y, t.angular.z))
    return out


def _commands(bag: Path) -> list[tuple]:
    out = []
    for m in BagReader(bag).messages([f"{NS}/wheels/command"]):
        j = deserialize_message(m.data, JointState)
        out.append(
            (
                j.header.stamp.sec * 1_000_000_000 + j.header.stamp.nanosec,
                tuple(j.name),
                tuple(j.position),
                tuple(j.velocity),
                tuple(j.effort),
            )
        )
    return sorted(out)  # by header stamp: the tick


def test_recorded_sensor_stream_has_every_frame(original):
    counts = BagReader(original.bag).counts()
    assert all(counts[t] == TICKS for t in SENSORS), {t: counts[t] for t in SENSORS}
    assert counts[f"{NS}/cmd_vel"] == counts[f"{NS}/wheels/command"] == TICKS


def test_replayed_sensors_reproduce_the_recorded_commands_tick_for_tick(original, tmp_path, ros_env):
    robot = start([executable("robot"), "--namespace", NS], env=ros_env)
    # the capture does not record /clock: the player's /clock publisher appears only when the
    # replay starts, and a lockstep replay of a few seconds can be over before the capture's
    # next graph poll. The capture still follows /clock for its log times; the comparison
    # is by order (cmd_vel: reliable, one per tick) and by header stamp (wheels/command).
    capture = start(
        [
            *record_command(),
            "--output",
            str(tmp_path / "rerun"),
            "--topics",
            *OUTPUTS,
            "--ready-topic",
            "",
            "--ready-delay",
            "0.2",
        ],
        env=ros_env,
    )
    player = None
    try:
        wait_for_line(capture, "recorder: ready", 90.0)
        player = start(
            [
                *replay_command(),
                str(original.bag),
                "--topics",
                *SENSORS,
                "--rate",
                "0",
                "--lockstep",
                NS,
                "--lockstep-timeout",
                "30",
                "--start-timeout",
                "90",
            ],
            env=ros_env,
        )
        out, err = player.communicate(timeout=240)
        assert player.returncode == 0, err[-3000:]
        result = json.loads(out.strip().splitlines()[-1])
        assert result["ticks"] == TICKS and result["late_ticks"] == 0, result
        assert result["messages"] == len(SENSORS) * TICKS
    finally:
        if player is not None and player.poll() is None:
            stop(player)
        stop(robot)
        _, capture_err = stop(capture, timeout=15.0)
    assert capture.returncode == 0, capture_err[-3000:]
    recorded, rerun = _twists(original.bag), _twists(tmp_path / "rerun")
    assert len(recorded) == TICKS and any(any(v != 0.0 for v in t) for t in recorded)  # the robot did move
    assert rerun == recorded  # exact float equality, in order: one cmd_vel per tick
    commands = _commands(original.bag)
    assert [c[0] for c in commands] == [k * 50_000_000 for k in range(TICKS)]
    assert _commands(tmp_path / "rerun") == commands  # stamps and wheel values


def test_topic_selection_and_remapping(original, tmp_path, ros_env):
    """Replay two topics of the bag under other names at 4x speed; the capture gets exactly
    the recorded bytes, in order, on the new names, and the generated /clock."""
    sweep, info = f"{NS}/ir/sweep", f"{NS}/camera/camera_info"
    capture = start(
        [
            *record_command(),
            "--output",
            str(tmp_path / "remapped"),
            "--topics",
            "/replayed/sweep",
            "/replayed/info",
            "/clock",
            "--ready-topic",
            "",
            "--ready-timeout",
            "0",
        ],
        env=ros_env,
    )
    player = start(
        [
            *replay_command(),
            str(original.bag),
            "--topics",
            sweep,
            info,
            "--rate",
            "4",
            "--remap",
            f"{sweep}:=/replayed/sweep",
            f"{info}:=/replayed/info",
            "--wait-subscribers",
            "--start-timeout",
            "60",
            "--delay",
            "1.0",
        ],
        env=ros_env,
    )
    try:
        # the capture subscribes once it sees the player's publishers; the player waits for a
        # subscriber on each of them (--wait-subscribers), then --delay s, before its first message
        out, err = player.communicate(timeout=120)
    finally:
        if player.poll() is None:
            stop(player)
        _, capture_err = stop(capture, timeout=15.0)
    assert player.returncode == 0, err[-3000:]
    result = json.loads(out.strip().splitlines()[-1])
    assert result["messages"] == 2 * TICKS and result["topics"] == 2
    original_msgs = read_messages(original.bag, [sweep, info])
    got = read_messages(tmp_path / "remapped", ["/replayed/sweep", "/replayed/info"])
    by_topic = {"/replayed/sweep": sweep, "/replayed/info": info}
    for new, old in by_topic.items():
        sent = [m.data for m in original_msgs if m.topic == old]
        received = [m.data for m in got if m.topic == new]
        # best-effort sensor QoS: loss is allowed by docs/architecture.md §2, but what arrives is the
        # recorded bytes in the recorded order
        assert received and all(r in sent for r in received), new
        assert [sent.index(r) for r in received] == sorted(sent.index(r) for r in received)
    assert BagReader(original.bag).scan().channels  # the original bag is untouched and readable


def test_lockstep_without_a_robot_fails_clearly(original, ros_env):
    player = start(
        [*replay_command(), str(original.bag), "--topics", *SENSORS, "--lockstep", "/robot_9", "--start-timeout", "2"],
        env=ros_env,
    )
    _, err = player.communicate(timeout=60)
    assert player.returncode == 3 and "/robot_9 did not connect within 2.0 s" in err


def test_lockstep_ticks_the_robot_cannot_answer_time_out_clearly(original, ros_env):
    """Only camera_info replayed: the robot never has a full tick of inputs, so it never commands;
    every tick times out, the player says so and exits 4."""
    robot = start([executable("robot"), "--namespace", NS], env=ros_env)
    try:
        player = start(
            [
                *replay_command(),
                str(original.bag),
                "--topics",
                f"{NS}/camera/camera_info",
                "--rate",
                "0",
                "--lockstep",
                NS,
                "--lockstep-timeout",
                "0.1",
                "--start-timeout",
                "90",
            ],
            env=ros_env,
        )
        out, err = player.communicate(timeout=180)
    finally:
        stop(robot)
    result = json.loads(out.strip().splitlines()[-1])
    assert player.returncode == 4, err[-3000:]
    assert result["ticks"] == TICKS and result["late_ticks"] == TICKS
    assert f"no {NS}/wheels/command stamped 0.000 s within 0.1 s" in err
    assert f"{TICKS} of {TICKS} ticks timed out" in err


def test_bad_arguments_are_refused(original, tmp_path, ros_env):
    for args in (["--remap", "no-arrow"], ["--rate", "-1"]):
        proc = subprocess.run(
            [*replay_command(), str(original.bag), *args], env=ros_env, capture_output=True, text=True, timeout=60
        )
        assert proc.returncode == 2 and "swarm_replay:" in proc.stderr, args
    proc = subprocess.run(
        [*replay_command(), str(tmp_path / "nothing")], env=ros_env, capture_output=True, text=True, timeout=60
    )
    assert proc.returncode == 2 and "no such bag directory" in proc.stderr
    (tmp_path / "empty").mkdir()
    proc = subprocess.run(
        [*replay_command(), str(tmp_path / "empty")], env=ros_env, capture_output=True, text=True, timeout=60
    )
    assert proc.returncode == 2 and "no .mcap file" in proc.stderr and "Traceback" not in proc.stderr

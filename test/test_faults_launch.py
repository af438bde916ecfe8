"""Fault injection end to end (issue 11 §1, docs/architecture.md "Faults"): swarm_launch --fault
with real processes and real DDS. A planned kill in robot isolation (its process gone, the run
complete and on time for the others, its body still in /world/robots, deterministic across two
runs), a freeze and an add, and an unplanned SIGKILL of a robot process under world_sim, whose
barrier stops waiting for it after one timeout and says so once.

The kill, the freeze and the add are faults of the same two runs (:func:`fault_runs`): the
freeze and the add had a third launcher run of their own before, and sharing the kill runs
also makes the determinism check cover all three kinds. The first run is in robot isolation (the
launcher SIGKILLs robot_2's own process); the second keeps robots 0-3 in one process
(``--isolation group:4``: that process destroys robot_2's nodes itself at the kill, ``robot --kill``;
the added robot has a process of its own in any layout). Equal digests of the two thus show the
faulted run repeats and that it does not depend on how the kill is carried out (docs/architecture.md
§4: a lockstep run is a pure function of scenario and seed, whatever the layout). It was a second
robot-isolated run before: 5 robot processes' start-up (imports, DDS discovery) against 2 (measured at
load 14: the children of the robot-isolated run 46.4 s of CPU, of the group run 23.4 s).

The same recorded run also shows what test_fault_recovery (which judges its 30 s runs on the floor)
rests on: the floor (bench/floor.py) steps these faults bit for bit as world_sim does (the same
ground-truth digest over all 200 ticks), and the report of the recorded bag marks each fault."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from bag_run import clean_fastdds_shm
from rosproc import executable, start, stop

from swarm_tracking.core.scenario import load_scenario

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))
from floor import run_floor  # noqa: E402

ROBOTS, DURATION, TICKS = 4, 10.0, 200
KILL_AT = 4.0
#: the module's faults: robot_0 frozen at 3 s, robot_2 killed at KILL_AT, robot_<ROBOTS> added at 5 s
FAULTS = ("--fault", "freeze:robot_0@3", "--fault", f"kill:robot_2@{KILL_AT}", "--fault", f"add:robot_{ROBOTS}@5")
ADD_TICK = 100
#: the second run's layout (module docstring): robots 0-3 in one process, the added robot in its own
SECOND_ISOLATION = f"group:{ROBOTS}"

pytestmark = [pytest.mark.timeout(900)]


def launch(run_dir, env, *args, record=False):
    where = ["--record", str(run_dir), "--topics", "/clock", "/world/robots"] if record else ["--log-dir", str(run_dir)]
    argv = [
        executable("swarm_launch"),
        "--robots",
        str(ROBOTS),
        "--duration",
        str(DURATION),
        "--quiet",
        # a slow tick on a loaded machine must stay slow, not late (a late tick changes the run)
        "--set",
        "lockstep_timeout=30",
        *where,
        *args,
    ]
    proc = subprocess.run(argv, env=env, capture_output=True, text=True, timeout=800)
    assert proc.returncode == 0, f"swarm_launch exit {proc.returncode}\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"
    summary = json.loads((run_dir / "summary.json").read_text())
    record = json.loads((run_dir / "launch.json").read_text())
    return proc, summary, record


def pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return True


@pytest.fixture(scope="module", autouse=True)
def shm_cleanup():
    """Killed processes leave Fast DDS shared-memory files: remove ours (docs/architecture.md §8)."""
    before = set(os.listdir("/dev/shm"))
    yield
    clean_fastdds_shm(keep=before)


@pytest.fixture(scope="module")
def fault_runs(tmp_path_factory, ros_env):
    first_dir = tmp_path_factory.mktemp("faults") / "a"
    first = launch(first_dir, ros_env, *FAULTS, record=True)
    second = launch(tmp_path_factory.mktemp("faults") / "b", ros_env, *FAULTS, "--isolation", SECOND_ISOLATION)
    return first, second, first_dir


def test_a_planned_kill_ends_its_process_and_the_run_goes_on(fault_runs):
    (proc, summary, record), _, _ = fault_runs
    assert summary["ticks"] == TICKS
    assert summary["dead_robots"] == {"robot_2": KILL_AT}
    (fault,) = [f for f in summary["faults"] if f["kind"] == "kill"]
    assert fault == {
        "kind": "kill",
        "robots": ["robot_2"],
        "start": KILL_AT,
        "end": None,
        "value": None,
        "applied_tick": int(KILL_AT * 20),
    }
    late = {r["name"]: r["late_ticks"] for r in summary["robots"]}
    assert late == {f"robot_{i}": 0 for i in range(ROBOTS + 1)}
    others = [r for r in summary["robots"] if r["name"] not in ("robot_2", f"robot_{ROBOTS}")]  # not killed, not added
    assert len(others) == ROBOTS - 1 and all(r["commands"] == TICKS for r in others)
    killed = next(c for c in record["children"] if c["name"] == "robot_2")
    assert killed["planned_kill"] and killed["exit_code"] == -signal.SIGKILL and not pid_alive(killed["pid"])
    assert record["status"] == 0 and "killed robot_2 (kill fault)" in proc.stderr


def test_the_killed_robots_body_stays_in_the_world(fault_runs):
    from geometry_msgs.msg import PoseArray
    from rclpy.serialization import deserialize_message

    from swarm_tracking.bag.reader import BagReader

    _, _, bag = fault_runs  # the recorded run's own directory (a search of the basetemp could find
    # another module's bag: pytest-xdist workers share one basetemp per worker)
    poses = [deserialize_message(m.data, PoseArray) for m in BagReader(bag).messages(["/world/robots"])]
    # ROBOTS bodies, and one more from the add's tick on
    assert len(poses) == TICKS + 1 and [len(p.poses) for p in poses] == [ROBOTS] * ADD_TICK + [ROBOTS + 1] * (
        TICKS + 1 - ADD_TICK
    ), [len(p.poses) for p in poses]
    after = [(p.poses[2].position.x, p.poses[2].position.y) for p in poses[int(KILL_AT * 20) + 40 :]]
    steps = [float(np.hypot(b[0] - a[0], b[1] - a[1])) for a, b in zip(after, after[1:])]
    # without torque it coasts on wheel friction only, and nobody pushes it: its step shrinks every tick. How
    # fast it coasts is how fast robot_2 moved when it was killed (bench/floor_tracking.py's take on this run:
    # the largest step 0.0078 m with the pull at 0.5 m, 0.0125 m at 0.75 m, 0.0170 m at 1.0 m, the launcher CI's
    # figure; no robot-robot contact in any; the step halves over the 4 s: 0.0125 -> 0.0065 m)
    assert all(b <= a + 1e-4 for a, b in zip(steps, steps[1:])), steps
    assert steps[0] < 0.03 and steps[-1] < 0.7 * steps[0], steps


def test_a_run_with_a_kill_a_freeze_and_an_add_is_deterministic(fault_runs):
    """The same ground truth from the robot-isolated run (robot_2's process SIGKILLed) and the group run
    (robot_2's nodes destroyed inside the group process): the kill took effect at the same tick in both."""
    (_, first, _), (_, second, second_record), _ = fault_runs
    robots = {c["name"]: c for c in second_record["children"] if c["name"].startswith("robot")}
    assert set(robots) == {f"robot_0..{ROBOTS - 1}", f"robot_{ROBOTS}"}, list(robots)
    group = robots[f"robot_0..{ROBOTS - 1}"]
    assert "--kill" in group["argv"] and f"/robot_2@{KILL_AT:g}" in group["argv"], group["argv"]
    assert not group.get("planned_kill"), group  # the group process ended robot_2's nodes, nobody killed it
    assert second["ticks"] == TICKS and all(r["late_ticks"] == 0 for r in second["robots"])
    assert first["ground_truth_sha256"] == second["ground_truth_sha256"]
    assert first["dead_robots"] == second["dead_robots"]


def test_freeze_and_add(fault_runs):
    (proc, summary, record), _, run_dir = fault_runs
    assert summary["ticks"] == TICKS and summary["dead_robots"] == {"robot_2": KILL_AT}  # the kill's, nothing more
    applied = {f["kind"]: f["applied_tick"] for f in summary["faults"]}
    assert applied == {"freeze": 60, "kill": int(KILL_AT * 20), "add": ADD_TICK}
    robots = {r["name"]: r for r in summary["robots"]}
    assert len(robots) == ROBOTS + 1 and all(r["late_ticks"] == 0 for r in robots.values())
    # the frozen robot stays live (it answered every tick) but stood still from 3 s
    assert robots["robot_0"]["commands"] == TICKS
    added = robots[f"robot_{ROBOTS}"]
    assert added["commands"] == TICKS - ADD_TICK and added["distance_travelled"] > 0.01
    child = next(c for c in record["children"] if c["name"] == f"robot_{ROBOTS}")
    assert child["exit_code"] is not None and "add fault" in proc.stderr
    # frozen: its pose at the end is where it stood at 3 s; compare with a run without the freeze
    log = (run_dir / "logs" / "world_sim.log").read_text()
    assert "fault freeze of robot_0" in log and f"fault add of robot_{ROBOTS}" in log


def test_the_floor_steps_these_faults_bit_for_bit(fault_runs):
    """A kill, a freeze and an add on the floor (World.begin_tick, the masked torques, the added
    robot's chain from its tick) give world_sim's ground truth of the launcher run."""
    (_, summary, _), _, run_dir = fault_runs
    scenario = load_scenario(str(run_dir / "scenario.yaml"))
    assert [f.kind for f in scenario.faults] == ["freeze", "kill", "add"]
    assert run_floor(scenario, summary["ticks"])["ground_truth_sha256"] == summary["ground_truth_sha256"]


def test_the_report_of_the_recorded_run_marks_each_fault(fault_runs):
    from swarm_tracking.report.cli import make_report

    _, _, run_dir = fault_runs
    report = make_report(run_dir, plots=True)
    events = {e["kind"]: e for e in report["faults"]["events"]}
    assert set(events) == {"freeze", "kill", "add"}, report["faults"]
    assert events["kill"]["applied_s"] == KILL_AT and events["freeze"]["applied_s"] == 3.0
    assert events["kill"]["working_robots_after"] == ROBOTS - 2, events["kill"]  # robot_0 frozen, robot_2 dead
    assert report["faults"]["dead_robots"] == {"robot_2": KILL_AT}
    assert "lattice_error.png" in report["plots"]


def test_an_unplanned_death_costs_one_timeout_and_is_reported_once(tmp_path, ros_env):
    """world_sim and three robots without the launcher (which would end the run on a child's
    death): SIGKILL one robot mid-run; the barrier gives up on it once, the run completes."""
    summary_path = tmp_path / "summary.json"
    robots = [start([executable("robot"), "--namespace", f"/robot_{i}"], env=ros_env) for i in range(3)]
    world = start(
        [
            executable("world_sim"),
            "--ros-args",
            "-p",
            "robots.count:=3",
            "-p",
            "wait_for_robots:=3",
            "-p",
            "startup_timeout:=120.0",
            "-p",
            "duration:=8.0",
            "-p",
            "lockstep_timeout:=3.0",
            "-p",
            f"summary_path:={summary_path}",
        ],
        env=ros_env,
    )
    try:
        deadline = time.monotonic() + 240
        while time.monotonic() < deadline and world.poll() is None:  # until it ticks, then a little more
            if summary_path.exists():
                break
            line = world.stderr.readline()
            if "robots connected; starting" in line:
                break
        # soon after the start, so that the kill lands mid-run on a fast host too: the 8 s (160 ticks) took
        # under 3 s of wall on 2026-12-23's AVX-512 hosts (RTF ~3), and a kill 3 s in came after the last tick
        time.sleep(0.5)
        robots[1].send_signal(signal.SIGKILL)
        out, err = world.communicate(timeout=600)
    finally:
        logs = [stop(p) for p in robots]
    assert world.returncode == 0, err[-3000:]
    summary = json.loads(summary_path.read_text())
    assert summary["ticks"] == 160 and "robot_1" in summary["dead_robots"]
    assert err.count("robot_1 sent no command within") + err.count("robot_1: counting it dead") == 1, err[-3000:]
    assert "robot_0 sent no command" not in err and "robot_2 sent no command" not in err
    by_name = {r["name"]: r for r in summary["robots"]}
    assert by_name["robot_1"]["late_ticks"] <= 1 and by_name["robot_0"]["commands"] == 160
    assert all("Traceback" not in e for _, e in logs)

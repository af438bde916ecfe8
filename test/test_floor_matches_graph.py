"""The floor (bench/floor.py) is the lockstep graph's faithful model: stepping the same world and the
same eight nodes' core work in one process without ROS, it must reproduce the ground truth of a
lockstep run of world_sim and real robot processes over real DDS, bit for bit. bench_scale's
overhead figure divides the graph's CPU by the floor's, so a floor that computes something else
makes that figure meaningless.

The floor once fed target_tracker the estimator's odometry of the previous tick, while the graph
joins odom by exact stamp (the odometry of the same tick): the heading decides the A(h) half disc,
so the two parted only when a robot's choice hung on it. On the default scenario, seed 1, 7
robots, robot_3's command of tick 9 differed (its pose at t = 0.50 s by 1.6 mm, 0.59 m by 5.5 s,
1.75 m at 60 s); with 3 robots (seeds 1, 2, 3, 5, 60 ticks) it never showed. This run of 20
ticks covers that tick twice over (the old floor's 20-tick digest was 7e70d762..., this one's is
bfba36bc...). A failure names no tick: ``python bench/floor.py --ticks N --ground-truth f.npz`` beside a
recorded ``swarm_launch --duration`` run's /world/robots finds it.

The floor also stands for the graph in the suite's long runs: test_tracking_e2e judges 60 s of
config/three_targets.yaml (9 robots, seed 1) on the floor (bench/floor_report.py: the report's own
sections of the floor's ground truth), and test_swarm_e2e its slow-target run. That rests on the second
test here: a short run of that scenario and seed through ``swarm_launch --record`` (the user's command:
launcher, the 9 robots in one process, world_sim, recorder), then ``swarm_report --no-plots`` of its bag,
has the floor's ground-truth digest, and its report's lattice, tracking and safety sections are the floor
report's, value for value (the bag's ground truth is the floor's, and the floor's contact counters are
world_sim's). Without figures: they are not compared here (``swarm_launch --record --report`` and its figures
are the main job's, test_swarm_launch_e2e), and they were three quarters of this report's CPU (30 s against
7.7 s of CPU for this bag, measured at load 14). 100 ticks (5 s): a
digest that holds for 100 ticks of the chain holds for 1200 unless the chain depends on time or load,
which lockstep rules out and test_determinism checks; the three groups start to part within them (the
targets start within the robots' sensing boundary). This run is also test_lockstep_under_load's
unloaded reference (the same scenario, seed and length). The faults (kill, freeze, add) are checked
the same way in test_faults_launch, on its launcher runs.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest
from rosproc import executable
from swarm_run import run_swarm

from swarm_tracking.core.scenario import load_scenario

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))
from floor import run_floor  # noqa: E402
from floor_once import floor_report_once  # noqa: E402

pytestmark = [pytest.mark.timeout(1800)]

ROBOTS, SEED, DURATION = 7, 1, 1.0


def test_the_floor_reproduces_the_graphs_lockstep_ground_truth(tmp_path, ros_env):
    """The 7 robots in one ``robot`` process (``--isolation group:7``'s layout): what the floor has to
    reproduce is the chain's data flow (which message of which tick each node joins), which the layout
    does not change (test_launch: the same trajectories in every layout); the robot-isolated graph
    matches the floor in test_lockstep_under_load (9 robot processes, the floor's digest). Seven
    processes' start-up was most of these 20 ticks' cost (58.6 s of CPU for the test, at load 14)."""
    ticks = int(round(DURATION * 20))
    params = ["-p", f"duration:={DURATION}", "-p", f"seed:={SEED}"]
    # one process brings up 56 nodes one after the other: a generous start-up on a loaded machine
    params += ["-p", "startup_timeout:=600.0"]
    summary = run_swarm(tmp_path, ros_env, ROBOTS, params, timeout=900.0, robots_per_process=ROBOTS)
    assert summary["ticks"] == ticks
    late = {r["name"]: r["late_ticks"] for r in summary["robots"] if r["late_ticks"]}
    assert not late, f"late ticks {late}: a late tick makes the graph's run depend on timing"
    floor = run_floor(load_scenario("default", {"robots.count": ROBOTS, "seed": SEED}), ticks)
    assert floor["ground_truth_sha256"] == summary["ground_truth_sha256"]


#: the three_targets run of test_tracking_e2e, shortened (module docstring)
THREE_TARGETS, THREE_TARGETS_SEED, THREE_TARGETS_DURATION = "three_targets", 1, 5.0


def test_a_launcher_run_of_three_targets_is_the_floors_and_so_is_its_report(tmp_path, tmp_path_factory, ros_env):
    run_dir = tmp_path / "run"
    argv = [executable("swarm_launch"), "--scenario", THREE_TARGETS, "--seed", str(THREE_TARGETS_SEED)]
    argv += ["--duration", str(THREE_TARGETS_DURATION), "--record", str(run_dir), "--quiet"]
    argv += ["--images", "none", "--set", "lockstep_timeout=60"]  # a slow tick must stay slow, not late
    # the 9 robots in one process (a robot process's start-up, ~6 s of CPU, is most of a short run's cost);
    # the default robot isolation's graph is test_lockstep_under_load's (9 robot processes, the floor's digest)
    # and one process brings up 72 nodes one after the other: minutes on a loaded machine (CI once timed out
    # at the default 90 s with 0 of 9 robots connected, load average 59)
    argv += ["--isolation", "group:9", "--startup-timeout", "900"]
    proc = subprocess.run(argv, env=ros_env, capture_output=True, text=True, timeout=1500)
    assert proc.returncode == 0, f"swarm_launch exit {proc.returncode}\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"
    # the report of the bag by swarm_report's own command line, as --report runs it, less the figures (docstring)
    report_proc = subprocess.run(
        [executable("swarm_report"), str(run_dir), "--no-plots"],
        env=ros_env,
        capture_output=True,
        text=True,
        timeout=900,
    )
    assert report_proc.returncode == 0, f"swarm_report exit {report_proc.returncode}\n{report_proc.stderr[-3000:]}"
    summary = json.loads((run_dir / "summary.json").read_text())
    ticks = int(round(THREE_TARGETS_DURATION * 20))
    assert summary["ticks"] == ticks and len(summary["robots"]) == 9
    late = {r["name"]: r["late_ticks"] for r in summary["robots"] if r["late_ticks"]}
    assert not late, f"late ticks {late}: a late tick makes the graph's run depend on timing"
    # the floor's report of the same ticks (test/floor_once.py: stepped once a session, test_lockstep_under_load's too)
    overrides = {"seed": THREE_TARGETS_SEED, "duration": THREE_TARGETS_DURATION}
    report, floor_summary = floor_report_once(tmp_path_factory, THREE_TARGETS, overrides, ticks)
    assert floor_summary["ground_truth_sha256"] == summary["ground_truth_sha256"]
    assert floor_summary["min_clearance"] == summary["min_clearance"]
    graph = json.loads((run_dir / "report" / "report.json").read_text())
    assert graph["run"]["ticks"] == ticks + 1  # every stamp and the final state: what the floor reports
    for section in ("lattice", "tracking", "safety"):
        floor_section = report[section]  # as its report.json holds it
        # what the robots' own topics add (their declared targets), which the floor does not publish
        assert set(graph[section]) - set(floor_section) <= FROM_ROBOT_TOPICS, section
        assert floor_section == {k: graph[section][k] for k in floor_section}, section


#: report keys computed from the robots' own topics (a bag has them, the floor not)
FROM_ROBOT_TOPICS = {"declared_agreement", "declared_agreement_assignment"}

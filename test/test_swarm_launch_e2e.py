"""End-to-end through swarm_launch (issue 4): the main job itself. The default scenario (7 robots,
2 moving targets, lockstep, 60 simulated seconds), recorded and reported in one command, judged
by the report's ground-truth metrics (docs/architecture.md §7): the lattice converges by 30 s and its
error p95 stays below 0.10 after, no collisions, each target within some robot's sensing boundary at least 90 %
of the time. Real processes, real DDS, one run shared by the tests of this module."""

from __future__ import annotations

import json
import subprocess

import pytest
import yaml
from mcap.reader import make_reader
from rosproc import executable

DURATION = 60.0

# the shared run (60 simulated seconds of 7 robots, recorded and reported) takes 3-6 wall minutes
pytestmark = [pytest.mark.timeout(1800)]


@pytest.fixture(scope="module")
def default_run(tmp_path_factory, ros_env):
    run_dir = tmp_path_factory.mktemp("main_job") / "run"
    # A generous barrier timeout: on a loaded 2-core machine a slow tick must stay a slow tick,
    # not a late one (a late robot keeps its last command and changes the run).
    argv = [executable("swarm_launch"), "--record", str(run_dir), "--report", "--quiet", "--set", "lockstep_timeout=60"]
    proc = subprocess.run(argv, env=ros_env, capture_output=True, text=True, timeout=1800)
    assert proc.returncode == 0, f"swarm_launch exit {proc.returncode}\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"
    return proc, run_dir, json.loads((run_dir / "report" / "report.json").read_text())


def test_the_run_is_complete_and_nothing_was_late(default_run):
    _, run_dir, _ = default_run
    summary = json.loads((run_dir / "summary.json").read_text())
    ticks = int(round(DURATION * 20.0))
    assert summary["ticks"] == ticks and len(summary["robots"]) == 7
    assert all(r["late_ticks"] == 0 and r["commands"] == ticks for r in summary["robots"])
    launch = json.loads((run_dir / "launch.json").read_text())
    assert all(child["exit_code"] is not None for child in launch["children"])


def test_the_lattice_forms_and_holds(default_run):
    _, _, report = default_run
    lattice = report["lattice"]
    assert lattice["converged"], f"lattice never converged: {lattice['overall']}"  # mean < 0.05 from then to the end
    # the largest per-tick p95 over robots (0.046 in the run of record). It was 0.15 while two robots
    # followed red and shared one link (the target assignment, docs/algorithms.md C.6); since the survey
    # counts its turn by the odometry (C.6 "The survey's count") robot_4 follows red alone
    assert lattice["after"]["p95_max"] < 0.10, lattice["after"]
    # issue 10's figure for the default scenario (20.00 s in the run of record; 43.05 s while the survey
    # counted its turn by the command)
    assert lattice["convergence_time"] <= 30.0, lattice


def test_no_collisions_and_every_target_is_watched(default_run):
    _, _, report = default_run
    assert report["safety"]["collisions"] == 0, report["safety"]
    assert report["safety"]["min_clearance"]["robot_robot"] > 0.0
    coverage = [t["coverage"] for t in report["tracking"]["targets"]]
    assert len(coverage) == 2 and min(coverage) >= 0.90, report["tracking"]


def test_the_bag_is_small_and_says_what_it_left_out(default_run):
    proc, run_dir, report = default_run
    meta = yaml.safe_load((run_dir / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    mcaps = [run_dir / f for f in meta["relative_file_paths"]]
    size_mb = sum(p.stat().st_size for p in mcaps) / 1e6
    assert size_mb < 50.0, f"{size_mb:.1f} MB"
    with open(mcaps[0], "rb") as f:
        summary = make_reader(f).get_summary()
    topics = {c.topic for c in summary.channels.values()}
    assert {"/clock", "/world/robots", "/world/targets", "/robot_6/cmd_vel", "/robot_6/wheels/command"} <= topics
    assert report["left_out"], "thinned camera images must be reported"
    assert "lattice error" in proc.stdout and "covered" in proc.stdout  # the report's table was printed


def test_the_report_draws_its_figures(default_run):
    _, run_dir, _ = default_run
    pngs = {p.name for p in (run_dir / "report").glob("*.png")}
    assert len(pngs) >= 8, pngs
    assert all((run_dir / "report" / name).stat().st_size > 10_000 for name in pngs)


def test_every_target_keeps_a_close_robot_and_no_robot_touches_one(default_run):
    """issue 10: once a target came within some robot's sensing boundary it stays within one, its
    nearest robot stays close from 15 s after that, and no robot touches a target (world_sim's
    counters, every substep). Before issue 10: red's nearest robot at p95 2.4 m, 2 contacts."""
    _, _, report = default_run
    for target in report["tracking"]["targets"]:
        assert target["acquired_s"] is not None, target
        assert target["kept_after_acquired"] >= 0.95, target
        assert target["nearest_robot_after_acquired"]["p95"] <= NEAREST_P95_M, target
    assert report["safety"]["world_contacts"]["robot_target"] == 0, report["safety"]
    assert report["safety"]["min_clearance"]["robot_target"] > 0.03, report["safety"]  # the 0.05 m standoff


#: each target's nearest robot at p95 (m), from 15 s after acquisition: issue 10's 1.5 (1.5 d_u); measured on
#: this run (seed 1) with the pull at 0.75 m within 0.8 m: red 1.353, blue 1.279 m (docs/algorithms.md C.5)
NEAREST_P95_M = 1.5

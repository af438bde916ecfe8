"""The lockstep barrier never waits on a healthy robot, even on a loaded machine (issue 9).

Nine robots (config/three_targets.yaml, seed 1: one process each) and world_sim through
``swarm_launch`` with the scenario's own 2 s lockstep_timeout, beside a CPU hog (a busy loop at
normal priority, and the other pytest-xdist worker's tests): the run must have zero late robot-ticks
and the ground truth of an unloaded run of the same seed (world_sim's sha256 of every tick's
poses). Before the Fast DDS profile and base_driver's join (docs/dependency-costs.md), 9 robots under
load lost ticks to the timeout, and a late tick changes the run.

The unloaded run is the floor's (bench/floor.py: no processes, no DDS, no timing at all): for this
scenario, seed and length test_floor_matches_graph shows it equal to an unloaded ``swarm_launch`` run,
bit for bit, on the very same floor run (test/floor_once.py steps it once a session for both). An
unloaded graph run of its own here cost as much again as the loaded one. 100 ticks:
issue 9's 9-robot run lost 5 % of robot_0's ticks under load, so a barrier that still waited on a
healthy robot would show in 100 ticks of 9 robots; one hog, not one per core: it loads the cores the
9 robots share, and every hog burns a core for the whole run.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys

import pytest
from floor_once import floor_report_once
from rosproc import executable

pytestmark = [pytest.mark.timeout(1200)]

#: test_floor_matches_graph's three_targets run: the same scenario, seed and length
SCENARIO, SEED, DURATION = "three_targets", 1, 5.0
HOG = "while True: pass"


def test_nine_robots_beside_a_cpu_hog_miss_no_tick_and_keep_the_ground_truth(tmp_path, tmp_path_factory, ros_env):
    hog = subprocess.Popen([sys.executable, "-c", HOG], start_new_session=True)
    try:
        argv = [executable("swarm_launch"), "--scenario", SCENARIO, "--seed", str(SEED), "--duration", str(DURATION)]
        argv += ["--log-dir", str(tmp_path), "--quiet", "--set", "lockstep_timeout=2.0"]  # the scenario's own
        proc = subprocess.run(argv, env=ros_env, capture_output=True, text=True, timeout=900)
    finally:
        os.killpg(hog.pid, signal.SIGKILL)
        hog.wait()
    assert proc.returncode == 0, f"swarm_launch exit {proc.returncode}\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"
    loaded = json.loads((tmp_path / "summary.json").read_text())
    ticks = int(DURATION * 20)
    assert loaded["ticks"] == ticks and len(loaded["robots"]) == 9
    late = {r["name"]: r["late_ticks"] for r in loaded["robots"] if r["late_ticks"]}
    assert not late, f"late robot-ticks {late}"
    assert all(r["commands"] == ticks for r in loaded["robots"])
    # test/floor_once.py: the floor run of these ticks is stepped once a session (test_floor_matches_graph's too)
    _, unloaded = floor_report_once(tmp_path_factory, SCENARIO, {"seed": SEED, "duration": DURATION}, ticks)
    assert loaded["ground_truth_sha256"] == unloaded["ground_truth_sha256"]

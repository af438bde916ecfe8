"""The lockstep barrier never waits on a healthy robot, even on a loaded machine (issue 9).

Nine robots (one process each) and world_sim with the scenario's own 2 s lockstep_timeout, once
on the machine as it is and once with two CPU hogs beside them (a busy loop per core): both runs
must have zero late robot-ticks and the same ground truth (world_sim's sha256 of every tick's
poses). Before the Fast DDS profile and base_driver's join (docs/dependency-costs.md), 9 robots
under load lost ticks to the timeout, and a late tick changes the run.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys

import pytest
from swarm_run import run_swarm

pytestmark = [pytest.mark.timeout(1800)]

ROBOTS, SEED, DURATION = 9, 4242, 5.0
HOG = "while True: pass"


def run(tmp_path, env, name):
    out = tmp_path / name
    out.mkdir()
    params = ["-p", f"duration:={DURATION}", "-p", f"seed:={SEED}", "-p", "targets.count:=3"]
    # the scenario's own timeout, after run_swarm's generous one: the later -p wins
    return run_swarm(out, env, ROBOTS, params + ["-p", "lockstep_timeout:=2.0"], timeout=900.0)


def test_nine_robots_beside_cpu_hogs_miss_no_tick_and_keep_the_ground_truth(tmp_path, ros_env):
    quiet = run(tmp_path, ros_env, "quiet")
    hogs = [subprocess.Popen([sys.executable, "-c", HOG], start_new_session=True) for _ in range(os.cpu_count() or 2)]
    try:
        loaded = run(tmp_path, ros_env, "loaded")
    finally:
        for hog in hogs:
            os.killpg(hog.pid, signal.SIGKILL)
            hog.wait()
    for summary in (quiet, loaded):
        assert summary["ticks"] == int(DURATION * 20)
        late = {r["name"]: r["late_ticks"] for r in summary["robots"] if r["late_ticks"]}
        assert not late, f"late robot-ticks {late}"
        assert all(r["commands"] == summary["ticks"] for r in summary["robots"])
    assert loaded["ground_truth_sha256"] == quiet["ground_truth_sha256"]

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
"""

from __future__ import annotations

import sys
from pathlib import Path

import pytest
from swarm_run import run_swarm

from swarm_tracking.core.scenario import load_scenario

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))
from floor import run_floor  # noqa: E402

pytestmark = [pytest.mark.timeout(900)]

ROBOTS, SEED, DURATION = 7, 1, 1.0


def test_the_floor_reproduces_the_graphs_lockstep_ground_truth(tmp_path, ros_env):
    ticks = int(round(DURATION * 20))
    summary = run_swarm(
        tmp_path, ros_env, ROBOTS, ["-p", f"duration:={DURATION}", "-p", f"seed:={SEED}"], timeout=600.0
    )
    assert summary["ticks"] == ticks
    late = {r["name"]: r["late_ticks"] for r in summary["robots"] if r["late_ticks"]}
    assert not late, f"late ticks {late}: a late tick makes the graph's run depend on timing"
    floor = run_floor(load_scenario("default", {"robots.count": ROBOTS, "seed": SEED}), ticks)
    assert floor["ground_truth_sha256"] == summary["ground_truth_sha256"]

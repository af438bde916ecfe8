"""End-to-end: the swarm behaves as the paper says. The triangle runs on the graph (world_sim + robot
processes in lockstep, real DDS); the slow-target run on the floor (bench/floor.py: the same world and
the same eight nodes' core work for 7 robots in one process), judged by world_sim's summary of it
(bench/floor_report.py writes it in world_sim's shape). The floor stands for the graph: it is bit for bit
the lockstep graph, which test_floor_matches_graph shows on the default scenario (7 robots) and on
three_targets (targets moving on lines, as one_slow_target's); one_slow_target differs from the default
scenario only in the world (its placement box and one target's line), none of the robots' parameters.
The graph's 30 s run of 7 robots cost 2-3 core-minutes; the floor's about half of one."""

from __future__ import annotations

import itertools
import sys
from pathlib import Path

import numpy as np
import pytest
from swarm_run import run_swarm

from swarm_tracking.core.scenario import load_scenario
from swarm_tracking.core.world import World

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))
from floor_report import floor_run  # noqa: E402

# 6 simulated seconds of 3 robots on the graph and 30 of 7 on the floor: a wall minute or two idle, more loaded
pytestmark = [pytest.mark.timeout(1500)]

#: simulated s of the triangle run: seed 3's triangle is within 2.4 % of d_u at 3 s and within 1 %
#: from 4 s to 30 s (recorded run, /world/robots per tick), so 6 s leave it 2 s to hold below the 5 %
#: asserted (it was 10 s: 7 s to hold, two thirds more ticking for the same verdict)
TRIANGLE_DURATION = 6.0
#: simulated s of the slow-target run: every figure asserted below is flat from about 18 s on
#: (a recorded 60 s run of seed 2, /world/robots and /world/targets per tick: from 18 s to 60 s
#: the nearest robot stays 0.84-0.88 m from the target, the centroid 2.25-2.35 m, the mean
#: distance 0.66-0.69 of its start, the largest nearest-neighbour distance 1.00-1.09 m), so
#: 30 s gives the verdict of 60 s
SLOW_TARGET_DURATION = 30.0


def side_errors(poses: np.ndarray, d_u: float) -> np.ndarray:
    sides = [np.linalg.norm(poses[a, :2] - poses[b, :2]) for a, b in itertools.combinations(range(len(poses)), 2)]
    return np.abs(np.array(sides) - d_u) / d_u


def test_three_robots_form_an_equilateral_triangle_without_collisions(tmp_path, ros_env):
    """The three robots in one ``robot`` process (``--isolation group:3``'s layout): the lattice is the
    chain's, whatever the layout (test_launch: the same trajectories in every layout), and two robot
    processes fewer are two start-ups (imports, DDS discovery) fewer."""
    params = ["-p", f"duration:={TRIANGLE_DURATION}", "-p", "seed:=3", "-p", "targets.count:=0"]
    params += ["-p", "startup_timeout:=300.0"]  # one process brings up 24 nodes one after the other
    summary = run_swarm(tmp_path, ros_env, 3, params, robots_per_process=3)
    poses = np.array([r["final_pose"] for r in summary["robots"]])
    ticks = int(TRIANGLE_DURATION * 20)
    assert summary["ticks"] == ticks
    assert all(r["late_ticks"] == 0 and r["commands"] == ticks for r in summary["robots"])
    errors = side_errors(poses, 1.0)
    assert errors.max() < 0.05, f"side errors {errors} of the final triangle {poses.tolist()}"
    assert summary["min_clearance"]["robot_robot"] > 0.0
    assert all(sum(r["contacts"].values()) == 0 for r in summary["robots"])


def test_seven_robots_track_a_slow_target_closely_without_touching_it(tmp_path):
    """docs/algorithms.md C, D; issue 10: the front robots are drawn to the target, the others keep
    the lattice with them, and every tracking robot's translation carries eq. 2's v_p_hat, so the
    lattice moves with the target instead of trailing it. The goal standoff keeps every robot
    surface 0.05 m off the target's. Start: the target 3.5 m on average from the robots. On the
    floor (module docstring)."""
    scenario = load_scenario("one_slow_target", {"seed": 2, "targets.count": 1, "duration": SLOW_TARGET_DURATION})
    _, summary = floor_run(scenario, int(round(SLOW_TARGET_DURATION * scenario.tick_rate)), tmp_path)
    assert summary["ticks"] == int(SLOW_TARGET_DURATION * 20) and len(summary["robots"]) == 7
    start_xy = World.from_scenario(scenario).position
    target_start = np.array(scenario.targets[0].trajectory["start"])
    poses = np.array([r["final_pose"] for r in summary["robots"]])[:, :2]
    target_xy = np.array(summary["targets"][0]["final_position"])
    distances = np.linalg.norm(poses - target_xy, axis=1)
    start_distances = np.linalg.norm(start_xy - target_start, axis=1)
    d_u = scenario.swarm.d_u
    # tracking error: the nearest robot within d_u of the target; the swarm's centroid within 2.5 d_u
    # (measured 2.05 m with the defaults of 2026-12-24, the nearest robot 0.83 m: bench/floor_sweep.py
    # one_slow_target:2@600; 1.88 m with issue 10's first controller, 2.14 m with the pull at 0.75 m within 0.8 m,
    # the nearest robot then 0.98 m; the lattice trails a moving target; with the pull at 1.0 m and the gain 1 it
    # tore: 3.15 m)
    assert distances.min() < d_u, f"nobody keeps up with the target: {distances}"
    centroid = np.linalg.norm(poses.mean(axis=0) - target_xy)
    assert centroid < 2.5 * d_u, f"the swarm's centroid is {centroid:.2f} m from the target"
    # the swarm closes in: measured 0.61 of the start with the defaults of 2026-12-24 (0.68, 3.51 -> 2.40 m, seed 2,
    # 30 s, with issue 10's first controller; 0.63 with the pull at 0.75 m within 0.8 m) since 2026-12-18's
    # dependency versions (constraints.txt; the 0.6 bound was set on the numerics before them, at 60 s)
    assert distances.mean() < 0.7 * start_distances.mean(), (
        f"{start_distances.mean():.2f} m -> {distances.mean():.2f} m"
    )
    # standoff: nobody touches the target (world_sim counts every substep), and the closest surface gap
    # stays near the 0.05 m standoff the goals keep (the robot dynamics may undershoot it a little)
    assert all(r["contacts"]["target"] == 0 for r in summary["robots"]), [r["contacts"] for r in summary["robots"]]
    assert summary["min_clearance"]["robot_target"] > STANDOFF_FLOOR, summary["min_clearance"]
    nearest_neighbour = [np.delete(np.linalg.norm(poses - p, axis=1), i).min() for i, p in enumerate(poses)]
    assert max(nearest_neighbour) < 1.25, f"a robot lost the lattice: nearest neighbours {nearest_neighbour}"
    assert summary["min_clearance"]["robot_robot"] > 0.0
    assert all(r["contacts"]["robot"] == 0 for r in summary["robots"])


#: the smallest robot-target surface gap accepted (m): the 0.05 m standoff less what the dynamics undershoot
STANDOFF_FLOOR = 0.03

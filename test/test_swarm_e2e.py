"""End-to-end: world_sim + robot processes in lockstep; the swarm behaves as the paper says."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from swarm_run import run_swarm

pytestmark = pytest.mark.e2e


def side_errors(poses: np.ndarray, d_u: float) -> np.ndarray:
    sides = [np.linalg.norm(poses[a, :2] - poses[b, :2]) for a, b in itertools.combinations(range(len(poses)), 2)]
    return np.abs(np.array(sides) - d_u) / d_u


def test_three_robots_form_an_equilateral_triangle_without_collisions(tmp_path, ros_env):
    summary = run_swarm(tmp_path, ros_env, 3, ["-p", "duration:=60.0", "-p", "seed:=3", "-p", "targets.count:=0"])
    poses = np.array([r["final_pose"] for r in summary["robots"]])
    assert summary["ticks"] == 1200
    assert all(r["late_ticks"] == 0 and r["commands"] == 1200 for r in summary["robots"])
    errors = side_errors(poses, 1.0)
    assert errors.max() < 0.05, f"side errors {errors} of the final triangle {poses.tolist()}"
    assert summary["min_clearance"]["robot_robot"] > 0.0
    assert all(sum(r["contacts"].values()) == 0 for r in summary["robots"])


def test_seven_robots_gather_around_a_slow_target(tmp_path, ros_env):
    target = ["-p", "targets.count:=1"]
    summary = run_swarm(tmp_path, ros_env, 7, ["-p", "duration:=60.0", "-p", "seed:=2", "-p", "scenario:=one_slow_target", *target])
    poses = np.array([r["final_pose"] for r in summary["robots"]])
    target_xy = np.array(summary["targets"][0]["final_position"])
    distances = np.linalg.norm(poses[:, :2] - target_xy, axis=1)
    assert np.linalg.norm(poses[:, :2].mean(axis=0) - target_xy) < 1.0, f"centroid far from the target: {distances}"
    assert distances.max() < 2.5, f"robot distances to the target {distances}"
    assert summary["min_clearance"]["robot_robot"] > 0.0

"""End-to-end: world_sim + robot processes in lockstep; the swarm behaves as the paper says."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from swarm_run import run_swarm

# 60 simulated seconds of 7 robots take 2-5 wall minutes on 2 cores, more when loaded
pytestmark = [pytest.mark.timeout(1500)]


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

"""Lockstep is a pure function of scenario and seed (hard rule): a short run of world_sim and three
robot processes, real DDS, must reproduce the recorded ground truth.

world_sim hashes its ground-truth stream (robot poses then target poses of every tick, float64
bytes, sha256) into its summary. GROUND_TRUTH_SHA256 was first recorded on main before the speed
work of issue 9 (d122df1: d873b6cf...), which left it unchanged; issue 10 changed behaviour on
purpose (the world's per-robot wheel mismatch on by default, eq. 2's translation feed-forward, the
target standoff, s1/s2 among robots bound for the same target) and recorded it anew. On
2026-12-18 the recorded d6a772b4... no longer came out of a fresh setup of unchanged main
(288b9f61..., deterministic, three developers; not numpy 2.4.5 vs 2.4.6 nor OpenCV 5.0 vs 5.1, so
another unpinned dependency or this machine's CPU, AMD EPYC without AVX-512): constraints.txt now
pins every dependency and the constant is today's. The NEKF's closed-form Jacobians (equal to
autograd to 1e-15) leave this 3 s run's ground truth unchanged. Issue 10's target pull 0.75 m fading within
0.8 m (was 0.5 m within 0.6 m) changed it on purpose (288b9f61... -> 1a67b548..., bench/floor.py --robots 3
--ticks 60 --seed 5, whose digest is world_sim's). A change
that is meant to change behaviour (physics, controllers, sensor models, the scenario) must update
the constant on purpose and say so in its commit; a speed change must leave it alone.
The partly-occluded flag of issue 10 (observation -> nekf_estimator, occluded_measurement default gate) left it
unchanged (and the 7-robot, 10 s, seed 1 floor digest eff6b979...; with occluded_measurement coast that one
becomes a64a6ef9..., this 3 s run stays the same). numpy picks its SIMD kernels at run time: on a CPU with
AVX-512 (found 2026-12-23, AMD EPYC with avx512f/bw/vl/ifma/vbmi) the same code and pinned versions give
b3e236ea... for this run; NPY_DISABLE_CPU_FEATURES="X86_V4 AVX512_ICL" in the environment gives the recorded
constant back (bench/floor.py --robots 3 --ticks 60 --seed 5), and test/conftest.py sets it for the suite.
Issue 10's new defaults of 2026-12-24 (A(f_max) 60 deg, the feed-forward gate 0.07 m/s, position gain 2.2,
the pull 1.0 m, the tangent standoff path; docs/algorithms.md C.5 "The defaults") changed it on purpose
(1a67b548... -> b1bca602...), and so did the two added to them the same day (the initial survey, the split
margin 1.2 m): b1bca602... -> c1a343f7.... The guard of 2026-12-24 evening left it unchanged. The target
assignment of the same night (docs/algorithms.md C.6: each robot follows the target a nearest-pair
assignment over it and its neighbours gives it, remembered when out of view; the push weighted by the
squared penetration) changed it on purpose: c1a343f7... -> f47b28b7....
"""

from __future__ import annotations

import pytest
from swarm_run import run_swarm

pytestmark = [pytest.mark.timeout(600)]

ROBOTS, SEED, DURATION = 3, 5, 3.0

#: sha256 of the ground truth of 3 robots, seed 5, 3 s (60 ticks) of the default scenario.
GROUND_TRUTH_SHA256 = "f47b28b7dcee82f4a0932e8073d7b547d9bf17a528fbc9847b33235380889ba8"


def test_short_lockstep_run_reproduces_the_recorded_ground_truth(tmp_path, ros_env):
    summary = run_swarm(
        tmp_path, ros_env, ROBOTS, ["-p", f"duration:={DURATION}", "-p", f"seed:={SEED}"], timeout=300.0
    )
    assert summary["ticks"] == int(DURATION * 20)
    late = {r["name"]: r["late_ticks"] for r in summary["robots"] if r["late_ticks"]}
    assert not late, f"late ticks {late}: a late tick makes the run depend on timing"
    # the digest covers the closed loop: every robot moved under its own commands
    assert all(r["distance_travelled"] > 0.01 and r["commands"] == summary["ticks"] for r in summary["robots"])
    assert summary["ground_truth_sha256"] == GROUND_TRUTH_SHA256

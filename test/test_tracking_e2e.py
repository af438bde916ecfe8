"""End-to-end on the floor (issue 10): a swarm facing targets that move apart splits and tracks every one of them.

config/three_targets.yaml: 9 robots start in the middle of the arena with three targets within their
sensing boundary, and the targets leave in three directions. What runs: 60 simulated seconds of seed 1
on the floor (bench/floor_report.py: the world and the 9 robots' eight nodes' core work stepped in one
process), judged by the report's own ground-truth metrics (swarm_tracking.report.compute,
docs/architecture.md §7), never by the controllers' own view. Why it stands for the graph: the floor is
bit for bit the lockstep graph, and test/test_floor_matches_graph.py shows it on this very scenario and
seed (a short ``swarm_launch --scenario three_targets --record --report`` run: the same ground-truth
digest as the floor's, and the same lattice, tracking and safety sections of the report). The whole run
through the launcher costs about 4 core-minutes (9 robot processes, world_sim, the recorder); the
floor about 1.

- the split: groups of their own (robots nearest to a target within d_max) that keep their targets;
- "once a target is within some robot's sensing boundary it stays within one" (>= 95 % of the ticks;
  seed 1 with the default split_margin 1.2 m; seeds 2, 3 and 4 hold it too, measured on the floor, and did not with
  the defaults before 2026-12-24, docs/algorithms.md C.5 "The defaults");
- tracking error: each kept target's nearest robot, from 15 s after acquisition, at p95;
- the standoff: no robot touches a target (world_sim's counters, every substep, the floor's the same
  World's), and the closest robot-target surface gap stays near the 0.05 m standoff;
- convergence: the lattice error (eq. 1 on ground truth) settles below 0.05 by 30 s (the issue's figure).
"""

from __future__ import annotations

import sys
from pathlib import Path

import pytest

from swarm_tracking.core.scenario import load_scenario

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "bench"))
from floor_report import floor_report  # noqa: E402

SCENARIO, SEED, DURATION = "three_targets", 1, 60.0
D_U = 1.0  # config/default.yaml swarm.d_u (three_targets.yaml keeps it)

# 60 simulated seconds of 9 robots on the floor: about 1 CPU minute, several wall minutes when loaded
pytestmark = [pytest.mark.timeout(1800)]


@pytest.fixture(scope="module")
def three_targets_run(tmp_path_factory):
    scenario = load_scenario(SCENARIO, {"seed": SEED})
    report, _ = floor_report(
        scenario, int(round(DURATION * scenario.tick_rate)), tmp_path_factory.mktemp("three_targets")
    )
    return report


def kept(target) -> bool:
    return target["acquired_s"] is not None and target["kept_after_acquired"] >= KEPT_FRACTION


def test_the_swarm_splits_into_groups_that_each_keep_their_target(three_targets_run):
    """Two groups at least, each with a target it kept from the start (measured, seed 1: red 3 robots, blue 2
    and green 4 at the end, each kept 100 % of the ticks; with the defaults before 2026-12-24 red 3 and
    green 2)."""
    targets = three_targets_run["tracking"]["targets"]
    assert len(targets) == 3 and all(t["acquired_s"] is not None for t in targets), targets
    groups = [t for t in targets if kept(t) and t["robots_assigned_final"] >= 1]
    assert len(groups) >= 2, targets


def test_every_target_once_within_a_sensing_boundary_stays_within_one(three_targets_run):
    """The split: the default swarm.split_margin 1.2 m with the initial survey (measured, seed 1: red, blue and
    green each kept 100 % of the ticks; with three_targets.yaml's 0.3 m of before 2026-12-24 also, without the
    margin blue 7 %)."""
    for target in three_targets_run["tracking"]["targets"]:
        assert kept(target), target


def test_each_kept_target_keeps_a_robot_close(three_targets_run):
    """Tracking error: from 15 s after acquisition, a kept target's nearest robot stays within 1.5 d_u
    95 % of the time (measured on the floor, seed 1, 2026-12-24 late: red 0.946 m, blue 0.897 m, green 0.839 m;
    0.932 / 0.933 / 0.837 m before the target assignment; with the defaults before
    2026-12-24, split_margin 0.3 m and the pull 0.75 m within 0.8 m, 0.92 / 0.92 / 0.97 m; with the pull 0.5 m within
    0.6 m 0.87 / 0.87 / 0.88 m; without the margin red 1.47 m, green 1.15 m, blue not kept)."""
    for target in three_targets_run["tracking"]["targets"]:
        if kept(target):
            assert target["nearest_robot_after_acquired"]["p95"] <= NEAREST_P95_M, target


def test_no_robot_touches_a_target_and_the_standoff_holds(three_targets_run):
    """world_sim's counters (every substep): no robot-target or robot-robot contact; the closest robot-target
    surface gap stays above the standoff less what the dynamics undershoot (measured, seed 1: 0 contacts of
    either kind, closest gap 0.27 m; with the defaults before 2026-12-24, split_margin 0.3 m, 0.21 m with the
    pull 0.75 m within 0.8 m, 0.50 m with 0.5 m within 0.6 m; 0.24 m without the margin)."""
    safety = three_targets_run["safety"]
    assert safety["world_contacts"]["robot_target"] == 0, safety
    assert safety["world_contacts"]["robot_robot"] == 0, safety
    assert safety["min_clearance"]["robot_target"] > STANDOFF_FLOOR_M, safety


def test_the_lattice_converges(three_targets_run):
    """Measured 10.40 s on the floor (seed 1, 2026-12-24 late; 8.40 s before the target assignment; 27.85 s
    without the initial survey and the margin 1.2 m). With the defaults
    before 2026-12-24 (A(f_max) the half disc, no feed-forward gate, gain 1, the pull 0.75 m, split_margin 0.3 m)
    it never did: the error ended at mean 0.26, each group trailing its front robot in a string
    (docs/algorithms.md C.5 "The defaults")."""
    lattice = three_targets_run["lattice"]
    assert lattice["converged"] and lattice["convergence_time"] <= CONVERGED_BY_S, lattice


#: fraction of the ticks after acquisition with the target within some robot's d_max (issue 10: "stays")
KEPT_FRACTION = 0.95
#: a target's nearest robot at p95 (m), from 15 s after acquisition (issue 10: 1.5 d_u)
NEAREST_P95_M = 1.5 * D_U
#: smallest robot-target surface gap accepted (m): the 0.05 m standoff less what the dynamics undershoot
STANDOFF_FLOOR_M = 0.03
#: the lattice converged (mean error < 0.05 to the end) by this time (s; issue 10: 30 s in the default scenario)
CONVERGED_BY_S = 30.0

"""The tracking section: target assignment, coverage, centroid distances (docs/architecture.md §7)."""

from __future__ import annotations

import numpy as np

from swarm_tracking.report import metrics as m
from swarm_tracking.report.derived import Derived
from swarm_tracking.report.load import Run
from swarm_tracking.report.sections.common import robot_topics

#: s after a target first came within d_max of a robot before its nearest robot is judged (issue 10)
ACQUIRED_SETTLE = 15.0


def tracking(
    run: Run, t: np.ndarray, xy: np.ndarray, gxy: np.ndarray, sv: dict, names: list[str], d: Derived, skipped: list[str]
) -> dict | None:
    """``report["tracking"]`` from robots ``xy`` (T, N, 2) and targets ``gxy`` (T, M, 2); fills the
    target series of ``d``. None (said in ``skipped``) without targets."""
    M = run.target_count
    if not M:
        skipped.append("tracking: no targets in /world/targets")
        return None
    assign = m.target_assignment(xy, gxy, sv["d_max"])
    cdist, ccount = m.centroid_distances(xy, gxy, assign)
    cover = m.coverage(xy, gxy, sv["d_max"])
    d.centroid_distance = cdist
    d.nearest_robot_distance = m.nearest_robot_distance(xy, gxy)
    window = (t >= d.window_start) if d.window_start is not None else np.ones(len(t), bool)
    targets = []
    for j in range(M):
        # issue 10: from ACQUIRED_SETTLE s after the target first came within d_max of a robot
        seen = np.nonzero(d.nearest_robot_distance[:, j] <= sv["d_max"])[0]
        acquired = float(t[seen[0]]) if len(seen) else None
        after = t >= acquired + ACQUIRED_SETTLE if acquired is not None else np.zeros(len(t), bool)
        kept = t >= acquired if acquired is not None else np.zeros(len(t), bool)
        targets.append(
            {
                "acquired_s": acquired,
                "nearest_robot_after_acquired": m.window_stats(d.nearest_robot_distance[after, j]),
                "kept_after_acquired": m.fraction(cover[kept, j]) if kept.any() else None,
                "index": j,
                "appearance": names[j],
                "coverage": m.fraction(cover[:, j]),
                "coverage_after": m.fraction(cover[window, j]),
                "centroid_distance": m.window_stats(cdist[:, j]),
                "centroid_distance_final": m.finite_or_none(cdist[-1, j]),
                "robots_assigned_mean": float(ccount[:, j].mean()),
                "robots_assigned_final": int(ccount[-1, j]),
            }
        )
    out = {
        "assignment": "nearest target within d_max, from ground truth",
        "targets": targets,
        "coverage_min": min(x["coverage"] for x in targets),
        "coverage_after_min": min(
            (x["coverage_after"] for x in targets if x["coverage_after"] is not None), default=None
        ),
    }
    declared = declared_assignment_agreement(run, assign, names)
    if declared is not None:
        out["declared_agreement"] = declared
        # the same against C.6's assignment (the default target_choice since 2026-12-24 night), with no
        # sensing boundary: the cameras see targets beyond d_max, and the assignment remembers them. The
        # default run of seed 1 (2026-12-24 late): 76.3 % against the nearest target within d_max, 93.0 % here
        paired = m.pair_assignment(xy, gxy)
        out["declared_agreement_assignment"] = declared_assignment_agreement(run, paired, names)

    return out


def declared_assignment_agreement(run: Run, assign: np.ndarray, names: list[str]) -> float | None:
    """Fraction of robot-ticks where the target a robot declares (tracking/target's class id,
    -1 none) is the ground-truth assignment (-1 none). Needs the appearance -> class-id table of
    core.appearance (shared with world_sim, not a controller)."""
    from swarm_tracking.core.appearance import TARGET_APPEARANCES

    class_of = np.array([TARGET_APPEARANCES.get(n, (-2,))[0] for n in names] + [-1])
    truth_ns = run.truth_ns
    hits = total = 0
    for i in range(run.robot_count):
        s = robot_topics(run, i).get("tracking/target")
        if s is None or not len(s):
            continue
        ia, ib = m.match_stamps(truth_ns, s.stamp)
        declared = np.round(s["point"][ib, 2]).astype(int)
        expected = class_of[assign[ia, i]]  # index -1 -> the appended -1
        hits += int((declared == expected).sum())
        total += len(ib)
    return hits / total if total else None

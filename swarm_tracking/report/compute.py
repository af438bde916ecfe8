"""From a loaded bag (:class:`load.Run`) and its scenario to the report: every metric of
docs/architecture.md §7 the bag supports, as a JSON-ready dict, plus the derived time series the plots draw.

What a bag lacks is skipped and said (``report["skipped"]``), never guessed.

Keys other parts rely on (the launcher's end-to-end test), all also flat in ``report["summary"]``
(:func:`headline`: ``lattice_converged``, ``lattice_p95_after``, ``lattice_p95_after_max_per_tick``,
``collisions``, ``target_coverage_min``, ...):
- ``report["lattice"]["after"]["p95"]``: 95th percentile of the robots' lattice errors pooled
  over the ticks after convergence (or after the settling time when it never converged,
  ``report["lattice"]["window"]`` says which); ``["after"]["p95_max"]`` the largest per-tick p95
  in that window ("stays below");
- ``report["lattice"]["converged"]``: whether the per-tick mean fell below 0.05 and stayed there;
- ``report["safety"]["collisions"]``: number of robot-robot and robot-wall contacts (clearance < 0)
  begun (robot-target contacts apart, ``["target_contacts"]``);
- ``report["tracking"]["targets"][j]["coverage"]``: fraction of ticks target j lies within d_max
  of at least one robot.
"""

from __future__ import annotations

import numpy as np

from swarm_tracking.core.scenario import Scenario
from swarm_tracking.report import metrics as m
from swarm_tracking.report.derived import Derived
from swarm_tracking.report.load import Run
from swarm_tracking.report.rundir import scenario_for
from swarm_tracking.report.sections.common import robot_topics
from swarm_tracking.report.sections.compute import compute_metrics
from swarm_tracking.report.sections.estimation import estimation
from swarm_tracking.report.sections.faults import faults_section
from swarm_tracking.report.sections.lattice import lattice
from swarm_tracking.report.sections.recorder import left_out_summary
from swarm_tracking.report.sections.safety import safety
from swarm_tracking.report.sections.servo import servo
from swarm_tracking.report.sections.tracking import ACQUIRED_SETTLE, tracking

__all__ = ["ACQUIRED_SETTLE", "Derived", "compute", "headline", "left_out_summary", "scenario_for", "scenario_values"]


def scenario_values(scenario: Scenario) -> dict:
    """The scenario figures the metrics need."""
    return {
        "arena": (float(scenario.arena.width), float(scenario.arena.height)),
        "robot_radius": float(scenario.robot.radius),
        "target_radius": [float(t.radius) for t in scenario.targets],
        "target_names": [str(t.appearance) for t in scenario.targets],
        "d_max": float(scenario.ir.d_max),
        "d_u": float(scenario.swarm.d_u),
        "tick_rate": float(scenario.tick_rate),
    }


def compute(run: Run, scenario: Scenario, scenario_source: str, settle: float | None = None) -> tuple[dict, Derived]:
    """The report dict and the derived series. ``settle``: seconds after which the lattice is
    judged when it never converges (default: half the recorded duration)."""
    sv = scenario_values(scenario)
    skipped: list[str] = []
    d = Derived()
    t = run.truth_t
    d.t = t
    N, M = run.robot_count, run.target_count
    report: dict = {
        "bag": str(run.path),
        "files": [p.name for p in run.files],
        "scenario": {
            "name": scenario.name,
            "source": scenario_source,
            "d_u": sv["d_u"],
            "d_max": sv["d_max"],
            "robot_radius": sv["robot_radius"],
            "arena": list(sv["arena"]),
            "tick_rate": sv["tick_rate"],
        },
        "recorder": run.recorder_metadata,
        "left_out": left_out_summary(run),
        "run": {
            "ticks": int(len(t)),
            "sim_time": float(t[-1] - t[0]) if len(t) else 0.0,
            "robots": N,
            "targets": M,
            "truncated": run.truncated,
        },
        "notes": list(run.notes),
        "topics": {k: v["count"] for k, v in sorted(run.topics.items())},
        "dropped": {k: dict(v) for k, v in sorted(run.dropped.items())},
        "skipped": skipped,
    }
    if M and len(sv["target_radius"]) != M:
        run.notes.append(
            f"the bag has {M} targets, the scenario {len(sv['target_radius'])}: target radii "
            f"{'padded with the last' if sv['target_radius'] else 'taken as 0.15 m'}"
        )
        radii = (sv["target_radius"] or [0.15]) + [(sv["target_radius"] or [0.15])[-1]] * M
        sv["target_radius"] = radii[:M]
        report["notes"] = list(run.notes)
    names = (sv["target_names"] + [f"target {j}" for j in range(M)])[:M] if M else []
    if not len(t) or N == 0:
        skipped.append("lattice, tracking, safety, estimation, servo: no ground truth (/world/robots) in the bag")
        report["faults"] = faults_section(run, scenario, sv, d)
        report["compute"] = compute_metrics(run, skipped)
        report["summary"] = headline(report)
        return report, d
    xy = run.robots[..., :2]
    gxy = run.targets[..., :2]

    lat = lattice(t, xy, sv, settle, d, skipped)
    if lat is not None:
        report["lattice"] = lat
    report["faults"] = faults_section(run, scenario, sv, d)
    run.notes.extend(report["faults"].get("problems", []))
    trk = tracking(run, t, xy, gxy, sv, names, d, skipped)
    if trk is not None:
        report["tracking"] = trk
    report["safety"] = safety(run, xy, gxy, sv)

    # ---------------------------------------------------------------- per-robot series
    robot_series(run, d, skipped)
    report["estimation"] = estimation(run, skipped)
    report["servo"] = servo(run, d, skipped)
    report["compute"] = compute_metrics(run, skipped)
    report["notes"] = list(run.notes)
    report["summary"] = headline(report)
    return report, d


def headline(report: dict) -> dict:
    """The figures a run is judged by, flat (None where the bag cannot tell): what the
    end-to-end test asserts on (lattice p95 after convergence, collisions, coverage)."""
    lat, tr, sf = report.get("lattice") or {}, report.get("tracking") or {}, report.get("safety") or {}
    after = lat.get("after") or {}
    return {
        "lattice_converged": lat.get("converged"),
        "lattice_convergence_time_s": lat.get("convergence_time"),
        "lattice_window": lat.get("window"),
        "lattice_p95_after": after.get("p95"),
        "lattice_p95_after_max_per_tick": after.get("p95_max"),
        "lattice_mean_after": after.get("mean"),
        "collisions": sf.get("collisions"),
        "min_clearance_robot_robot_m": (sf.get("min_clearance") or {}).get("robot_robot"),
        "min_clearance_robot_wall_m": (sf.get("min_clearance") or {}).get("robot_wall"),
        "target_coverage_min": tr.get("coverage_min"),
        "target_coverage": [t["coverage"] for t in tr.get("targets", [])],
        "target_nearest_p95_after_acquired": [
            t["nearest_robot_after_acquired"]["p95"]
            for t in tr.get("targets", [])
            if "nearest_robot_after_acquired" in t
        ],
        "target_contacts": sf.get("target_contacts"),
        "target_coverage_after_min": tr.get("coverage_after_min"),
        "fault_recovery_s": [e["recovery_s"] for e in (report.get("faults") or {}).get("events", [])],
    }


def robot_series(run: Run, d: Derived, skipped: list[str]) -> None:
    t, N = run.truth_t, run.robot_count
    have_neighbours = any("tracking/neighbors" in robot_topics(run, i) for i in range(N))
    if have_neighbours:
        d.neighbour_source = "tracking/neighbors (s1 as the robot chose it; virtual points left out)"
        for i in range(N):
            s = robot_topics(run, i).get("tracking/neighbors")
            if s is None or not len(s):
                continue
            dist = np.full(len(s), np.nan)
            for k, poses in enumerate(s["poses"]):
                poses = np.asarray(poses, float).reshape(-1, 4)
                if len(poses) and poses[0, 2] < 0.5:  # z = 1 marks s1 as the virtual point
                    dist[k] = float(np.hypot(poses[0, 0], poses[0, 1]))
            d.neighbour_distance[i] = (s.t, dist)
    elif N >= 2:
        d.neighbour_source = "ground truth: nearest robot (tracking/neighbors not recorded)"
        xy = run.robots[..., :2]
        for i in range(N):  # the nearest other robot (one not in the world yet, NaN, left out)
            others = np.delete(xy, i, axis=1)
            d.neighbour_distance[i] = (t, m.nearest_robot_distance(others, xy[:, i : i + 1])[:, 0])
    for i in range(N):
        topics = robot_topics(run, i)
        state, command = topics.get("wheels/state"), topics.get("wheels/command")
        if state is not None and len(state) and state["effort"].shape[-1] == 3:
            d.torques[i] = (state.t, state["effort"])
            d.torque_source = "applied (wheels/state effort)"
        elif command is not None and len(command) and command["effort"].shape[-1] == 3:
            d.torques[i] = (command.t, command["effort"])
            d.torque_source = "commanded (wheels/command effort)"
        if state is not None and len(state) and state["velocity"].shape[-1] == 3:
            d.wheel_speeds[i] = (state.t, state["velocity"])
    if not d.torques:
        skipped.append("wheel torques (Fig. 10): no wheels/state or wheels/command")
    if not d.wheel_speeds:
        skipped.append("wheel speeds (Fig. 13): no wheels/state")

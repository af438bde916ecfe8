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

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from swarm_tracking.report import metrics as m
from swarm_tracking.report.load import ROBOT_TOPIC, Run, Series


@dataclass
class Derived:
    """Time series for the plots (seconds, SI units), per robot index."""

    t: np.ndarray = field(default_factory=lambda: np.zeros(0))
    lattice_errors: np.ndarray | None = None  # (T, N)
    lattice_mean: np.ndarray | None = None
    lattice_p95: np.ndarray | None = None
    convergence_time: float | None = None
    window_start: float | None = None
    neighbour_distance: dict = field(default_factory=dict)  # i -> (t, d) ; source in neighbour_source
    neighbour_source: str = ""
    torques: dict = field(default_factory=dict)  # i -> (t, (K, 3)); source in torque_source
    torque_source: str = ""
    wheel_speeds: dict = field(default_factory=dict)  # i -> (t, (K, 3))
    desired: dict = field(default_factory=dict)  # i -> (t, (K, 3)) cmd_vel
    actual: dict = field(default_factory=dict)  # i -> (t, (T-1, 3)) body twist from ground truth
    velocity_error: dict = field(default_factory=dict)  # i -> (t, (K, 3)) actual - desired
    desired_path: dict = field(default_factory=dict)  # i -> (K, 2) world, integrated cmd_vel
    centroid_distance: np.ndarray | None = None  # (T, M)
    nearest_robot_distance: np.ndarray | None = None  # (T, M) centre distance from each target to its nearest robot


def scenario_values(scenario: dict) -> dict:
    """The scenario figures the metrics need."""
    return {
        "arena": (float(scenario["arena"]["width"]), float(scenario["arena"]["height"])),
        "robot_radius": float(scenario["robot"]["radius"]),
        "target_radius": [float(t["radius"]) for t in scenario.get("targets", [])],
        "target_names": [str(t.get("appearance", f"target {j}")) for j, t in enumerate(scenario.get("targets", []))],
        "d_max": float(scenario["ir"]["d_max"]),
        "d_u": float(scenario["swarm"]["d_u"]),
        "tick_rate": float(scenario["tick_rate"]),
    }


#: s after a target first came within d_max of a robot before its nearest robot is judged (issue 10)
ACQUIRED_SETTLE = 15.0


def compute(run: Run, scenario: dict, scenario_source: str, settle: float | None = None) -> tuple[dict, Derived]:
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
            "name": scenario.get("name"),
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
        report["compute"] = _compute_metrics(run, skipped)
        report["summary"] = headline(report)
        return report, d
    xy = run.robots[..., :2]
    gxy = run.targets[..., :2]

    # ---------------------------------------------------------------- lattice (eq. 1)
    if N >= 2:
        errors, counts = m.lattice_errors(xy, sv["d_u"], sv["d_max"])
        mean, p95 = m.per_tick_stats(errors)
        t_conv = m.convergence_time(t, mean)
        settle_at = float(t[0] + (t[-1] - t[0]) / 2) if settle is None else float(settle)
        window, label = m.settled_window(t, t_conv, settle_at)
        d.lattice_errors, d.lattice_mean, d.lattice_p95, d.convergence_time = errors, mean, p95, t_conv
        d.window_start = float(t[window][0]) if window.any() else None
        report["lattice"] = {
            "definition": "sqrt(D_i/3)/d_u, eq. (1); T_i = robot i, s1 = its nearest robot within d_max, s2 = "
            "the robot j within "
            "d_max minimising |r_s1 - r_j| + |r_j - r_i| (the paper's rule, on ground truth); "
            "one robot in range: |d - d_u|/d_u; none: isolated (left out)",
            "threshold": m.CONVERGENCE_THRESHOLD,
            "convergence_time": t_conv,
            "converged": t_conv is not None,
            "convergence_on": "per-tick mean over robots",
            "window": label,
            "window_start": d.window_start,
            "after": {
                **m.window_stats(errors[window]),
                "p95_max": m.window_stats(p95[window])["max"],
                "mean_of_means": m.window_stats(mean[window])["mean"],
            },
            "overall": m.window_stats(errors),
            "final": {"mean": m.finite_or_none(mean[-1]), "p95": m.finite_or_none(p95[-1])},
            "isolated_robot_ticks": int((counts == 0).sum()),
            "single_link_robot_ticks": int((counts == 1).sum()),
            "per_robot_after_mean": [m.window_stats(errors[window, i])["mean"] for i in range(N)],
        }
    else:
        skipped.append("lattice: fewer than two robots")

    # ---------------------------------------------------------------- tracking
    if M:
        assign = m.target_assignment(xy, gxy, sv["d_max"])
        cdist, ccount = m.centroid_distances(xy, gxy, assign)
        cover = m.coverage(xy, gxy, sv["d_max"])
        d.centroid_distance = cdist
        d.nearest_robot_distance = np.linalg.norm(xy[:, :, None] - gxy[:, None], axis=-1).min(axis=1)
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
        report["tracking"] = {
            "assignment": "nearest target within d_max, from ground truth",
            "targets": targets,
            "coverage_min": min(x["coverage"] for x in targets),
            "coverage_after_min": min(
                (x["coverage_after"] for x in targets if x["coverage_after"] is not None), default=None
            ),
        }
        declared = _declared_assignment_agreement(run, assign, names)
        if declared is not None:
            report["tracking"]["declared_agreement"] = declared
    else:
        skipped.append("tracking: no targets in /world/targets")

    # ---------------------------------------------------------------- safety
    cl = m.clearances(xy, gxy, sv["robot_radius"], sv["target_radius"][:M], sv["arena"])
    counts_by_kind = {k: m.collision_events(v) for k, v in cl.items()}
    report["safety"] = {
        "min_clearance": {k: m.min_or_none(v) for k, v in cl.items()},
        "collision_events": {k: v[0] for k, v in counts_by_kind.items()},
        "collision_ticks": {k: v[1] for k, v in counts_by_kind.items()},
        "collisions": int(counts_by_kind["robot_robot"][0] + counts_by_kind["robot_wall"][0]),
        "target_contacts": int(counts_by_kind["robot_target"][0]),
        "definition": f"clearance = surface gap (m) at the recorded ticks; a collision is a robot-robot or "
        "robot-wall contact "
        f"beginning (docs/architecture.md §7: clearance < 0; world_sim resolves overlaps, so a contact shows as "
        "clearance 0: "
        f"counted below {m.CONTACT_TOLERANCE:g} m); robot-target contacts are counted apart",
    }
    world = _world_contacts(run)
    if world is not None:
        report["safety"]["world_contacts"] = world

    # ---------------------------------------------------------------- per-robot series
    _robot_series(run, d, skipped)
    report["estimation"] = _estimation(run, skipped)
    report["servo"] = _servo(run, d, skipped)
    report["compute"] = _compute_metrics(run, skipped)
    report["notes"] = list(run.notes)
    report["summary"] = headline(report)
    return report, d


def _world_contacts(run: Run) -> dict | None:
    """world_sim's own contact counters (every substep, so also contacts begun and ended between
    two recorded ticks): from summary.json beside the bag, else the last /diagnostics total."""
    base = run.path if run.path.is_dir() else run.path.parent
    summary = _read_json(base / "summary.json")
    if isinstance(summary, dict) and summary.get("robots"):
        totals = {"robot_robot": 0, "robot_wall": 0, "robot_target": 0}
        for r in summary["robots"]:
            c = r.get("contacts") or {}
            totals["robot_robot"] += int(c.get("robot", 0))
            totals["robot_wall"] += int(c.get("wall", 0))
            totals["robot_target"] += int(c.get("target", 0))
        totals["robot_robot"] //= 2  # counted once per robot of the pair
        return {**totals, "source": "summary.json (world_sim)"}
    if run.diagnostics:
        last = run.diagnostics[-1][1]
        total = sum(
            int(kv.get("contacts", 0))
            for name, kv in last.items()
            if name.startswith("world_sim: ") and str(kv.get("contacts", "0")).isdigit()
        )
        return {"all_kinds": total, "source": "/diagnostics (world_sim, last report; all kinds)"}
    return None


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
    }


def left_out_summary(run: Run) -> dict:
    """What the recorder left out of the bag (its metadata record ``swarm_tracking`` or
    metadata.yaml's ``custom_data``): the image policy, per-topic counts of received but not
    written messages, also grouped by the topic relative to /robot_i, and the topics it never
    subscribed. ``known`` is False when the bag carries no such record (a bag not written by
    swarm_record, or one whose recorder was killed before finalising)."""
    rec = run.recorder_metadata
    if not rec:
        return {"known": False, "text": "not recorded in the bag (no swarm_tracking metadata record)"}
    per_topic = rec.get("left_out") if isinstance(rec.get("left_out"), dict) else {}
    per_topic = {str(k): int(v) for k, v in per_topic.items() if _number(v) is not None}
    grouped: dict[str, dict] = {}
    for topic, n in sorted(per_topic.items()):
        match = ROBOT_TOPIC.match(topic)
        key = f"/robot_*/{match.group(2)}" if match else topic
        g = grouped.setdefault(key, {"messages": 0, "topics": 0})
        g["messages"] += n
        g["topics"] += 1
    received = rec.get("received") if isinstance(rec.get("received"), dict) else {}
    total = _number(rec.get("left_out_total"))
    total = int(total) if total is not None else sum(per_topic.values())
    skipped_topics = rec.get("skipped_topics") or []
    parts = [
        f"{n['messages']} of {key}" + (f" ({n['topics']} topics)" if n["topics"] > 1 else "")
        for key, n in grouped.items()
    ]
    text = (
        f"images {rec.get('images', '?')}: left out {total} messages"
        + (": " + ", ".join(parts) if parts else "")
        + (f"; topics not subscribed: {skipped_topics}" if skipped_topics else "")
    )
    return {
        "known": True,
        "images": rec.get("images"),
        "total": total,
        "per_topic": per_topic,
        "grouped": grouped,
        "received_total": int(sum(v for v in received.values() if _number(v) is not None)) if received else None,
        "skipped_topics": skipped_topics,
        "text": text,
    }


def _robot(run: Run, i: int) -> dict[str, Series]:
    return run.robot.get(i, {})


def _declared_assignment_agreement(run: Run, assign: np.ndarray, names: list[str]) -> float | None:
    """Fraction of robot-ticks where the target a robot declares (tracking/target's class id,
    -1 none) is the ground-truth assignment (-1 none). Needs the appearance -> class-id table of
    core.appearance (shared with world_sim, not a controller)."""
    from swarm_tracking.core.appearance import TARGET_APPEARANCES

    class_of = np.array([TARGET_APPEARANCES.get(n, (-2,))[0] for n in names] + [-1])
    truth_ns = run.truth_ns
    hits = total = 0
    for i in range(run.robot_count):
        s = _robot(run, i).get("tracking/target")
        if s is None or not len(s):
            continue
        ia, ib = m.match_stamps(truth_ns, s.stamp)
        declared = np.round(s["point"][ib, 2]).astype(int)
        expected = class_of[assign[ia, i]]  # index -1 -> the appended -1
        hits += int((declared == expected).sum())
        total += len(ib)
    return hits / total if total else None


def _robot_series(run: Run, d: Derived, skipped: list[str]) -> None:
    t, N = run.truth_t, run.robot_count
    have_neighbours = any("tracking/neighbors" in _robot(run, i) for i in range(N))
    if have_neighbours:
        d.neighbour_source = "tracking/neighbors (s1 as the robot chose it; virtual points left out)"
        for i in range(N):
            s = _robot(run, i).get("tracking/neighbors")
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
        dist = np.linalg.norm(xy[:, :, None] - xy[:, None], axis=-1)
        for k in range(len(t)):
            np.fill_diagonal(dist[k], np.inf)
        for i in range(N):
            d.neighbour_distance[i] = (t, dist[:, i].min(axis=1))
    for i in range(N):
        topics = _robot(run, i)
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


def _estimation(run: Run, skipped: list[str]) -> dict:
    t, truth_ns = run.truth_t, run.truth_ns
    out: dict = {"odom": {}, "target": {}}
    pos_err_all, yaw_err_all, tv_all, tp_all = [], [], [], []
    targets_v = m.velocity(t, run.targets[..., :2]) if run.target_count else None
    start_is_t0 = len(truth_ns) and truth_ns[0] == 0
    for i in range(run.robot_count):
        topics = _robot(run, i)
        odom = topics.get("odom")
        if odom is not None and len(odom):
            origin = None
            if not start_is_t0:  # recording began after the start: anchor at the first odom message
                ia, ib = m.match_stamps(truth_ns, odom.stamp)
                if len(ia):
                    origin = m.compose(run.robots[ia[0], i], _inverse(odom["pose"][ib[0]]))  # world_T_odom
            pe, ye = m.odom_errors(truth_ns, run.robots[:, i], odom.stamp, odom["pose"], origin)
            pos_err_all.append(pe)
            yaw_err_all.append(ye)
            out["odom"][f"robot_{i}"] = {
                "position_rmse": m.rmse(pe),
                "yaw_rmse": m.rmse(ye),
                "final_position_error": m.finite_or_none(np.hypot(*pe[-1])) if len(pe) else None,
                "samples": int(len(pe)),
            }
        est = topics.get("tracking/target_estimate")
        if est is not None and len(est) and targets_v is not None:
            valid = est["valid"].astype(bool)
            ia, ib = m.match_stamps(truth_ns, est.stamp)
            keep = valid[ib]
            ia, ib = ia[keep], ib[keep]
            if len(ia):
                pe, ve, _ = m.target_estimate_errors(
                    run.robots[ia, i], est["pose"][ib, :2], est["twist"][ib, :2], run.targets[ia, :, :2], targets_v[ia]
                )
                tv_all.append(ve)
                tp_all.append(pe)
                out["target"][f"robot_{i}"] = {
                    "velocity_rmse": m.rmse(ve),
                    "position_rmse": m.rmse(pe),
                    "samples": int(len(ia)),
                    "estimate_fraction": float(keep.mean()) if len(keep) else None,
                }
    if pos_err_all:
        out["odom_position_rmse"] = m.rmse(np.concatenate(pos_err_all))
        out["odom_yaw_rmse"] = m.rmse(np.concatenate(yaw_err_all))
        out["odom_frame"] = (
            "start pose in world (first ground truth at t = 0)"
            if start_is_t0
            else "anchored at the first odom message (recording began after the start)"
        )
    else:
        skipped.append("odom RMSE: no odom topic")
    if tv_all:
        out["target_velocity_rmse"] = m.rmse(np.concatenate(tv_all))
        out["target_position_rmse"] = m.rmse(np.concatenate(tp_all))
        out["target_truth"] = (
            "the true target nearest the estimated position; velocity by central differences of /world/targets"
        )
    else:
        skipped.append(
            "target-velocity RMSE: no tracking/target_estimate with an estimate"
            if run.target_count
            else "target-velocity RMSE: no targets"
        )
    # docs/architecture.md §7 "beside a plain EKF": needs a replay run with the plain filter
    out["plain_ekf_baseline"] = None
    return out


def _inverse(pose: np.ndarray) -> np.ndarray:
    return m.relative_pose(pose, np.zeros(3))


def _servo(run: Run, d: Derived, skipped: list[str]) -> dict:
    """Fig. 11, 12, 14: desired (cmd_vel) against actual (ground-truth body twist over the tick)."""
    t, truth_ns = run.truth_t, run.truth_ns
    out: dict = {
        "velocity_error_rmse": {},
        "definition": "e = actual - desired; actual = ground-truth body twist over [t_k, t_k+1], "
        "desired = cmd_vel of tick k",
    }
    if len(t) < 2:
        skipped.append("velocity errors: fewer than two ground-truth ticks")
        return out
    actual = m.body_twist(t, run.robots)
    all_err = []
    for i in range(run.robot_count):
        cmd = _robot(run, i).get("cmd_vel")
        d.actual[i] = (t[:-1], actual[:, i])
        if cmd is None or not len(cmd):
            continue
        ok = cmd.stamp >= 0
        stamps, twist = cmd.stamp[ok], cmd["twist"][ok]
        # one command per tick: a tick with several (realtime) keeps the last
        last = np.r_[stamps[1:] != stamps[:-1], True] if len(stamps) else np.zeros(0, bool)
        stamps, twist = stamps[last], twist[last]
        d.desired[i] = (stamps * 1e-9, twist)
        ia, ib = m.match_stamps(truth_ns[:-1], stamps)
        if not len(ia):
            continue
        err = actual[ia, i] - twist[ib]
        d.velocity_error[i] = (t[ia], err)
        all_err.append(err)
        out["velocity_error_rmse"][f"robot_{i}"] = {
            "vx": m.rmse(err[:, 0]),
            "vy": m.rmse(err[:, 1]),
            "wz": m.rmse(err[:, 2]),
            "samples": int(len(ia)),
        }
        # Fig. 16: the desired trajectory = the start pose plus the commanded velocities integrated
        # with the actual heading (choice: the paper's desired line x = V_xd t, y = V_yd t)
        dt = np.diff(t)[ia]
        steps = m.rotate(twist[ib, :2], run.robots[ia, i, 2]) * dt[:, None]
        d.desired_path[i] = run.robots[ia[0], i, :2] + np.vstack([np.zeros((1, 2)), np.cumsum(steps, axis=0)])
    check = _cmd_vel_tick_check(run, d)
    if check is not None:
        out["cmd_vel_tick_check"] = check
    if all_err:
        e = np.concatenate(all_err)
        out["rmse"] = {"vx": m.rmse(e[:, 0]), "vy": m.rmse(e[:, 1]), "wz": m.rmse(e[:, 2])}
    else:
        skipped.append("velocity errors (Fig. 14): no cmd_vel")
    out["image_feature_error"] = None  # servo/status and Fig. 15: servo_figures
    return out


def _cmd_vel_tick_check(run: Run, d: Derived) -> dict | None:
    """cmd_vel (a Twist) carries no stamp: its tick comes from the log times (load.assign_ticks).
    hybrid_servo's servo/status, stamped with the tick, repeats the command (cmd_vx, cmd_vy,
    cmd_wz): where it is recorded, count the ticks whose cmd_vel differs from it (0 = the ticks
    were assigned right)."""
    ticks = mismatched = 0
    for i, (t_des, twist) in d.desired.items():
        status = _robot(run, i).get("servo/status")
        if status is None or not all(k in status.values for k in ("cmd_vx", "cmd_vy", "cmd_wz")):
            continue
        stamps = np.round(t_des * 1e9).astype(np.int64)
        ia, ib = m.match_stamps(stamps, status.stamp)
        ref = np.column_stack([status["cmd_vx"], status["cmd_vy"], status["cmd_wz"]]).astype(float)[ib]
        ok = np.isfinite(ref).all(axis=1)
        ticks += int(ok.sum())
        mismatched += int((np.abs(twist[ia][ok] - ref[ok]).max(axis=1) > 1e-4).sum()) if ok.any() else 0
    if not ticks:
        return None
    return {"ticks": ticks, "mismatched": mismatched, "against": "servo/status cmd_vx, cmd_vy, cmd_wz (stamped)"}


def _compute_metrics(run: Run, skipped: list[str]) -> dict:
    out: dict = {}
    world = [tab.get("world_sim", {}) for _, tab in run.diagnostics]
    rtf = [float(w["real_time_factor"]) for w in world if "real_time_factor" in w]
    if rtf:
        out["real_time_factor"] = rtf[-1]
        out["real_time_factor_source"] = "/diagnostics (world_sim, last report)"
    clock_is_wall = run.clock is not None and len(run.clock) >= 2 and not np.array_equal(run.clock.stamp, run.clock.log)
    rec = run.recorder_metadata or {}
    if not rtf and clock_is_wall:
        out["real_time_factor"] = m.real_time_factor(run.clock.stamp, run.clock.log)
        out["real_time_factor_source"] = "/clock sim time against the bag's log time (wall)"
    elif not rtf and _number(rec.get("wall_seconds")) and run.clock is not None and len(run.clock) >= 2:
        out["real_time_factor"] = float(
            (run.clock.stamp[-1] - run.clock.stamp[0]) * 1e-9 / _number(rec["wall_seconds"])
        )
        out["real_time_factor_source"] = (
            "recorded sim time over the recorder's wall seconds (includes its start-up wait)"
        )
    elif not rtf:
        skipped.append("real-time factor: no /diagnostics, and the bag has no wall clock")
    if clock_is_wall:
        out["wall_time"] = float((run.clock.log[-1] - run.clock.log[0]) * 1e-9)
    # per-tick latency: a robot's sensor input of tick k (wheels/state stamped t_k, published by
    # world_sim with the tick's sensors) to its wheels/command stamped t_k, both by the bag's
    # log time (the recorder's receive clock)
    lat_all, per_robot = [], {}
    for i in sorted(run.robot):
        topics = run.robot[i]
        state, command = topics.get("wheels/state"), topics.get("wheels/command")
        if state is None or command is None or not len(state) or not len(command):
            continue
        if _wall_clock(state.pub) and _wall_clock(command.pub):
            lat = m.latencies(state.stamp, state.pub, command.stamp, command.pub)  # publish time = wall receive time
            latency_clock = "the bag's publish time (wall clock at receipt)"
        elif np.array_equal(state.log, state.stamp) and np.array_equal(command.log, command.stamp):
            continue  # log time = the header stamp (swarm_record's choice): no receive clock to measure with
        else:
            lat = m.latencies(state.stamp, state.log, command.stamp, command.log)
            latency_clock = "the bag's log time (receive clock)"
        if len(lat):
            lat_all.append(lat)
            per_robot[f"robot_{i}"] = m.window_stats(lat)
    if lat_all:
        out["latency_sensor_to_command_s"] = m.window_stats(np.concatenate(lat_all))
        out["latency_per_robot_s"] = per_robot
        out["latency_clock"] = latency_clock
    else:
        skipped.append(
            "latency sensor -> wheels/command: the bag holds simulated time only (log time = header stamp, publish "
            "time = sim time at receipt); needs a receive clock (e.g. wall-clock publish time) to measure"
        )
    if _number(rec.get("cpu_per_tick_ms")) is not None:
        out["recorder_cpu_per_tick_ms"] = _number(rec["cpu_per_tick_ms"])
    if run.diagnostics:
        last = run.diagnostics[-1][1]
        robots = {}
        for name, kv in last.items():
            if name.startswith("world_sim: "):
                robots[name.split(": ", 1)[1]] = {k: (int(v) if v.lstrip("-").isdigit() else v) for k, v in kv.items()}
        out["world_diagnostics"] = {"stamp": run.diagnostics[-1][0] * 1e-9, "robots": robots}
    out.update(_beside_the_bag(run, skipped))
    return out


def _read_json(path: Path):
    import json

    try:
        return json.loads(path.read_text()) if path.is_file() else None
    except (OSError, ValueError):
        return None


def _beside_the_bag(run: Run, skipped: list[str]) -> dict:
    """What the launcher leaves beside the bag: world_sim's end-of-run ``summary.json`` (its own
    real-time factor over the whole run and its contact counters, a second opinion on the
    safety figures) and ``launch.json``.

    CPU and memory per robot (choice): a bag holds no process figures, and the pids in
    launch.json are gone after the run, so they are read only when the launcher recorded them
    per child in launch.json (``children[].cpu_seconds`` and ``children[].max_rss_mb``);
    otherwise the report says they are not available."""
    base = run.path if run.path.is_dir() else run.path.parent
    out: dict = {}
    summary = _read_json(base / "summary.json")
    if isinstance(summary, dict):
        robots = summary.get("robots") or []
        out["world_summary"] = {
            "real_time_factor": summary.get("real_time_factor"),
            "wall_time": summary.get("wall_time"),
            "sim_time": summary.get("sim_time"),
            "ticks": summary.get("ticks"),
            "min_clearance": summary.get("min_clearance"),
            "contacts": {r.get("name", str(k)): r.get("contacts") for k, r in enumerate(robots)},
            "late_ticks": {r.get("name", str(k)): r.get("late_ticks") for k, r in enumerate(robots)},
        }
    launch = _read_json(base / "launch.json")
    per_process = {}
    if isinstance(launch, dict):
        for child in launch.get("children") or []:
            if _number(child.get("cpu_seconds")) is not None or _number(child.get("max_rss_mb")) is not None:
                per_process[str(child.get("name"))] = {
                    "role": child.get("role"),
                    "cpu_seconds": _number(child.get("cpu_seconds")),
                    "max_rss_mb": _number(child.get("max_rss_mb")),
                }
        if _number(launch.get("wall_time")) is not None:
            out["launch_wall_time"] = _number(launch["wall_time"])
    if per_process:
        out["per_process"] = per_process
        robots = [v for v in per_process.values() if v["role"] == "robot"]
        ticks = len(run.truth_ns)
        cpu = [v["cpu_seconds"] for v in robots if v["cpu_seconds"] is not None]
        rss = [v["max_rss_mb"] for v in robots if v["max_rss_mb"] is not None]
        if cpu or rss:
            out["per_robot_process"] = {
                "processes": len(robots),
                "cpu_seconds_mean": float(np.mean(cpu)) if cpu else None,
                "cpu_ms_per_tick_mean": float(np.mean(cpu)) * 1e3 / ticks if cpu and ticks else None,
                "max_rss_mb_mean": float(np.mean(rss)) if rss else None,
                "max_rss_mb_max": float(np.max(rss)) if rss else None,
            }
    else:
        skipped.append(
            "CPU and memory per robot: not in the bag; launch.json has no per-child cpu_seconds / max_rss_mb"
        )
    return out


def _wall_clock(ns: np.ndarray | None) -> bool:
    """The times look like wall-clock ns since the epoch (after 1973), not simulated time."""
    return ns is not None and len(ns) > 0 and bool((np.asarray(ns) > 10**17).all())


def _number(value) -> float | None:
    try:
        return float(value)
    except (TypeError, ValueError):
        return None


def scenario_for(bag_dir: Path, override: str | None = None) -> tuple[dict, str]:
    """The run's scenario: ``override``, else DIR/scenario.yaml (the launcher writes it), else
    the default scenario (said in the source string)."""
    from swarm_tracking.core.scenario import load_scenario

    if override:
        return load_scenario(override), str(override)
    candidates = [Path(bag_dir) / "scenario.yaml"]
    if Path(bag_dir).is_file():
        candidates.insert(0, Path(bag_dir).parent / "scenario.yaml")
    for path in candidates:
        if path.is_file():
            return load_scenario(path), str(path)
    return load_scenario("default"), "default scenario (no scenario.yaml beside the bag)"

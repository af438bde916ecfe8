"""The servo section: desired (cmd_vel) against actual velocities, Fig. 11, 12, 14, 16."""

from __future__ import annotations

import numpy as np

from swarm_tracking.report import metrics as m
from swarm_tracking.report.derived import Derived
from swarm_tracking.report.load import Run
from swarm_tracking.report.sections.common import robot_topics


def servo(run: Run, d: Derived, skipped: list[str]) -> dict:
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
        cmd = robot_topics(run, i).get("cmd_vel")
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
    check = cmd_vel_tick_check(run, d)
    if check is not None:
        out["cmd_vel_tick_check"] = check
    if all_err:
        e = np.concatenate(all_err)
        out["rmse"] = {"vx": m.rmse(e[:, 0]), "vy": m.rmse(e[:, 1]), "wz": m.rmse(e[:, 2])}
    else:
        skipped.append("velocity errors (Fig. 14): no cmd_vel")
    out["image_feature_error"] = None  # servo/status and Fig. 15: servo_figures
    return out


def cmd_vel_tick_check(run: Run, d: Derived) -> dict | None:
    """cmd_vel (a Twist) carries no stamp: its tick comes from the log times (load.assign_ticks).
    hybrid_servo's servo/status, stamped with the tick, repeats the command (cmd_vx, cmd_vy,
    cmd_wz): where it is recorded, count the ticks whose cmd_vel differs from it (0 = the ticks
    were assigned right)."""
    ticks = mismatched = 0
    for i, (t_des, twist) in d.desired.items():
        status = robot_topics(run, i).get("servo/status")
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

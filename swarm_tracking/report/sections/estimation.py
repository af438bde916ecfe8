"""The estimation section: odometry and target-estimate errors (docs/architecture.md §7).

The configured filter's ``odom`` and ``tracking/target_estimate`` against ground truth; when the bag
also holds nekf_estimator's shadow plain EKF (``odom_ekf``, ``tracking/target_estimate_ekf``,
parameter ``shadow_ekf``), the same figures for it from the same run (the same inputs, the same
world, the same trajectories) under ``plain_ekf_baseline``, and the NEKF / EKF ratios.
"""

from __future__ import annotations

import numpy as np

from swarm_tracking.interfaces import ODOM, ODOM_EKF, TARGET_ESTIMATE, TARGET_ESTIMATE_EKF
from swarm_tracking.report import metrics as m
from swarm_tracking.report.load import Run
from swarm_tracking.report.sections.common import robot_topics


def estimation(run: Run, skipped: list[str]) -> dict:
    out = _errors(run, ODOM, TARGET_ESTIMATE)
    if "odom_position_rmse" not in out:
        skipped.append("odom RMSE: no odom topic")
    if "target_velocity_rmse" not in out:
        skipped.append(
            "target-velocity RMSE: no tracking/target_estimate with an estimate"
            if run.target_count
            else "target-velocity RMSE: no targets"
        )
    # docs/architecture.md §7 "beside a plain EKF": the estimator's shadow EKF of the same run
    shadow = _errors(run, ODOM_EKF, TARGET_ESTIMATE_EKF)
    if not shadow["odom"] and not shadow["target"]:
        out["plain_ekf_baseline"] = None
        skipped.append("plain EKF baseline: no odom_ekf / tracking/target_estimate_ekf (shadow_ekf off or filter ekf)")
        return out
    shadow["source"] = "nekf_estimator's shadow EKF (same run, same inputs): odom_ekf, tracking/target_estimate_ekf"
    out["plain_ekf_baseline"] = shadow
    out["nekf_over_ekf"] = {
        key: _ratio(out.get(key), shadow.get(key))
        for key in ("odom_position_rmse", "odom_yaw_rmse", "target_velocity_rmse", "target_position_rmse")
    }
    return out


def _errors(run: Run, odom_topic: str, estimate_topic: str) -> dict:
    """Per robot and pooled RMSE of one estimator's odometry and target estimate against ground truth."""
    t, truth_ns = run.truth_t, run.truth_ns
    out: dict = {"odom": {}, "target": {}}
    pos_err_all, yaw_err_all, tv_all, tp_all = [], [], [], []
    targets_v = m.velocity(t, run.targets[..., :2]) if run.target_count else None
    start_is_t0 = len(truth_ns) and truth_ns[0] == 0
    for i in range(run.robot_count):
        topics = robot_topics(run, i)
        odom = topics.get(odom_topic)
        if odom is not None and len(odom):
            origin = None
            if not start_is_t0:  # recording began after the start: anchor at the first odom message
                ia, ib = m.match_stamps(truth_ns, odom.stamp)
                if len(ia):
                    origin = m.compose(run.robots[ia[0], i], inverse(odom["pose"][ib[0]]))  # world_T_odom
            pe, ye = m.odom_errors(truth_ns, run.robots[:, i], odom.stamp, odom["pose"], origin)
            pos_err_all.append(pe)
            yaw_err_all.append(ye)
            out["odom"][f"robot_{i}"] = {
                "position_rmse": m.rmse(pe),
                "yaw_rmse": m.rmse(ye),
                "final_position_error": m.finite_or_none(np.hypot(*pe[-1])) if len(pe) else None,
                "samples": int(len(pe)),
            }
        est = topics.get(estimate_topic)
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
    if tv_all:
        out["target_velocity_rmse"] = m.rmse(np.concatenate(tv_all))
        out["target_position_rmse"] = m.rmse(np.concatenate(tp_all))
        out["target_truth"] = (
            "the true target nearest the estimated position; velocity by central differences of /world/targets"
        )
    return out


def _ratio(a, b) -> float | None:
    return None if a is None or b is None or not b > 0 else float(a) / float(b)


def inverse(pose: np.ndarray) -> np.ndarray:
    return m.relative_pose(pose, np.zeros(3))

"""The report's estimation section with the estimator's shadow EKF (issue 10 §4), on hand values.

One robot standing at the origin, one target moving at 0.1 m/s along x; the NEKF's odom is 0.01 m
off in x and its target velocity 0.02 m/s off, the shadow EKF's 0.04 m and 0.05 m/s: the section
gives both RMSE from the same run and their ratios; without the shadow topics, no baseline.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from swarm_tracking.report.load import Run, Series
from swarm_tracking.report.sections.estimation import estimation

TICKS, TICK_NS = 50, 50_000_000


def odometry_series(pose, twist, valid=True) -> Series:
    stamps = np.arange(TICKS, dtype=np.int64) * TICK_NS
    return Series(
        stamps,
        stamps.copy(),
        {
            "pose": np.tile(np.asarray(pose, float), (TICKS, 1)),
            "twist": np.tile(np.asarray(twist, float), (TICKS, 1)),
            "valid": np.full(TICKS, valid),
        },
    )


def make_run(with_shadow: bool) -> Run:
    truth_ns = np.arange(TICKS, dtype=np.int64) * TICK_NS
    t = truth_ns * 1e-9
    robots = np.zeros((TICKS, 1, 3))
    targets = np.zeros((TICKS, 1, 3))
    targets[:, 0, 0] = 1.0 + 0.1 * t
    topics = {
        "odom": odometry_series([0.01, 0.0, 0.0], [0.0, 0.0, 0.0]),
        "tracking/target_estimate": odometry_series([1.0, 0.0, 0.0], [0.12, 0.0, 0.0]),
    }
    if with_shadow:
        topics["odom_ekf"] = odometry_series([0.04, 0.0, 0.0], [0.0, 0.0, 0.0])
        topics["tracking/target_estimate_ekf"] = odometry_series([1.0, 0.0, 0.0], [0.15, 0.0, 0.0])
    # the target estimate's position is only near the truth: its position error is not asserted
    return Run(Path("."), [], {}, truth_ns, robots, targets, {0: topics}, [], None, None, {}, False)


def test_the_shadow_ekf_is_measured_beside_the_nekf_from_the_same_run():
    skipped: list[str] = []
    est = estimation(make_run(True), skipped)
    assert est["odom_position_rmse"] == pytest.approx(0.01)
    assert est["target_velocity_rmse"] == pytest.approx(0.02, abs=1e-9)
    base = est["plain_ekf_baseline"]
    assert base["odom_position_rmse"] == pytest.approx(0.04)
    assert base["target_velocity_rmse"] == pytest.approx(0.05, abs=1e-9)
    assert est["nekf_over_ekf"]["odom_position_rmse"] == pytest.approx(0.25)
    assert est["nekf_over_ekf"]["target_velocity_rmse"] == pytest.approx(0.4, abs=1e-6)
    assert not any(s.startswith("plain EKF baseline") for s in skipped)


def test_without_the_shadow_topics_there_is_no_baseline_and_the_report_says_why():
    skipped: list[str] = []
    est = estimation(make_run(False), skipped)
    assert est["plain_ekf_baseline"] is None and "nekf_over_ekf" not in est
    assert est["odom_position_rmse"] == pytest.approx(0.01)
    assert any(s.startswith("plain EKF baseline") for s in skipped)

"""The lattice section: eq. (1) errors, convergence and the settled window (docs/architecture.md §7)."""

from __future__ import annotations

import numpy as np

from swarm_tracking.report import metrics as m
from swarm_tracking.report.derived import Derived


def lattice(
    t: np.ndarray, xy: np.ndarray, sv: dict, settle: float | None, d: Derived, skipped: list[str]
) -> dict | None:
    """``report["lattice"]`` from the ground truth ``xy`` (T, N, 2) at times ``t`` (T,); fills the
    lattice series of ``d``. None (said in ``skipped``) with fewer than two robots."""
    N = xy.shape[1]
    if N < 2:
        skipped.append("lattice: fewer than two robots")
        return None
    errors, counts = m.lattice_errors(xy, sv["d_u"], sv["d_max"])
    mean, p95 = m.per_tick_stats(errors)
    t_conv = m.convergence_time(t, mean)
    settle_at = float(t[0] + (t[-1] - t[0]) / 2) if settle is None else float(settle)
    window, label = m.settled_window(t, t_conv, settle_at)
    d.lattice_errors, d.lattice_mean, d.lattice_p95, d.convergence_time = errors, mean, p95, t_conv
    d.window_start = float(t[window][0]) if window.any() else None
    return {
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
        "isolated_robot_ticks": int(((counts == 0) & np.isfinite(xy).all(axis=-1)).sum()),  # in the world, alone
        "single_link_robot_ticks": int((counts == 1).sum()),
        "per_robot_after_mean": [m.window_stats(errors[window, i])["mean"] for i in range(N)],
    }

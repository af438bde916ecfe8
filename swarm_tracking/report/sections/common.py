"""Helpers the sections share."""

from __future__ import annotations

import numpy as np

from swarm_tracking.report.load import Run, Series


def robot_topics(run: Run, i: int) -> dict[str, Series]:
    """Robot i's series by topic relative to /robot_i ({} when it has none)."""
    return run.robot.get(i, {})


def wall_clock(ns: np.ndarray | None) -> bool:
    """The times look like wall-clock ns since the epoch (after 1973), not simulated time."""
    return ns is not None and len(ns) > 0 and bool((np.asarray(ns) > 10**17).all())


def number(value) -> float | None:
    """``value`` as a float, None when it is not a number."""
    try:
        return float(value)
    except (TypeError, ValueError):
        return None

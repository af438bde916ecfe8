"""The derived time series a report's plots draw (report.compute fills it, report.plots draws it)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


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
    faults: list = field(default_factory=list)  # report["faults"]["events"]: each drawn on every time axis
    working_lattice_mean: np.ndarray | None = None  # (T,) mean lattice error of the working robots (faults section)
    working_lattice_p95: np.ndarray | None = None  # (T,) its 95th percentile: what recovery is judged on
    recovery_threshold: float | None = None

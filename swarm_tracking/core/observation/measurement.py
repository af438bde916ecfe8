"""A.1 measurement and A.2 update of one IR sweep (docs/algorithms.md A.1-A.2, paper §3.1).

A sweep is K ranges; cell k looks along ``-pi + k 2 pi / K`` (the LaserScan convention of
:mod:`swarm_tracking.core.sensors`) and holds the distance from the robot centre to the first
surface, 0 = no return.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property, lru_cache

import numpy as np


@dataclass(frozen=True)
class IrMeasurement:
    """One sweep (docs/algorithms.md A.1): distances D (K,), angles Theta (K,), valid (K,) bool.

    Invalid cells hold distance 0 (the paper's "no return"). returned (K,) bool marks the cells
    that had an in-range return before the update step dropped any (isolated returns): evidence
    that the ray hit something, used by the visibility check of A.4. None = same as valid.
    """

    distances: np.ndarray
    angles: np.ndarray
    valid: np.ndarray
    returned: np.ndarray | None = None

    @cached_property
    def had_return(self) -> np.ndarray:
        """valid | returned (K,) bool (computed once: the visibility checks of A.4 use it per disc)."""
        return self.valid if self.returned is None else self.returned | self.valid

    @cached_property
    def no_return(self) -> np.ndarray:
        """~had_return (K,) bool (computed once, for the visibility checks of A.4)."""
        return ~self.had_return

    @property
    def cells(self) -> int:
        return len(self.distances)

    @cached_property
    def uniform_angles(self) -> bool:
        """True if the angles are :func:`cell_angles` (K,) themselves (computed once; A.4's central cell uses it)."""
        if self.angles is _uniform_geometry(len(self.angles))[0]:  # measurement_arrays' default angles
            return True
        return bool(np.array_equal(self.angles, cell_angles(len(self.angles))))

    @cached_property
    def rays(self) -> np.ndarray:
        """Unit direction (K, 2) of every cell (computed once: the visibility checks of A.4 use it per disc)."""
        return self._cos_sin()

    @cached_property
    def points(self) -> np.ndarray:
        """Return points (K, 2) in the robot frame; (0, 0) for invalid cells (computed once)."""
        return self.distances[:, None] * self._cos_sin()

    def _cos_sin(self) -> np.ndarray:
        """(K, 2) cos and sin of the angles: the shared read-only table of the default angles, else computed.

        Speed (issue 9): every sweep of a run has the same K angles, and the ir_scanner, observation and
        local_interaction nodes each built their cos, sin and (K, 2) stack anew every tick (~50 us a
        sweep); the table holds the same numbers (np.cos, np.sin of the same array), so results are
        identical (test_chain_measurement)."""
        uniform = _uniform_geometry(len(self.angles))
        if self.angles is uniform[0]:
            return uniform[1]
        return np.column_stack([np.cos(self.angles), np.sin(self.angles)])


def previous_cells(values: np.ndarray) -> np.ndarray:
    """Each cell's circular predecessor's value, out[k] = values[k - 1] (K,): ``np.roll(values, 1)``.

    Speed (issue 9): np.roll's generic path costs several times this copy; called ~10 times a sweep.
    """
    out = np.empty_like(values)
    if len(values):
        out[1:] = values[:-1]
        out[0] = values[-1]
    return out


def next_cells(values: np.ndarray) -> np.ndarray:
    """Each cell's circular successor's value, out[k] = values[k + 1] (K,): ``np.roll(values, -1)``."""
    out = np.empty_like(values)
    if len(values):
        out[:-1] = values[1:]
        out[-1] = values[0]
    return out


def cell_angles(cells: int) -> np.ndarray:
    """Cell angles (K,): ``-pi + k 2 pi / K`` (same convention as sensors.ray_angles)."""
    return -np.pi + np.arange(cells) * (2.0 * np.pi / cells)


@lru_cache(maxsize=8)
def _uniform_geometry(cells: int) -> tuple[np.ndarray, np.ndarray]:
    """(:func:`cell_angles` (K,), their cos and sin (K, 2)), computed once per K and read-only (shared by
    every IrMeasurement that :func:`measurement_arrays` builds with the default angles)."""
    angles = cell_angles(cells)
    cos_sin = np.column_stack([np.cos(angles), np.sin(angles)])
    angles.flags.writeable = False
    cos_sin.flags.writeable = False
    return angles, cos_sin


def measurement_arrays(ranges, d_min: float, d_max: float, angles=None) -> IrMeasurement:
    """Distance and angle arrays of one sweep (docs/algorithms.md A.1, paper §3.1 "measurement step").

    ranges (K,) as the sensor gives them (0, inf or NaN = no return); cells outside
    [d_min, d_max] are invalid and set to 0. angles default to :func:`cell_angles`.
    """
    distances = np.asarray(ranges, dtype=float).reshape(-1)
    if angles is None:
        angles = _uniform_geometry(len(distances))[0]  # shared, read-only (speed, issue 9: IrMeasurement._cos_sin)
    else:
        angles = np.asarray(angles, dtype=float).reshape(-1)
    if len(angles) != len(distances):
        raise ValueError(f"{len(distances)} ranges but {len(angles)} angles")
    with np.errstate(invalid="ignore"):
        valid = np.isfinite(distances) & (distances >= d_min) & (distances <= d_max)
    return IrMeasurement(np.where(valid, distances, 0.0), angles, valid)


def update_measurement(
    measurement: IrMeasurement,
    calibration_offset: float | Sequence[float] = 0.0,
    calibration_scale: float | Sequence[float] = 1.0,
    d_min: float = 0.0,
    d_max: float = np.inf,
    dropout_fill_tolerance: float = 0.15,
) -> IrMeasurement:
    """Update step (docs/algorithms.md A.2, paper §3.1 "corrected in the update step according to a
    reference value"): calibration, then dropout filling, then isolated-return removal.

    1. Calibration (choice: a linear per-cell table): D' = scale[k] * D[k] + offset[k] on valid
       cells; scalars apply to every cell. Cells leaving [d_min, d_max] become invalid.
    2. (choice, beyond docs/algorithms.md) A single invalid cell between two valid cells whose ranges
       differ by at most dropout_fill_tolerance is filled with their mean: the sensor drops
       ~1 % of cells, and an unfilled hole would cut one robot's arc into two segments.
    3. A valid cell whose two circular neighbours are both invalid is dropped (an isolated
       single-cell return: a spurious reading, or a surface too small to recognise).
    """
    cells = measurement.cells
    offset = np.broadcast_to(np.asarray(calibration_offset, dtype=float), (cells,))
    scale = np.broadcast_to(np.asarray(calibration_scale, dtype=float), (cells,))
    distances = np.where(measurement.valid, scale * measurement.distances + offset, 0.0)
    valid = measurement.valid & (distances >= d_min) & (distances <= d_max)

    prev_d, next_d = previous_cells(distances), next_cells(distances)
    prev_v, next_v = previous_cells(valid), next_cells(valid)
    hole = ~valid & prev_v & next_v & (np.abs(next_d - prev_d) <= dropout_fill_tolerance)
    distances = np.where(hole, 0.5 * (prev_d + next_d), distances)
    valid = valid | hole

    isolated = valid & ~previous_cells(valid) & ~next_cells(valid)
    returned = valid.copy()
    valid = valid & ~isolated
    return IrMeasurement(np.where(valid, distances, 0.0), measurement.angles, valid, returned)

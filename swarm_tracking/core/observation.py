"""The observation function: IR sweep -> neighbour robot centres, arena border, located targets.

docs/algorithms.md A (paper §3.1, Fig. 3). Everything is in the robot's own frame (REP-103: x
forward, y left, robot centre at the origin). A sweep is K ranges; cell k looks along
``-pi + k 2 pi / K`` (the LaserScan convention of :mod:`swarm_tracking.core.sensors`) and holds
the distance from the robot centre to the first surface, 0 = no return.

Pipeline (each step a plain function, :func:`observe` runs them all):

- A.1 :func:`measurement_arrays` - distance and angle arrays, validity d_min <= D <= d_max.
- A.2 :func:`update_measurement` - per-cell calibration, fill single dropped cells inside a
  surface, drop isolated single-cell returns.
- A.3 :func:`edge_gradient`, :func:`segment_sweep` - circular 1-D Sobel, cuts at strong edges
  and valid/invalid transitions (wrap-around at +-pi included).
- A.4 :func:`recognise` - per segment: chord by the law of cosines, line fit (border) vs.
  known-radius circle fit (robot), splitting of segments that fit neither (touching robots,
  corners, a robot just in front of a wall).
- A.5 :func:`locate_targets` - camera bearing + IR (or size-based) range; the IR cells of a
  target the camera sees are taken out before recognition, so it is not counted as a robot.

Choices beyond docs/algorithms.md are argued in the docstrings where they are made; the main one:
A.4's "chord > reference diameter -> border, else robot" becomes a shape test, because a
segment covering two touching robots also has a chord above the diameter. Walls are straight
lines, robots are arcs of known radius rho: a segment is border if a line fits it and a circle
does not, a robot if a circle of radius rho fits it (and its chord is at most 2 rho + tolerance)
and a line does not, and split in two (recursively) if neither fits. The centre of a robot is
the A.4 point (c_dis + rho) along c_ang refined by a least-squares fit of the circle of radius
rho to the segment's points: the A.4 point is exact only when the disc's nearest point is at the
segment's middle cell, i.e. not for a partly occluded disc or a disc cut by d_max. A fitted disc
must also be consistent with the rest of the sweep (no ray may look through it or return
nothing where it stands): this rejects circles fitted to arena corners, walls at grazing angles
and smaller discs (targets outside the camera's view).

Measured (sensors.ir_sweep, 5 mm noise, 1 % dropout, seeded): in 1200 random 7-robot arenas
with touching pairs and a 0.11 m target, 0.8 % of the robots whose centre ray is unoccluded and
within 2.2 m were missed (far discs of 3-4 cells, two dropped cells in a row), centre error p95
6.5 mm, max 22 mm (partly occluded discs); the only phantom robots (8 of 1200 sweeps) were
targets outside the camera's view. In 150 noisy hexagonal lattices (d_u 0.6-1.2 m, near walls,
every robot's sweep): 0.17 % missed, no phantoms, p95 5 mm. A sweep takes ~2-3 ms (tens of ms
in rare sweeps whose long segments need splitting).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np

#: Per-cell labels in :attr:`ObservationResult.cell_labels`.
CELL_NO_RETURN = 0  # invalid cell (no return, or removed by the update step)
CELL_UNKNOWN = 1  # a return that is neither a recognised robot nor border (too short, ambiguous)
CELL_BORDER = 2  # arena wall
CELL_ROBOT = 3  # a neighbour robot's surface
CELL_TARGET = 4  # a camera-confirmed target's surface

SEGMENT_KINDS = ("robot", "border", "unknown")


# ---------------------------------------------------------------------------------------------
# Parameters


@dataclass(frozen=True)
class ObservationParams:
    """Everything the observation function depends on (SI units).

    Defaults match config/default.yaml (robot radius 0.185 m, d_min 0.05, d_max 2.5, 5 mm range
    noise); thresholds are derived below from that noise level.
    """

    robot_radius: float = 0.185  # rho, also half the "controller reference diameter" of A.4
    d_min: float = 0.05
    d_max: float = 2.5
    #: A.2 calibration: corrected = scale * raw + offset, scalars or one value per cell.
    calibration_offset: float | Sequence[float] = 0.0
    calibration_scale: float | Sequence[float] = 1.0
    #: A.2: a single missing cell between two returns closer than this (m) is filled.
    dropout_fill_tolerance: float = 0.15
    #: A.3: a cell is an edge candidate if |G| > edge_threshold + edge_threshold_rel * S.
    #: The absolute part is ~10 sigma of G for 5 mm noise (sigma_G = 0.4 sigma); the relative part
    #: keeps steep but continuous surfaces (disc flanks, walls seen at grazing angles, whose slope
    #: per cell grows with range) from being cut; smaller depth steps are found by the shape split.
    edge_threshold: float = 0.02
    edge_threshold_rel: float = 0.15
    #: A.4: RMS residual (m) under which a line / circle "fits" (~2.5 sigma of the range noise).
    fit_tolerance: float = 0.0125
    #: A.4: a single robot's segment has chord <= 2 rho + chord_tolerance.
    chord_tolerance: float = 0.05
    #: A.4: segments with fewer cells are 'unknown' (2 points fit any line and any small circle).
    min_segment_cells: int = 3
    #: A.4 visibility check: a robot hypothesis is rejected if a ray through its disc (shrunk by
    #: visibility_margin, so rays that only graze the fitted edge are not judged) returns more than
    #: visibility_tolerance beyond the disc's surface, or returns nothing although the surface is
    #: within d_max - except at most max_unseen_end_cells rays right next to the segment's ends
    #: (a dropped edge cell), and only if the arc's own radius does not say "smaller disc".
    visibility_margin: float = 0.02
    visibility_tolerance: float = 0.03
    max_unseen_end_cells: int = 1
    #: A.4 size check: an arc of >= 4 cells whose free-radius fit gives
    #: radius + 2 s.e. < min_radius_ratio * rho is a smaller disc (a target), not a robot.
    min_radius_ratio: float = 0.8
    #: A.5 target model: disc radius in the IR plane (a 0.15 m ball cut at the IR height 0.05 m
    #: is ~0.11 m, sensors.sphere_section_radius).
    target_radius: float = 0.11
    #: A.5: IR range consistent with the size-based range if within this fraction of it.
    target_range_tolerance: float = 0.3
    #: A.5: an IR return within target_radius + this (m) of the target centre is the target's.
    target_cell_tolerance: float = 0.04

    @classmethod
    def from_scenario(cls, scenario: dict, **overrides) -> ObservationParams:
        """Parameters from a scenario mapping (config/default.yaml layout: robot.*, ir.*).

        Optional keys ir.calibration_offset / ir.calibration_scale (scalar or per-cell list) are
        read when present; the fit tolerance scales with ir.range_noise_std. The target disc
        radius is the cross-section at ir.height of the scenario's target balls (resting on the
        floor; the mean if they differ).
        """
        robot = scenario.get("robot", {})
        ir = scenario.get("ir", {})
        values: dict = {}
        radii = [float(t["radius"]) for t in scenario.get("targets", []) or [] if "radius" in t]
        if radii and "height" in ir:
            ball = np.asarray(radii)
            section = np.sqrt(np.clip(ball**2 - (float(ir["height"]) - ball) ** 2, 0.0, None))
            values["target_radius"] = float(section.mean())
        if "radius" in robot:
            values["robot_radius"] = float(robot["radius"])
        for key in ("d_min", "d_max", "calibration_offset", "calibration_scale"):
            if key in ir:
                values[key] = ir[key]
        if "range_noise_std" in ir:
            values["fit_tolerance"] = max(2.5 * float(ir["range_noise_std"]), 0.005)
        values.update(overrides)
        return cls(**values)


# ---------------------------------------------------------------------------------------------
# A.1 measurement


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

    @property
    def had_return(self) -> np.ndarray:
        return self.valid if self.returned is None else self.returned | self.valid

    @property
    def cells(self) -> int:
        return len(self.distances)

    @cached_property
    def points(self) -> np.ndarray:
        """Return points (K, 2) in the robot frame; (0, 0) for invalid cells (computed once)."""
        return self.distances[:, None] * np.column_stack([np.cos(self.angles), np.sin(self.angles)])


def cell_angles(cells: int) -> np.ndarray:
    """Cell angles (K,): ``-pi + k 2 pi / K`` (same convention as sensors.ray_angles)."""
    return -np.pi + np.arange(cells) * (2.0 * np.pi / cells)


def measurement_arrays(ranges, d_min: float, d_max: float, angles=None) -> IrMeasurement:
    """Distance and angle arrays of one sweep (docs/algorithms.md A.1, paper §3.1 "measurement step").

    ranges (K,) as the sensor gives them (0, inf or NaN = no return); cells outside
    [d_min, d_max] are invalid and set to 0. angles default to :func:`cell_angles`.
    """
    distances = np.asarray(ranges, dtype=float).reshape(-1)
    angles = cell_angles(len(distances)) if angles is None else np.asarray(angles, dtype=float).reshape(-1)
    if len(angles) != len(distances):
        raise ValueError(f"{len(distances)} ranges but {len(angles)} angles")
    with np.errstate(invalid="ignore"):
        valid = np.isfinite(distances) & (distances >= d_min) & (distances <= d_max)
    return IrMeasurement(np.where(valid, distances, 0.0), angles, valid)


# ---------------------------------------------------------------------------------------------
# A.2 update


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

    prev_d, next_d = np.roll(distances, 1), np.roll(distances, -1)
    prev_v, next_v = np.roll(valid, 1), np.roll(valid, -1)
    hole = ~valid & prev_v & next_v & (np.abs(next_d - prev_d) <= dropout_fill_tolerance)
    distances = np.where(hole, 0.5 * (prev_d + next_d), distances)
    valid = valid | hole

    isolated = valid & ~np.roll(valid, 1) & ~np.roll(valid, -1)
    returned = valid.copy()
    valid = valid & ~isolated
    return IrMeasurement(np.where(valid, distances, 0.0), measurement.angles, valid, returned)


# ---------------------------------------------------------------------------------------------
# A.3 edge enhancement and segmentation


def edge_gradient(distances, valid) -> tuple[np.ndarray, np.ndarray]:
    """Circular 1-D Sobel of the distance array (docs/algorithms.md A.3, paper §3.1 "Sobel edge detection").

    Smoothing S = [1 2 1]/4 * D, derivative G = [-1 0 1]/2 * S (so G ~ dD/dk in m per cell), both
    circular (cell K-1 neighbours cell 0, across +-pi). At the ends of a run of valid cells the
    missing neighbour is replaced by the cell itself (replicate padding), so "no return" (0)
    does not read as a huge edge: valid/invalid transitions are cuts in their own right.
    Returns (S, G), 0 on invalid cells.
    """
    valid = np.asarray(valid, dtype=bool)
    d = np.where(valid, np.asarray(distances, dtype=float), 0.0)

    def neighbours(values):
        prev = np.where(np.roll(valid, 1), np.roll(values, 1), values)
        nxt = np.where(np.roll(valid, -1), np.roll(values, -1), values)
        return prev, nxt

    prev, nxt = neighbours(d)
    smoothed = np.where(valid, 0.25 * prev + 0.5 * d + 0.25 * nxt, 0.0)
    prev, nxt = neighbours(smoothed)
    gradient = np.where(valid, 0.5 * (nxt - prev), 0.0)
    return smoothed, gradient


def _circular_runs(mask: np.ndarray) -> list[np.ndarray]:
    """Maximal runs of True in a circular boolean array, as index arrays in sweep order."""
    k = len(mask)
    if not mask.any():
        return []
    if mask.all():
        return [np.arange(k)]
    starts = np.nonzero(mask & ~np.roll(mask, 1))[0]
    ends = np.nonzero(mask & ~np.roll(mask, -1))[0]
    runs = []
    for start in starts:
        end = ends[np.searchsorted(ends, start) % len(ends)]
        runs.append((start + np.arange((end - start) % k + 1)) % k)
    return runs


def segment_cuts(
    distances,
    valid,
    edge_threshold: float = 0.02,
    edge_threshold_rel: float = 0.15,
) -> np.ndarray:
    """Boolean (K,): cut[k] = the sweep is split between cell k and cell k+1 (mod K) (A.3).

    Cuts are (a) every pair that is not valid on both sides (valid/invalid transitions) and
    (b) one cut per run of Sobel edge cells (|G| > edge_threshold + edge_threshold_rel * S).
    (choice) A step of height h spreads over four cells of G (h/8, 3h/8, 3h/8, h/8), so cutting
    at every edge cell would eat two cells off each surface; the cut goes between the two
    adjacent cells of the run (or its borders) with the largest raw |D[k+1] - D[k]|, i.e. at
    the depth step itself.
    """
    valid = np.asarray(valid, dtype=bool)
    d = np.where(valid, np.asarray(distances, dtype=float), 0.0)
    smoothed, gradient = edge_gradient(d, valid)
    pair_valid = valid & np.roll(valid, -1)
    cut = ~pair_valid
    jump = np.where(pair_valid, np.abs(np.roll(d, -1) - d), -1.0)  # jump[k]: between k and k+1
    edge = valid & (np.abs(gradient) > edge_threshold + edge_threshold_rel * smoothed)
    k = len(d)
    for run in _circular_runs(edge):
        candidates = np.concatenate([[(run[0] - 1) % k], run])  # pairs touching the run's cells
        best = candidates[np.argmax(jump[candidates])]
        if jump[best] >= 0.0:
            cut[best] = True
    return cut


def segment_sweep(valid, cut) -> list[np.ndarray]:
    """Segments = runs of valid cells between cuts, as cell-index arrays in sweep order (A.3).

    Circular: a surface across +-pi (cells K-1 and 0) is one segment. A sweep with no cut at
    all (every cell valid and no edge) is one segment starting at cell 0.
    """
    valid = np.asarray(valid, dtype=bool)
    cut = np.asarray(cut, dtype=bool)
    k = len(valid)
    if not valid.any():
        return []
    cut_after = np.nonzero(cut)[0]
    if len(cut_after) == 0:
        return [np.arange(k)]
    starts = np.nonzero(valid & np.roll(cut, 1))[0]
    segments = []
    for start in starts:
        end = cut_after[np.searchsorted(cut_after, start) % len(cut_after)]
        segments.append((start + np.arange((end - start) % k + 1)) % k)
    return segments


# ---------------------------------------------------------------------------------------------
# A.4 recognition: fits


@dataclass(frozen=True)
class LineFit:
    """Total-least-squares line: a point on it, unit direction, RMS perpendicular residual (m)."""

    point: np.ndarray
    direction: np.ndarray
    rms: float


@dataclass(frozen=True)
class CircleFit:
    """Circle of known radius: centre (2,), RMS radial residual (m); rms = inf if it failed."""

    centre: np.ndarray
    rms: float


def fit_line(points) -> LineFit:
    """Total least squares line through points (n, 2) (principal axis of their scatter)."""
    points = np.asarray(points, dtype=float).reshape(-1, 2)
    mean = points.mean(axis=0)
    centred = points - mean
    eigenvalues, eigenvectors = np.linalg.eigh(centred.T @ centred / len(points))
    return LineFit(mean, eigenvectors[:, 1], float(np.sqrt(max(eigenvalues[0], 0.0))))


def fit_circle_known_radius(points, radius: float, initial_centre, iterations: int = 20) -> CircleFit:
    """Least-squares centre of a circle of known radius through points (n, 2) (choice for A.4).

    Minimises sum_j (|p_j - c| - radius)^2 by Gauss-Newton from ``initial_centre`` (the A.4
    point (c_dis + rho) u(c_ang), which lies behind the surface; GN stays on that side). With the
    radius known, two parameters remain, so even a short, partly occluded arc fixes the centre.
    The fit is rejected (rms = inf) if the centre ends up nearer to the sensor than the surface
    it explains (a circle seen from inside is not a robot).
    """
    points = np.asarray(points, dtype=float).reshape(-1, 2)
    centre = np.asarray(initial_centre, dtype=float).reshape(2).copy()
    for _ in range(iterations):
        offset = points - centre
        distance = np.maximum(np.linalg.norm(offset, axis=1), 1e-12)
        residual = distance - radius
        jacobian = -offset / distance[:, None]
        step = np.linalg.lstsq(jacobian, -residual, rcond=None)[0]
        centre += step
        if np.linalg.norm(step) < 1e-7:
            break
    residual = np.linalg.norm(points - centre, axis=1) - radius
    rms = float(np.sqrt(np.mean(residual**2)))
    if np.linalg.norm(centre) <= np.linalg.norm(points, axis=1).min() or not np.isfinite(rms):
        rms = np.inf
    return CircleFit(centre, rms)


def disc_contradictions(
    centre,
    radius: float,
    measurement: IrMeasurement,
    tolerance: float,
    d_max: float,
    segment_cells=None,
) -> tuple[int, int, int]:
    """How many rays contradict a disc (centre, radius): (seen through, unseen, unseen next to the segment).

    A ray that crosses the disc with its near surface at r_hit <= d_max must return at most
    r_hit (+ tolerance): a return farther than that looked through the disc ("seen through"); no
    return at all is "unseen" (the disc is not there, or the cell was dropped). Unseen rays right
    next to the ends of ``segment_cells`` are counted apart (third value, not in the second): a
    dropped edge cell looks exactly like that. Used by A.4 to reject circles fitted to things
    that are not discs of that radius (an arena corner, a wall at a grazing angle, a target).
    """
    centre = np.asarray(centre, dtype=float).reshape(2)
    ray = np.column_stack([np.cos(measurement.angles), np.sin(measurement.angles)])
    along = ray @ centre
    radicand = along**2 - centre @ centre + radius**2
    crosses = (radicand > 0.0) & (along > 0.0)
    r_hit = along - np.sqrt(np.where(crosses, radicand, 0.0))
    judged = crosses & (r_hit <= d_max) & (r_hit > 0.0)
    seen_through = judged & measurement.valid & (measurement.distances > r_hit + tolerance)
    unseen = judged & ~measurement.had_return
    next_to_ends = np.zeros(measurement.cells, dtype=bool)
    if segment_cells is not None and len(segment_cells):
        next_to_ends[[(segment_cells[0] - 1) % measurement.cells, (segment_cells[-1] + 1) % measurement.cells]] = True
    return int(seen_through.sum()), int((unseen & ~next_to_ends).sum()), int((unseen & next_to_ends).sum())


def fit_circle_free_radius(
    points,
    initial_centre,
    initial_radius: float,
    noise_floor: float = 0.005,
    iterations: int = 30,
) -> tuple[np.ndarray, float, float]:
    """Least-squares circle with free radius: (centre (2,), radius, standard error of the radius).

    Gauss-Newton on (cx, cy, r); the standard error uses the residual variance, floored at the
    sensor noise. A fit that runs away (nearly straight points) returns radius inf, s.e. inf.
    """
    points = np.asarray(points, dtype=float).reshape(-1, 2)
    x = np.r_[np.asarray(initial_centre, dtype=float).reshape(2), float(initial_radius)]
    for _ in range(iterations):
        offset = points - x[:2]
        distance = np.maximum(np.linalg.norm(offset, axis=1), 1e-12)
        jacobian = np.column_stack([-offset / distance[:, None], -np.ones(len(points))])
        step = np.linalg.lstsq(jacobian, -(distance - x[2]), rcond=None)[0]
        x += step
        if not np.all(np.isfinite(x)) or abs(x[2]) > 100.0:
            return x[:2], np.inf, np.inf
        if np.linalg.norm(step) < 1e-8:
            break
    offset = points - x[:2]
    distance = np.maximum(np.linalg.norm(offset, axis=1), 1e-12)
    jacobian = np.column_stack([-offset / distance[:, None], -np.ones(len(points))])
    residual = distance - x[2]
    variance = max(float(residual @ residual) / max(len(points) - 3, 1), noise_floor**2)
    covariance = variance * np.linalg.pinv(jacobian.T @ jacobian)
    return x[:2], abs(float(x[2])), float(np.sqrt(max(covariance[2, 2], 0.0)))


def chord_length(distances, angles) -> float:
    """dist(r_min, r_max) by the law of cosines between a segment's end cells (A.4)."""
    d_a, d_b = float(distances[0]), float(distances[-1])
    return float(np.sqrt(max(d_a**2 + d_b**2 - 2.0 * d_a * d_b * np.cos(angles[-1] - angles[0]), 0.0)))


def central_cell(angles) -> int:
    """A.4 c_ang: position of the cell whose angle is nearest the segment's (circular) mean angle."""
    angles = np.asarray(angles, dtype=float)
    mean = np.arctan2(np.sin(angles).sum(), np.cos(angles).sum())
    return int(np.argmin(np.abs(np.angle(np.exp(1j * (angles - mean))))))


def paper_centre(distances, angles, radius: float) -> np.ndarray:
    """A.4 robot centre: (c_dis + rho) (cos c_ang, sin c_ang), c_ang the central cell's angle."""
    c = central_cell(angles)
    return (float(distances[c]) + radius) * np.array([np.cos(angles[c]), np.sin(angles[c])])


# ---------------------------------------------------------------------------------------------
# A.4 recognition: segments


@dataclass(frozen=True)
class Segment:
    """One recognised piece of the sweep.

    cells: cell indices in sweep order (may wrap across +-pi); kind: 'robot' | 'border' |
    'unknown'; centre: robot centre (2,) or None; endpoints: (2, 2) ends of a border line (the
    first and last point projected on the fitted line) or None; chord: A.4 chord (m);
    rms: residual of the accepted fit (m, inf for 'unknown').
    """

    cells: np.ndarray
    kind: str
    centre: np.ndarray | None = None
    endpoints: np.ndarray | None = None
    chord: float = 0.0
    rms: float = float("inf")


def _fits(points, distances, angles, params: ObservationParams):
    """(chord, line fit, circle fit or None when the chord rules a single robot out)."""
    chord = chord_length(distances, angles)
    line = fit_line(points)
    circle = None
    if chord <= 2.0 * params.robot_radius + params.chord_tolerance:
        start = paper_centre(distances, angles, params.robot_radius)
        circle = fit_circle_known_radius(points, params.robot_radius, start)
    return chord, line, circle


def classify_segment(cells, measurement: IrMeasurement, params: ObservationParams) -> Segment | None:
    """A.4 for one segment: 'robot', 'border', 'unknown', or None = split it (fits neither).

    Rule (choice, argued in the module docstring): line fits and circle does not -> border;
    circle of radius rho fits (chord <= 2 rho + tol, and no ray looks through the fitted disc,
    :func:`_disc_is_plausible`) and line does not -> robot; fewer than min_segment_cells ->
    'unknown'. Both fit (a short, nearly straight piece: part of an occluded or distant robot,
    or a sliver of wall): both models have two parameters, so the smaller residual decides, but
    a robot only if the disc is wholly within d_max and at least one end of the segment is free
    (the next cell returns nothing or something farther). A wall sliver seen between two nearer
    robots has no free end, and a disc behind it would pass the visibility check (the robots
    hide its flanks): such a piece stays 'unknown', because a phantom neighbour on a wall pulls
    the lattice into it, while a missed sliver of an occluded robot costs little (a nearer
    robot hides it).
    """
    cells = np.asarray(cells)
    if len(cells) < params.min_segment_cells:
        return Segment(cells, "unknown")
    distances, angles = measurement.distances[cells], measurement.angles[cells]
    points = measurement.points[cells]
    chord, line, circle = _fits(points, distances, angles, params)
    line_ok = line.rms <= params.fit_tolerance
    circle_ok = circle is not None and circle.rms <= params.fit_tolerance
    if circle_ok:
        circle_ok = _disc_is_plausible(cells, points, circle, measurement, params)
    if circle_ok and not line_ok:
        return Segment(cells, "robot", centre=circle.centre, chord=chord, rms=circle.rms)
    if line_ok and not circle_ok:
        along = (points[[0, -1]] - line.point) @ line.direction
        endpoints = line.point + along[:, None] * line.direction
        return Segment(cells, "border", endpoints=endpoints, chord=chord, rms=line.rms)
    if line_ok and circle_ok:
        circle_better = circle.rms < line.rms
        within_range = np.linalg.norm(circle.centre) + params.robot_radius <= params.d_max
        if circle_better and within_range and _free_ends(cells, measurement, params.visibility_tolerance) >= 1:
            return Segment(cells, "robot", centre=circle.centre, chord=chord, rms=circle.rms)
        return Segment(cells, "unknown", chord=chord)
    return None


def _disc_is_plausible(cells, points, circle: CircleFit, measurement: IrMeasurement, params: ObservationParams) -> bool:
    """Visibility and size checks of a robot hypothesis (choice for A.4, see ObservationParams).

    No ray may look through the fitted disc or miss it. An arc of >= 4 cells also tells its own
    radius (a truncated arc only less precisely): if even radius + 2 s.e. is below
    min_radius_ratio * rho the disc is smaller than a robot (a target outside the camera's
    view, whose flanks may fall between two cells). Up to max_unseen_end_cells missing returns right next to the segment
    are forgiven as dropped edge cells, but only when the arc is confidently bigger than a
    target (radius - 2 s.e. > target_radius): a missing flank is what a smaller disc looks like.
    """
    seen_through, unseen, unseen_at_ends = disc_contradictions(
        circle.centre,
        params.robot_radius - params.visibility_margin,
        measurement,
        params.visibility_tolerance,
        params.d_max,
        cells,
    )
    if seen_through or unseen or unseen_at_ends > params.max_unseen_end_cells:
        return False
    size_confirmed = False
    if len(cells) >= 4:
        _, radius, radius_se = fit_circle_free_radius(points, circle.centre, params.robot_radius)
        if radius + 2.0 * radius_se < params.min_radius_ratio * params.robot_radius:
            return False
        size_confirmed = radius - 2.0 * radius_se > params.target_radius
    return unseen_at_ends == 0 or size_confirmed


def _free_ends(cells: np.ndarray, measurement: IrMeasurement, tolerance: float) -> int:
    """How many ends of a segment are not bounded by a nearer surface (0, 1 or 2).

    An end is free if the next cell outside the segment returned nothing or returned farther
    than the end cell (+ tolerance): nothing in front hides what lies beyond that end.
    """
    k = measurement.cells
    free = 0
    for end, outside in ((cells[0], (cells[0] - 1) % k), (cells[-1], (cells[-1] + 1) % k)):
        if not measurement.had_return[outside]:
            free += 1
        elif measurement.valid[outside] and measurement.distances[outside] > measurement.distances[end] + tolerance:
            free += 1
    return free


def _prefix_line_sse(points: np.ndarray) -> np.ndarray:
    """sse[j] = TLS line residual sum of squares of points[:j+1], all prefixes in O(n)."""
    n = np.arange(1, len(points) + 1, dtype=float)
    x, y = points[:, 0], points[:, 1]
    mx, my = np.cumsum(x) / n, np.cumsum(y) / n
    cxx = np.cumsum(x * x) / n - mx**2
    cyy = np.cumsum(y * y) / n - my**2
    cxy = np.cumsum(x * y) / n - mx * my
    smallest = 0.5 * (cxx + cyy) - np.sqrt(0.25 * (cxx - cyy) ** 2 + cxy**2)
    return n * np.maximum(smallest, 0.0)


def _best_split(cells: np.ndarray, measurement: IrMeasurement, params: ObservationParams) -> int:
    """Split position j (left = cells[:j]) minimising the two parts' best single-model SSE.

    A part's cost is min(line SSE, circle SSE); the circle is only tried for parts whose chord
    allows a single robot. Line SSEs of all prefixes/suffixes come from cumulative sums.
    """
    points = measurement.points[cells]
    distances, angles = measurement.distances[cells], measurement.angles[cells]
    n, m = len(cells), params.min_segment_cells
    left_line = _prefix_line_sse(points)  # index j-1 -> cells[:j]
    right_line = _prefix_line_sse(points[::-1])[::-1]  # index j -> cells[j:]
    diameter = 2.0 * params.robot_radius + params.chord_tolerance

    def circle_sse(part: slice) -> float:
        if chord_length(distances[part], angles[part]) > diameter:
            return np.inf
        p, d, a = points[part], distances[part], angles[part]
        fit = fit_circle_known_radius(p, params.robot_radius, paper_centre(d, a, params.robot_radius), iterations=10)
        return len(p) * fit.rms**2

    best_j, best_cost = m, np.inf
    for j in range(m, n - m + 1):
        left = min(left_line[j - 1], circle_sse(slice(0, j)))
        right = min(right_line[j], circle_sse(slice(j, n)))
        if left + right < best_cost:
            best_j, best_cost = j, left + right
    return best_j


def _explain(cells: np.ndarray, measurement: IrMeasurement, params: ObservationParams) -> list[Segment]:
    """Recursive split (choice for A.4): classify; if nothing fits, split at the best point."""
    segment = classify_segment(cells, measurement, params)
    if segment is not None:
        return [segment]
    if len(cells) < 2 * params.min_segment_cells:
        return [Segment(cells, "unknown", chord=chord_length(measurement.distances[cells], measurement.angles[cells]))]
    j = _best_split(cells, measurement, params)
    pieces = _explain(cells[:j], measurement, params) + _explain(cells[j:], measurement, params)
    return _absorb_into_robots(pieces, measurement, params)


def _absorb_into_robots(pieces: list[Segment], measurement: IrMeasurement, params: ObservationParams) -> list[Segment]:
    """Give a robot piece its non-robot neighbour pieces when the union is still that robot.

    The greedy split can leave a disc's flank (a few steep cells) as a separate short 'border'
    or 'unknown' piece; re-joining it whenever the union still classifies as a robot restores
    the arc (and keeps those cells from being reported as wall).
    """
    changed = True
    while changed:
        changed = False
        for i, piece in enumerate(pieces):
            if piece.kind != "robot":
                continue
            for j in (i - 1, i + 1):
                if 0 <= j < len(pieces) and pieces[j].kind != "robot":
                    cells = np.concatenate([pieces[j].cells, piece.cells] if j < i else [piece.cells, pieces[j].cells])
                    union = classify_segment(cells, measurement, params)
                    if union is not None and union.kind == "robot":
                        pieces[min(i, j)] = union
                        del pieces[max(i, j)]
                        changed = True
                        break
            if changed:
                break
    return pieces


def _merge_duplicate_robots(
    segments: list[Segment], measurement: IrMeasurement, params: ObservationParams
) -> list[Segment]:
    """Merge robot segments whose centres are closer than rho (choice, beyond docs/algorithms.md).

    Two real robots are at least 2 rho apart, so two centres within rho are one disc whose arc
    was cut (a dropped cell, a split in the wrong place); the union is refitted.
    """
    robots = [s for s in segments if s.kind == "robot"]
    others = [s for s in segments if s.kind != "robot"]
    merged = True
    while merged:
        merged = False
        for a in range(len(robots)):
            for b in range(a + 1, len(robots)):
                if np.linalg.norm(robots[a].centre - robots[b].centre) < params.robot_radius:
                    cells = np.concatenate([robots[a].cells, robots[b].cells])
                    start = 0.5 * (robots[a].centre + robots[b].centre)
                    fit = fit_circle_known_radius(measurement.points[cells], params.robot_radius, start)
                    keep = robots[a] if robots[a].rms <= robots[b].rms else robots[b]
                    centre, rms = (fit.centre, fit.rms) if np.isfinite(fit.rms) else (keep.centre, keep.rms)
                    chord = max(robots[a].chord, robots[b].chord)
                    robots[a] = Segment(cells, "robot", centre=centre, chord=chord, rms=rms)
                    del robots[b]
                    merged = True
                    break
            if merged:
                break
    return others + robots


# ---------------------------------------------------------------------------------------------
# A.5 targets


@dataclass(frozen=True)
class TargetObservation:
    """Located targets (docs/algorithms.md A.5), robot frame.

    positions (m, 2); ranges (m,) centre distances; bearings (m,); class_ids (m,) int;
    from_ir (m,) bool: range from the IR (else from the apparent size); cells (K,) bool: the
    IR cells explained by a target disc (taken out of robot recognition).
    """

    positions: np.ndarray
    ranges: np.ndarray
    bearings: np.ndarray
    class_ids: np.ndarray
    from_ir: np.ndarray
    cells: np.ndarray


def _wrap(angle):
    return np.angle(np.exp(1j * np.asarray(angle, dtype=float)))


def locate_targets(
    bearings,
    ranges_from_size,
    sweep,
    angles,
    class_ids=None,
    target_radius: float = 0.11,
    range_tolerance: float = 0.3,
    cell_tolerance: float = 0.04,
    continuity_margin: float = 0.06,
) -> TargetObservation:
    """Target positions from camera bearings and IR / size ranges (docs/algorithms.md A.5, paper §3, §4.2).

    bearings (m,) rad from the camera (image column), ranges_from_size (m,) centre distances
    from the apparent size; sweep (K,) updated IR distances (0 = no return) at angles (K,).

    Range (choice, a more robust form of "the IR cell at that bearing"): every valid cell whose
    ray passes within target_radius / 2 of the bearing line at the size range (the central part
    of the disc, where a small bearing error changes little) gives a centre distance
    c = D cos(delta) + sqrt(rho_t^2 - D^2 sin^2(delta)) (the far intersection: the centre is behind
    the surface); the ones within range_tolerance (relative) of the size range are consistent and
    their median is the range. One dropped or occluded cell therefore does not throw the IR
    range away. No consistent cell (occluded, out of IR range) -> the size-based range.

    The IR range is only taken if the surface it came from ends, on at least one side, where
    the target disc ends: the contiguous run of returns within target_radius + cell_tolerance of
    the candidate centre must be followed, on one side at least, by no return or by a return
    farther than continuity_margin beyond that circle. Otherwise the IR is looking at something
    wider at a similar range (a wall, or a robot in front of the target on the same bearing) and
    the size-based range is used.

    Known limit: a robot in front of the target on the same bearing, at a range within
    range_tolerance of the size-based range and narrow enough at that range, is taken for the
    target's IR return (that robot is then also taken out of the robot set).

    cells marks that run: the returns of an IR-located target's disc. That is how a target seen
    by the IR is kept out of the robot set. A target located by size only explains no cells
    (the IR does not see it where the camera does).
    """
    sweep = np.asarray(sweep, dtype=float).reshape(-1)
    angles = np.asarray(angles, dtype=float).reshape(-1)
    bearings = np.asarray(bearings, dtype=float).reshape(-1)
    size_ranges = np.broadcast_to(np.asarray(ranges_from_size, dtype=float), bearings.shape)
    ids = np.zeros(len(bearings), dtype=int) if class_ids is None else np.asarray(class_ids, dtype=int).reshape(-1)
    valid = sweep > 0.0
    ray = np.column_stack([np.cos(angles), np.sin(angles)])
    returns = sweep[:, None] * ray

    ranges = size_ranges.astype(float).copy()
    from_ir = np.zeros(len(bearings), dtype=bool)
    cells = np.zeros(len(sweep), dtype=bool)
    for t, (bearing, size_range) in enumerate(zip(bearings, size_ranges)):
        delta = _wrap(angles - bearing)
        lateral = sweep * np.sin(delta)
        central = valid & (np.cos(delta) > 0.0) & (np.abs(lateral) <= 0.5 * target_radius)
        nearest = int(np.argmin(np.abs(delta)))
        central[nearest] = central[nearest] or (valid[nearest] and np.cos(delta[nearest]) > 0.0)
        radicand = target_radius**2 - lateral**2
        with np.errstate(invalid="ignore"):
            centre_range = sweep * np.cos(delta) + np.sqrt(np.where(radicand >= 0.0, radicand, np.nan))
        agrees = np.abs(centre_range - size_range) <= range_tolerance * size_range
        consistent = central & np.isfinite(centre_range) & agrees
        if not np.any(consistent):
            continue
        candidate = float(np.median(centre_range[consistent]))
        centre = candidate * np.array([np.cos(bearing), np.sin(bearing)])
        on_disc = valid & (np.linalg.norm(returns - centre, axis=1) <= target_radius + cell_tolerance)
        run = _run_around(on_disc, int(np.flatnonzero(consistent)[np.argmin(np.abs(delta[consistent]))]))
        if not _surface_ends_beside(run, returns, valid, centre, target_radius + cell_tolerance + continuity_margin):
            continue  # the surface at that range goes on past the disc's flanks: a wall or a robot
        ranges[t] = candidate
        from_ir[t] = True
        cells[run] = True
    positions = ranges[:, None] * np.column_stack([np.cos(bearings), np.sin(bearings)])
    return TargetObservation(positions, ranges, bearings.copy(), ids, from_ir, cells)


def _run_around(mask: np.ndarray, seed: int) -> np.ndarray:
    """Cell indices of the circular run of True in mask that contains cell seed (empty if False)."""
    k = len(mask)
    if not mask[seed]:
        return np.zeros(0, dtype=int)
    if mask.all():
        return np.arange(k)
    start = seed
    while mask[(start - 1) % k]:
        start = (start - 1) % k
    end = seed
    while mask[(end + 1) % k]:
        end = (end + 1) % k
    return (start + np.arange((end - start) % k + 1)) % k


def _surface_ends_beside(
    run: np.ndarray, returns: np.ndarray, valid: np.ndarray, centre: np.ndarray, reach: float
) -> bool:
    """True if at least one cell next to the run has no return or a return farther than reach from centre."""
    if len(run) == 0:
        return False
    k = len(valid)
    for outside in ((run[0] - 1) % k, (run[-1] + 1) % k):
        if not valid[outside] or np.linalg.norm(returns[outside] - centre) > reach:
            return True
    return False


def _no_targets(cells: int) -> TargetObservation:
    none = np.zeros(0)
    return TargetObservation(
        np.zeros((0, 2)), none, none, none.astype(int), none.astype(bool), np.zeros(cells, dtype=bool)
    )


# ---------------------------------------------------------------------------------------------
# The observation function


@dataclass(frozen=True)
class ObservationResult:
    """Output O_i of the observation function (docs/algorithms.md A), robot frame.

    robot_centres (n, 2); border_points (p, 2) all border returns; border_segments (b, 2, 2)
    ends of the fitted wall lines; cell_labels (K,) int8 (CELL_*); segments: every recognised
    piece; targets: the located targets; measurement: the updated sweep the result came from.
    """

    robot_centres: np.ndarray
    border_points: np.ndarray
    border_segments: np.ndarray
    cell_labels: np.ndarray
    segments: tuple[Segment, ...]
    targets: TargetObservation
    measurement: IrMeasurement = field(repr=False)

    @property
    def obstacle_points(self) -> np.ndarray:
        """Every valid return (q, 2), whatever it is: the input of collision avoidance (B)."""
        return self.measurement.points[self.measurement.valid]


def recognise(
    measurement: IrMeasurement,
    params: ObservationParams = ObservationParams(),
    targets: TargetObservation | None = None,
) -> ObservationResult:
    """Segmentation and recognition of an UPDATED sweep (docs/algorithms.md A.3-A.4, with A.5 cells removed).

    Target cells are treated as "no return" for segmentation, so the robot or wall next to a
    target is cut cleanly at the target's edge. Safety net: a robot centre closer than rho to an
    IR-located target centre is dropped (the two discs would overlap by more than rho_t).
    """
    targets = _no_targets(measurement.cells) if targets is None else targets
    usable = measurement.valid & ~targets.cells
    cut = segment_cuts(measurement.distances, usable, params.edge_threshold, params.edge_threshold_rel)
    segments: list[Segment] = []
    for cells in segment_sweep(usable, cut):
        segments.extend(_explain(cells, measurement, params))
    segments = _merge_duplicate_robots(segments, measurement, params)

    located = targets.positions[targets.from_ir]
    kept = []
    for segment in segments:
        if segment.kind == "robot" and len(located):
            if np.min(np.linalg.norm(located - segment.centre, axis=1)) < params.robot_radius:
                segment = Segment(segment.cells, "unknown", chord=segment.chord)
        kept.append(segment)
    segments = sorted(kept, key=lambda segment: int(segment.cells[0]))

    labels = np.full(measurement.cells, CELL_NO_RETURN, dtype=np.int8)
    labels[usable] = CELL_UNKNOWN
    labels[targets.cells] = CELL_TARGET
    for segment in segments:
        labels[segment.cells] = {"robot": CELL_ROBOT, "border": CELL_BORDER}.get(segment.kind, CELL_UNKNOWN)
    robots = [s.centre for s in segments if s.kind == "robot"]
    borders = [s for s in segments if s.kind == "border"]
    points = measurement.points
    return ObservationResult(
        robot_centres=np.array(robots, dtype=float).reshape(-1, 2),
        border_points=points[labels == CELL_BORDER],
        border_segments=np.array([s.endpoints for s in borders], dtype=float).reshape(-1, 2, 2),
        cell_labels=labels,
        segments=tuple(segments),
        targets=targets,
        measurement=measurement,
    )


def observe(
    ranges,
    params: ObservationParams = ObservationParams(),
    target_bearings=(),
    target_ranges_from_size=(),
    target_class_ids=None,
    angles=None,
) -> ObservationResult:
    """The whole observation function (docs/algorithms.md A.1-A.5) on one RAW sweep (K,).

    Targets come from the camera (bearing, size-based range, class id); their IR returns are
    located and removed before robot recognition. Use :func:`recognise` on a sweep that has
    already been through :func:`update_measurement` (e.g. the ir_scanner node's output), so the
    calibration is not applied twice.
    """
    measurement = measurement_arrays(ranges, params.d_min, params.d_max, angles)
    measurement = update_measurement(
        measurement,
        params.calibration_offset,
        params.calibration_scale,
        params.d_min,
        params.d_max,
        params.dropout_fill_tolerance,
    )
    targets = locate_targets(
        target_bearings,
        target_ranges_from_size,
        measurement.distances,
        measurement.angles,
        target_class_ids,
        params.target_radius,
        params.target_range_tolerance,
        params.target_cell_tolerance,
    )
    return recognise(measurement, params, targets)

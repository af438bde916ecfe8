"""A.4 recognition of the segments of a sweep (docs/algorithms.md A.3-A.4, with the A.5 cells removed).

Per segment: line fit (border) vs. known-radius circle fit (robot), splitting of segments that fit
neither (touching robots, corners, a robot just in front of a wall); robot pieces re-absorb their
flanks and duplicate robots are merged. :func:`recognise` labels every cell and returns the
:class:`ObservationResult` O_i. The choices are argued in the package docstring
(:mod:`swarm_tracking.core.observation`) and where they are made.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from swarm_tracking.core.observation.fits import (
    CircleFit,
    chord_between,
    chord_length,
    disc_contradictions,
    fit_circle_free_radius,
    fit_circle_known_radius,
    fit_line,
    paper_centre,
    row_norms,
    run_middle,
    vector_norm,
)
from swarm_tracking.core.observation.measurement import IrMeasurement
from swarm_tracking.core.observation.params import ObservationParams
from swarm_tracking.core.observation.segmentation import segment_cuts, segment_sweep
from swarm_tracking.core.observation.targets import TargetObservation

#: Per-cell labels in :attr:`ObservationResult.cell_labels`.
CELL_NO_RETURN = 0  # invalid cell (no return, or removed by the update step)
CELL_UNKNOWN = 1  # a return that is neither a recognised robot nor border (too short, ambiguous)
CELL_BORDER = 2  # arena wall
CELL_ROBOT = 3  # a neighbour robot's surface
CELL_TARGET = 4  # a camera-confirmed target's surface

SEGMENT_KINDS = ("robot", "border", "unknown")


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


def _fits(points, distances, angles, params: ObservationParams, middle: int | None = None):
    """(chord, line fit, circle fit or None when the chord rules a single robot out); ``middle``: run_middle."""
    chord = chord_length(distances, angles)
    line = fit_line(points)
    circle = None
    if chord <= 2.0 * params.robot_radius + params.chord_tolerance:
        start = paper_centre(distances, angles, params.robot_radius, middle)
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
    chord, line, circle = _fits(points, distances, angles, params, run_middle(cells, measurement))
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
        within_range = vector_norm(circle.centre) + params.robot_radius <= params.d_max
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


#: A chord this close to the diameter (m) is decided by :func:`chord_between` itself; farther, the array form decides.
_CHORD_GUARD = 1e-9


def _chords_within(
    distances: np.ndarray, angles: np.ndarray, d_list: list, a_list: list, m: int, n: int, diameter: float
) -> tuple[list[bool], list[bool]]:
    """Whether chord_between(cells[:j]) and chord_between(cells[j:]) are <= diameter, for j = m..n-m.

    Speed (issue 9), exact: the chords of all prefixes and suffixes in a few array operations
    (law of cosines, as chord_between); they differ from chord_between's floats by a few ulp at
    most (numpy's square and cos on arrays against pow and cos on one value), so only a chord
    within _CHORD_GUARD of the diameter is recomputed by chord_between, and every decision is the
    same as chord_between's.
    """
    j = np.arange(m, n - m + 1)
    d0, d_end, a0, a_end = distances[0], distances[n - 1], angles[0], angles[n - 1]
    left_far, right_near = distances[j - 1], distances[j]
    left = np.sqrt(np.maximum(d0 * d0 + left_far * left_far - 2.0 * d0 * left_far * np.cos(angles[j - 1] - a0), 0.0))
    right = np.sqrt(
        np.maximum(right_near * right_near + d_end * d_end - 2.0 * right_near * d_end * np.cos(a_end - angles[j]), 0.0)
    )
    left_may, right_may = (~(left > diameter)).tolist(), (~(right > diameter)).tolist()  # NaN: may, as there
    for i in np.flatnonzero(np.abs(left - diameter) <= _CHORD_GUARD).tolist():
        stop = m + i
        left_may[i] = not chord_between(d_list[0], d_list[stop - 1], a_list[0], a_list[stop - 1]) > diameter
    for i in np.flatnonzero(np.abs(right - diameter) <= _CHORD_GUARD).tolist():
        start = m + i
        right_may[i] = not chord_between(d_list[start], d_list[n - 1], a_list[start], a_list[n - 1]) > diameter
    return left_may, right_may


def _best_split(cells: np.ndarray, measurement: IrMeasurement, params: ObservationParams) -> int:
    """Split position j (left = cells[:j]) minimising the two parts' best single-model SSE.

    A part's cost is min(line SSE, circle SSE); the circle is only tried for parts whose chord
    allows a single robot. Line SSEs of all prefixes/suffixes come from cumulative sums.
    """
    points = measurement.points[cells]
    distances, angles = measurement.distances[cells], measurement.angles[cells]
    n, m = len(cells), params.min_segment_cells
    left_line = _prefix_line_sse(points).tolist()  # index j-1 -> cells[:j]
    right_line = _prefix_line_sse(points[::-1])[::-1].tolist()  # index j -> cells[j:]
    diameter = 2.0 * params.robot_radius + params.chord_tolerance
    # Python floats of the end cells (speed, issue 9): the chords come out the same (chord_between)
    d_list, a_list = distances.tolist(), angles.tolist()
    # which parts may be one robot (chord <= diameter): cells[:j] for j = m..n-m, cells[j:] likewise
    left_may, right_may = _chords_within(distances, angles, d_list, a_list, m, n, diameter)

    def circle_sse(start: int, stop: int) -> float:
        p, d, a = points[start:stop], distances[start:stop], angles[start:stop]
        centre = paper_centre(d, a, params.robot_radius, run_middle(cells[start:stop], measurement))
        fit = fit_circle_known_radius(p, params.robot_radius, centre, iterations=10)
        return len(p) * fit.rms**2

    best_j, best_cost = m, np.inf
    for j in range(m, n - m + 1):
        left = min(left_line[j - 1], circle_sse(0, j)) if left_may[j - m] else left_line[j - 1]
        right = min(right_line[j], circle_sse(j, n)) if right_may[j - m] else right_line[j]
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
                centre_a, centre_b = robots[a].centre, robots[b].centre
                assert centre_a is not None and centre_b is not None  # a robot segment has its centre
                if vector_norm(centre_a - centre_b) < params.robot_radius:
                    cells = np.concatenate([robots[a].cells, robots[b].cells])
                    start = 0.5 * (centre_a + centre_b)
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
# The observation result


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
    params: ObservationParams | None = None,
    targets: TargetObservation | None = None,
) -> ObservationResult:
    """Segmentation and recognition of an UPDATED sweep (docs/algorithms.md A.3-A.4, with A.5 cells removed).

    Target cells are treated as "no return" for segmentation, so the robot or wall next to a
    target is cut cleanly at the target's edge. Safety net: a robot centre closer than rho to an
    IR-located target centre is dropped (the two discs would overlap by more than rho_t).
    """
    params = ObservationParams() if params is None else params
    targets = TargetObservation.empty(measurement.cells) if targets is None else targets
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
            if np.min(row_norms(located - segment.centre)) < params.robot_radius:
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

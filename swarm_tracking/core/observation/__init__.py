"""The observation function: IR sweep -> neighbour robot centres, arena border, located targets.

docs/algorithms.md A (paper §3.1, Fig. 3). Everything is in the robot's own frame (REP-103: x
forward, y left, robot centre at the origin). A sweep is K ranges; cell k looks along
``-pi + k 2 pi / K`` (the LaserScan convention of :mod:`swarm_tracking.core.sensors`) and holds
the distance from the robot centre to the first surface, 0 = no return.

Pipeline (each step a plain function in its own module of this package, :func:`observe` runs them
all; the package re-exports every public name):

- A.1 (``measurement``) :func:`measurement_arrays` - distance and angle arrays, validity d_min <= D <= d_max.
- A.2 (``measurement``) :func:`update_measurement` - per-cell calibration, fill single dropped cells inside a
  surface, drop isolated single-cell returns.
- A.3 (``segmentation``) :func:`edge_gradient`, :func:`segment_sweep` - circular 1-D Sobel, cuts at strong edges
  and valid/invalid transitions (wrap-around at +-pi included).
- A.4 (``fits``, ``recognition``) :func:`recognise` - per segment: chord by the law of cosines, line fit (border) vs.
  known-radius circle fit (robot), splitting of segments that fit neither (touching robots,
  corners, a robot just in front of a wall).
- A.5 (``targets``) :func:`locate_targets` - camera bearing + IR (or size-based) range; the IR cells of a
  target the camera sees are taken out before recognition, so it is not counted as a robot.

Parameters of every step: :class:`ObservationParams` (``params``).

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

from swarm_tracking.core.observation.fits import (
    CircleFit,
    LineFit,
    central_cell,
    chord_length,
    disc_contradictions,
    fit_circle_free_radius,
    fit_circle_known_radius,
    fit_line,
    paper_centre,
)
from swarm_tracking.core.observation.measurement import (
    IrMeasurement,
    cell_angles,
    measurement_arrays,
    update_measurement,
)
from swarm_tracking.core.observation.params import ObservationParams
from swarm_tracking.core.observation.recognition import (
    CELL_BORDER,
    CELL_NO_RETURN,
    CELL_ROBOT,
    CELL_TARGET,
    CELL_UNKNOWN,
    SEGMENT_KINDS,
    ObservationResult,
    Segment,
    classify_segment,
    recognise,
)
from swarm_tracking.core.observation.segmentation import edge_gradient, segment_cuts, segment_sweep
from swarm_tracking.core.observation.targets import TargetObservation, locate_targets, partly_occluded

__all__ = [
    "CELL_BORDER",
    "CELL_NO_RETURN",
    "CELL_ROBOT",
    "CELL_TARGET",
    "CELL_UNKNOWN",
    "SEGMENT_KINDS",
    "CircleFit",
    "IrMeasurement",
    "LineFit",
    "ObservationParams",
    "ObservationResult",
    "Segment",
    "TargetObservation",
    "cell_angles",
    "central_cell",
    "chord_length",
    "classify_segment",
    "disc_contradictions",
    "edge_gradient",
    "fit_circle_free_radius",
    "fit_circle_known_radius",
    "fit_line",
    "locate_targets",
    "measurement_arrays",
    "observe",
    "paper_centre",
    "partly_occluded",
    "recognise",
    "segment_cuts",
    "segment_sweep",
    "update_measurement",
]


def observe(
    ranges,
    params: ObservationParams | None = None,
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
    params = ObservationParams() if params is None else params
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

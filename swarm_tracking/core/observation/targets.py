"""A.5 targets: camera bearing + IR (or size-based) range (docs/algorithms.md A.5, paper §3, §4.2).

The IR cells of a target the camera sees are marked, so recognition (A.4) takes them out and the
target is not counted as a robot."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from swarm_tracking.core.geometry import wrap_angle_unit_circle
from swarm_tracking.core.observation.fits import row_norms, vector_norm


@dataclass(frozen=True)
class TargetObservation:
    """Located targets (docs/algorithms.md A.5), robot frame.

    positions (m, 2); ranges (m,) centre distances; bearings (m,); class_ids (m,) int;
    from_ir (m,) bool: range from the IR (else from the apparent size); cells (K,) bool: the
    IR cells explained by a target disc (taken out of robot recognition); occluded (m,) bool: a
    recognised neighbour stands on the target's line of sight (:func:`partly_occluded`; all False
    until recognition has run, ``nodes.observation.observe_scan``).
    """

    positions: np.ndarray
    ranges: np.ndarray
    bearings: np.ndarray
    class_ids: np.ndarray
    from_ir: np.ndarray
    cells: np.ndarray
    occluded: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=bool))

    def __post_init__(self) -> None:
        if len(self.occluded) != len(self.bearings):  # not given: nothing known to stand in the way
            object.__setattr__(self, "occluded", np.zeros(len(self.bearings), dtype=bool))

    @classmethod
    def empty(cls, cells: int) -> TargetObservation:
        """No target located in a sweep of ``cells`` cells."""
        none = np.zeros(0)
        return cls(np.zeros((0, 2)), none, none, none.astype(int), none.astype(bool), np.zeros(cells, dtype=bool))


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
    returns = None  # the return points (K, 2), computed for the first consistent target only

    ranges = size_ranges.astype(float).copy()
    from_ir = np.zeros(len(bearings), dtype=bool)
    cells = np.zeros(len(sweep), dtype=bool)
    for t, (bearing, size_range) in enumerate(zip(bearings, size_ranges)):
        delta = wrap_angle_unit_circle(angles - bearing)
        cos_delta = np.cos(delta)  # once (speed, issue 9): the same array each use
        lateral = sweep * np.sin(delta)
        central = valid & (cos_delta > 0.0) & (np.abs(lateral) <= 0.5 * target_radius)
        nearest = int(np.argmin(np.abs(delta)))
        central[nearest] = central[nearest] or (valid[nearest] and np.cos(delta[nearest]) > 0.0)
        radicand = target_radius**2 - lateral**2
        with np.errstate(invalid="ignore"):
            centre_range = sweep * cos_delta + np.sqrt(np.where(radicand >= 0.0, radicand, np.nan))
        agrees = np.abs(centre_range - size_range) <= range_tolerance * size_range
        consistent = central & np.isfinite(centre_range) & agrees
        if not np.any(consistent):
            continue
        if returns is None:
            returns = sweep[:, None] * np.column_stack([np.cos(angles), np.sin(angles)])
        candidate = float(np.median(centre_range[consistent]))
        centre = candidate * np.array([np.cos(bearing), np.sin(bearing)])
        on_disc = valid & (row_norms(returns - centre) <= target_radius + cell_tolerance)
        run = _run_around(on_disc, int(np.flatnonzero(consistent)[np.argmin(np.abs(delta[consistent]))]))
        if not _surface_ends_beside(run, returns, valid, centre, target_radius + cell_tolerance + continuity_margin):
            continue  # the surface at that range goes on past the disc's flanks: a wall or a robot
        ranges[t] = candidate
        from_ir[t] = True
        cells[run] = True
    positions = ranges[:, None] * np.column_stack([np.cos(bearings), np.sin(bearings)])
    return TargetObservation(positions, ranges, bearings.copy(), ids, from_ir, cells)


def partly_occluded(
    positions,
    robot_centres,
    robot_radius: float = 0.185,
    target_radius: float = 0.11,
    margin: float = 0.0,
) -> np.ndarray:
    """(m,) bool: which located targets a neighbour partly hides (docs/algorithms.md A.5, "Occlusion").

    positions (m, 2) target centres, robot_centres (n, 2) the recognised neighbours, both in
    base_link. A target is flagged if some neighbour nearer than it (centre range below the
    target's) covers part of its angular extent: the bearing between the two centres is below
    asin((robot_radius + margin) / d_n) + asin(target_radius / d_t), the half-widths of the
    neighbour's disc (widened by ``margin``) and of the target's disc as the robot sees them.
    Such a target's camera blob is cut and its IR return may be the neighbour's, so its
    measurement can be off by more than the filter's noise model says (core.ekf
    ``occluded_measurement``). margin < 0 shrinks the neighbour's disc (at -robot_radius only a
    neighbour centre right on the target's extent flags).
    """
    targets = np.asarray(positions, dtype=float).reshape(-1, 2)
    centres = np.asarray(robot_centres, dtype=float).reshape(-1, 2)
    flagged = np.zeros(len(targets), dtype=bool)
    if not len(targets) or not len(centres):
        return flagged
    d_t = row_norms(targets)
    d_n = row_norms(centres)
    b_t = np.arctan2(targets[:, 1], targets[:, 0])
    b_n = np.arctan2(centres[:, 1], centres[:, 0])
    half_t = np.arcsin(np.clip(target_radius / np.maximum(d_t, 1e-9), 0.0, 1.0))
    half_n = np.arcsin(np.clip((robot_radius + margin) / np.maximum(d_n, 1e-9), 0.0, 1.0))
    separation = np.abs(wrap_angle_unit_circle(b_n[None, :] - b_t[:, None]))
    nearer = d_n[None, :] < d_t[:, None]
    return np.any(nearer & (separation < half_n[None, :] + half_t[:, None]), axis=1)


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
        if not valid[outside] or vector_norm(returns[outside] - centre) > reach:
            return True
    return False

"""Target tracking: which target a robot follows and which two neighbours it forms its triangle with.

docs/algorithms.md C (paper §4.2, Fig. 5). Everything is in the robot's own frame (REP-103, robot at
the origin r_i = 0, heading h = +x unless the caller says otherwise). Inputs are what the
observation function (docs/algorithms.md A) returns: neighbour centres and located targets.

Decision order (C.1-C.4):

1. targets visible -> f_k = unit(g_k) / d_k^2, follow the largest |f_k| ('target');
   s1 = nearest neighbour in A(f_max), else the virtual point r_v = d_v unit(f_max);
2. no target -> s1 = nearest neighbour in A(h) ('heading'), else nearest anywhere in the
   sensing boundary ('nearest'), else nothing ('search');
3. s2 = argmin over the other neighbours j of |r_s1 - r_j| + |r_j - r_i|.

With several targets (C.6, choice beyond the paper) :class:`TargetAssignment` may override step 1's
choice: each robot pairs the targets it remembers with itself and its neighbours, nearest pairs first,
and follows the target it is given (``followed_index``), leading towards it while it is far
(``followed_leads_beyond``).

:func:`tracking_goal` turns the decision into the next position r_ti (docs/algorithms.md C.5 / B) and
:func:`search_velocity` is the 'search' behaviour.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from swarm_tracking.core.interaction import close_returns, interaction_goal, single_neighbour_goal

#: Distances below this (m) are treated as zero when a direction is needed.
_TINY = 1e-9
#: cosines of bearing this close count as equally aligned (:func:`_tie_break`)
_ALIGNMENT_TIE = 0.05

MODES = ("target", "heading", "nearest", "search")
#: which neighbours A(f_max) holds (:func:`choose_neighbours`): the paper's half disc, or those nearer the target
AHEAD_RULES = ("half_plane", "nearer_target")
#: what a robot does when it and its s1 take each other as s1 (:func:`mutual_s1`): the paper's nothing, the one
#: nearer the target takes r_v instead, or both do
MUTUAL_S1_RULES = ("keep", "nearer_virtual", "both_virtual")
#: how a robot picks its target among several (:class:`TargetAssignment`): the nearest-pair assignment over
#: itself and its neighbours, or the paper's per-tick 1/d^2 alone
TARGET_CHOICES = ("assignment", "preference")


@dataclass(frozen=True)
class TrackingDecision:
    """One tick's choice (docs/algorithms.md C). Positions are (2,) arrays in the robot frame.

    mode: 'target' | 'heading' | 'nearest' | 'search' (see module docstring).
    target_index / target_position: the followed target (index into the targets given), or None.
    force: f_max (2,), the gravitational preference of that target, or None.
    s1, s1_index, s1_is_virtual: first neighbour (index into the neighbours given; None for
    the virtual point r_v), None in 'search'.
    s2, s2_index: second neighbour or None (no other neighbour in the sensing boundary).
    """

    mode: str
    target_index: int | None
    target_position: np.ndarray | None
    force: np.ndarray | None
    s1: np.ndarray | None
    s1_index: int | None
    s1_is_virtual: bool
    s2: np.ndarray | None
    s2_index: int | None


def gravitational_preference(targets) -> tuple[np.ndarray, int | None]:
    """Preference vectors f_k = (1 / d_k^2) unit(g_k - r_i) (docs/algorithms.md C.1, paper §4.2 Fig. 5a).

    targets (m, 2) in the robot frame. Returns (f (m, 2), index of the largest |f_k| or None if
    m = 0). |f_k| = 1/d_k^2 is largest for the nearest target; ties go to the lower index
    (argmax). A target at the robot's own position (d = 0, which the sensors cannot produce)
    gets an infinite preference along +x rather than NaN.
    """
    targets = np.asarray(targets, dtype=float).reshape(-1, 2)
    if len(targets) == 0:
        return np.zeros((0, 2)), None
    distance = np.linalg.norm(targets, axis=1)
    at_robot = distance <= _TINY
    safe = np.where(at_robot, 1.0, distance)
    direction = np.where(at_robot[:, None], [1.0, 0.0], targets / safe[:, None])
    magnitude = np.where(at_robot, np.inf, 1.0 / safe**2)
    with np.errstate(invalid="ignore"):  # 0 * inf at a target on the robot: masked to 0 below
        forces = np.where(direction != 0.0, direction * magnitude[:, None], 0.0)
    return forces, int(np.argmax(magnitude))


def half_disc_mask(points, direction, sensing_range: float = np.inf, half_angle: float = np.pi / 2) -> np.ndarray:
    """Which points (n,) lie in A(direction): the part of the sensing disc facing ``direction``.

    docs/algorithms.md C.2/C.3 (paper §4.2 Fig. 5b, 5c: "SB unified with the upper half plane in the
    direction of f_max / h"). A point is in A if the angle between p and direction is below
    ``half_angle`` (pi/2: the half disc, p . direction > 0 strictly, so a neighbour exactly
    abeam is not ahead) and |p| <= sensing_range. A zero direction gives an empty area.
    """
    points = np.asarray(points, dtype=float).reshape(-1, 2)
    direction = np.asarray(direction, dtype=float).reshape(2)
    if not np.all(np.isfinite(direction)):  # the infinite preference of a target at the robot: its axis
        direction = np.where(np.isinf(direction), np.sign(direction), 0.0)
    norm = np.linalg.norm(direction)
    if norm <= _TINY:
        return np.zeros(len(points), dtype=bool)
    distance = np.linalg.norm(points, axis=1)
    ahead = points @ (direction / norm) > np.cos(half_angle) * distance
    if half_angle >= np.pi / 2:
        ahead &= points @ direction > 0.0
    return ahead & (distance <= sensing_range)


def _counter_clockwise_first(candidates: np.ndarray, points: np.ndarray, direction: np.ndarray) -> int:
    q = points[candidates]
    angle = np.mod(np.arctan2(q[:, 1] * direction[0] - q[:, 0] * direction[1], q @ direction), 2 * np.pi)
    return int(candidates[np.argmin(angle)])


def _tie_break(
    candidates: np.ndarray, cost: np.ndarray, points: np.ndarray, direction, tolerance: float, rule: str = "aligned"
) -> int:
    """Among the candidates whose cost is within ``tolerance`` of the least: with rule 'aligned'
    the one closest in bearing to ``direction`` (mirror images about it, equal to _ALIGNMENT_TIE:
    the first counter-clockwise), with rule 'ccw' the first counter-clockwise from it; the plain
    argmin without a direction or a tolerance.

    (choice; the paper is silent on ties) In a lattice a robot's neighbours sit at the same
    distance d_u and its candidate triangles close equally well, so the plain argmin follows the
    sensor noise and flips from tick to tick; each flip moves the goal, and robots chattered at
    the torque limits for seconds in the default scenario. s1 prefers the tied neighbour best
    aligned with f_max (or h); s2 the first counter-clockwise from s1, since its two tied
    candidates are the mirror images about the line to s1. Memoryless (no identifiers, no past
    state), and stable under noise except within the noise of a few boundary configurations.
    """
    best = candidates[np.argmin(cost[candidates])]
    if direction is None or tolerance <= 0:
        return int(best)
    near = candidates[cost[candidates] <= cost[best] + tolerance]
    d = np.asarray(direction, dtype=float).reshape(2)
    norm = np.linalg.norm(d)
    if len(near) == 1 or not norm > _TINY:
        return int(best)
    d = d / norm
    if rule == "ccw":
        return _counter_clockwise_first(near, points, d)
    p = points[near]
    alignment = (p @ d) / np.maximum(np.linalg.norm(p, axis=1), _TINY)
    aligned = near[alignment >= alignment.max() - _ALIGNMENT_TIE]
    return int(aligned[0]) if len(aligned) == 1 else _counter_clockwise_first(aligned, points, d)


def _nearest(points: np.ndarray, mask: np.ndarray, direction=None, tolerance: float = 0.0) -> int | None:
    """Index of the nearest point to the origin among mask (ties within ``tolerance`` broken
    towards ``direction``, :func:`_tie_break`), or None."""
    if not np.any(mask):
        return None
    distance = np.linalg.norm(points, axis=1)
    return _tie_break(np.nonzero(mask)[0], distance, points, direction, tolerance)


def second_neighbour(neighbours, s1, exclude: int | None = None, tolerance: float = 0.0) -> int | None:
    """s2 = argmin_j |r_s1 - r_j| + |r_j - r_i| over neighbours j != exclude (docs/algorithms.md C.4).

    The shortest path r_i -> r_j -> r_s1 picks the neighbour that closes the tightest triangle
    with r_i and s1 (ties within ``tolerance``: the first counter-clockwise from s1, :func:`_tie_break`).
    Returns an index into neighbours, or None if there is no candidate.
    """
    neighbours = np.asarray(neighbours, dtype=float).reshape(-1, 2)
    cost = np.linalg.norm(neighbours - np.asarray(s1, dtype=float), axis=1) + np.linalg.norm(neighbours, axis=1)
    if exclude is not None:
        cost[exclude] = np.inf
    if len(cost) == 0 or not np.isfinite(cost).any():
        return None
    return _tie_break(np.nonzero(np.isfinite(cost))[0], cost, neighbours, s1, tolerance, rule="ccw")


def same_target_neighbours(neighbours, targets, target_index: int, farther_margin: float = np.inf) -> np.ndarray:
    """Which neighbours (n,) bool the 1/d^2 rule (C.1) sends to ``target_index`` too, as seen from here.

    neighbours (n, 2), targets (m, 2) in the robot frame; each neighbour's preference is the
    nearest of these targets to *its* position (the largest 1/d^2), ties to the lower index as in
    :func:`gravitational_preference`. No message exchange: the robot judges from what it observes.

    farther_margin (m, choice beyond the paper; inf = off): a neighbour farther from the followed
    target than this robot (at the origin) by more than this is taken as bound elsewhere, whether
    or not its target is in view: |g - p_j| - |g| > farther_margin. A neighbour of the same lattice
    is at most its distance |p_j| farther (triangle inequality), so a margin above d_u keeps every
    lattice link; what it drops is a robot well beyond this one on the far side of its target, as
    a robot bound for a target this one does not see is once the targets move apart.
    """
    neighbours = np.asarray(neighbours, dtype=float).reshape(-1, 2)
    targets = np.asarray(targets, dtype=float).reshape(-1, 2)
    if len(neighbours) == 0 or len(targets) == 0:
        return np.ones(len(neighbours), dtype=bool)
    distance = np.linalg.norm(neighbours[:, None, :] - targets[None, :, :], axis=-1)
    same = np.argmin(distance, axis=1) == target_index
    if np.isfinite(farther_margin):
        same &= distance[:, target_index] - np.linalg.norm(targets[target_index]) <= farther_margin
    return same


def mutual_s1(
    neighbours, s1_index: int, target_position, candidates, sensing_range: float, tolerance: float = 0.0
) -> bool:
    """Whether neighbour ``s1_index`` would take this robot as *its* s1, judged from here (no messages).

    docs/algorithms.md C.2 (choice, beyond the paper; issue 10). The target g is seen by both, so the
    neighbour's preference direction is g - p_j: this robot (the origin) is in the neighbour's A(f_max)
    when (0 - p_j) . (g - p_j) > 0 and |p_j| <= sensing_range, and it is the neighbour's s1 when no other
    of ``candidates`` (bool (n,), the neighbours that count here) lies in that half disc nearer to p_j by
    more than ``tolerance``. Neighbours this robot cannot see are not judged, so it is an estimate.
    """
    neighbours = np.asarray(neighbours, dtype=float).reshape(-1, 2)
    p_j = neighbours[s1_index]
    direction = np.asarray(target_position, dtype=float).reshape(2) - p_j
    to_me = -p_j
    own = float(np.linalg.norm(to_me))
    if own > sensing_range or not to_me @ direction > 0.0:
        return False
    others = np.asarray(candidates, dtype=bool).copy()
    others[s1_index] = False
    relative = neighbours[others] - p_j
    in_front = (relative @ direction > 0.0) & (np.linalg.norm(relative, axis=1) < own - tolerance)
    return not bool(np.any(in_front))


def choose_neighbours(
    neighbours,
    targets,
    heading=(1.0, 0.0),
    d_u: float = 1.0,
    sensing_range: float = 2.5,
    virtual_distance: float | None = None,
    target_half_angle: float = np.pi / 2,
    tie_tolerance: float = 0.0,
    split_targets: bool = False,
    ahead_rule: str = "half_plane",
    mutual_rule: str = "keep",
    split_margin: float = np.inf,
    virtual_cap: float | None = None,
    followed_index: int | None = None,
    followed_leads_beyond: float | None = None,
) -> TrackingDecision:
    """The tracking function's choice of target, s1 and s2 for one tick (docs/algorithms.md C.1-C.4).

    target_half_angle: half-angle of A(f_max); pi/2 is the paper's half disc (default).
    tie_tolerance (m): neighbours this close to the nearest (and s2 candidates this close to the
    shortest path) count as tied, and the one closest in bearing to f_max (or h) is taken
    (:func:`_tie_break`; s2: the first counter-clockwise from s1); 0 = the plain argmin.

    neighbours (n, 2): observed robot centres; targets (m, 2): located targets, both in the robot
    frame. Neighbours beyond sensing_range (the sensing boundary SB) are ignored. Targets are
    not range-filtered here: what is visible is the observation function's call (the camera
    sees farther than the IR SB). virtual_distance d_v defaults to d_u (docs/algorithms.md C.2 choice).

    split_targets (choice, beyond the paper): s1 and s2 are taken only among the neighbours that the
    same 1/d^2 rule gives the same target (:func:`same_target_neighbours`, from this robot's view of
    the targets), so a swarm facing targets that move apart splits into one lattice per target
    instead of a robot staying tied to a neighbour that follows the other target. False: every
    neighbour in the sensing boundary counts (the paper's C.2-C.4).
    split_margin (m; inf = off, the split by visible targets alone): with split_targets, also drop
    the neighbours farther from the followed target than this robot by more than this, even with
    only that target in view (``farther_margin`` of :func:`same_target_neighbours`; docs/algorithms.md
    C, "Split by target").

    virtual_cap (m; None = off, the paper's r_v at d_v whatever the target's distance): r_v no farther
    than |g| - virtual_cap from the robot (never nearer than the robot itself), so the virtual point
    does not pass the target: with 0 it stops at the target's centre, and a front robot whose s1 is
    r_v holds its triangle with the target as the third vertex, d_u from it. Measured worse than the pull
    (docs/algorithms.md C.5: no pull, d_v 3 d_u, cap 0: red's p95 2.03 m on seed 1, the slow target's nearest
    robot 1.31 m), so off.

    ahead_rule (docs/algorithms.md C.2, explored in issue 10): which neighbours A(f_max) holds.
    'half_plane' is the paper's half disc (default); 'nearer_target' keeps of it only the neighbours
    nearer the followed target than this robot by more than ``tie_tolerance`` (the disc
    |g - p| < |g| lies inside the half plane and tends to it for a far target), so the robot nearest
    its target is always a front robot. With the half plane two robots side by side behind a target
    take each other as s1 and nobody's s1 is r_v: in the default scenario the blue group of 6 held
    1.2-1.5 m off blue for 40 s, its back row pressed against the wall. 'nearer_target' closes the
    group in, but its lattice never converged (mean error 0.1-0.2 from 20 to 55 s, seed 1 through
    swarm_launch), so it stays off.

    mutual_rule (docs/algorithms.md C.2, choice beyond the paper, issue 10): what happens when the s1
    of A(f_max) would take this robot as its own s1 (:func:`mutual_s1`), the stall in which neither
    has r_v. 'keep' is the paper's (nothing); 'nearer_virtual': the one of the two nearer the target
    (|g| < |g - p_s1|) takes r_v instead, so it is a front robot; 'both_virtual': both do. Default scenario,
    60 s, seeds 1 / 2 / 3 (docs/algorithms.md C.2; bench/floor_tracking.py, whose ground truth is the
    launcher's): 'nearer_virtual' converged at 50.9 s / never / 54.5 s against 58.2 s / never / 40.1 s
    with 'keep', blue nearer on all three, red no better, 0 contacts; on three_targets it had 26
    robot-wall contacts against 1. 'both_virtual' touched a wall (swarm_launch, seed 1). So the
    default stays the paper's 'keep', here and in config/robot.yaml.

    followed_index (choice beyond the paper; None = the paper's largest 1/d^2): the row of ``targets`` to
    follow, :class:`TargetAssignment`'s (docs/algorithms.md C.6). followed_leads_beyond (m; None = never):
    with followed_index, while that target is farther than this, s1 is r_v whoever is in A(f_max): the
    robot given a target leads towards it, so the neighbours it is tied to (who may follow another
    target) cannot hold it back, and it gets the front robots' pull (``attraction_robots: front``).
    Within that distance the paper's rule again, so the lattice round the target converges.
    """
    if ahead_rule not in AHEAD_RULES:
        raise ValueError(f"ahead_rule must be one of {AHEAD_RULES}, got {ahead_rule!r}")
    if mutual_rule not in MUTUAL_S1_RULES:
        raise ValueError(f"mutual_rule must be one of {MUTUAL_S1_RULES}, got {mutual_rule!r}")
    neighbours = np.asarray(neighbours, dtype=float).reshape(-1, 2)
    targets = np.asarray(targets, dtype=float).reshape(-1, 2)
    in_boundary = np.linalg.norm(neighbours, axis=1) <= sensing_range
    forces, target_index = gravitational_preference(targets)
    if followed_index is not None:
        target_index = int(followed_index)
    if split_targets and target_index is not None and (len(targets) > 1 or np.isfinite(split_margin)):
        in_boundary &= same_target_neighbours(neighbours, targets, target_index, split_margin)

    s1_index: int | None = None
    s1: np.ndarray | None = None
    target_position = force = None
    if target_index is not None:
        mode = "target"
        force = forces[target_index]
        target_position = targets[target_index].copy()
        ahead = in_boundary & half_disc_mask(neighbours, force, sensing_range, target_half_angle)
        if (
            followed_index is not None
            and followed_leads_beyond is not None
            and np.linalg.norm(target_position) > followed_leads_beyond
        ):
            ahead[:] = False
        if ahead_rule == "nearer_target":
            to_target = np.linalg.norm(neighbours - target_position, axis=1)
            ahead &= to_target < np.linalg.norm(target_position) - tie_tolerance
        s1_index = _nearest(neighbours, ahead, force, tie_tolerance)
        if (
            s1_index is not None
            and mutual_rule != "keep"
            and mutual_s1(neighbours, s1_index, target_position, in_boundary, sensing_range, tie_tolerance)
            and (
                mutual_rule == "both_virtual"
                or np.linalg.norm(target_position) < np.linalg.norm(target_position - neighbours[s1_index])
            )
        ):
            s1_index = None  # this robot leads the pair: r_v is its s1
        if s1_index is None:  # nobody ahead: the virtual point r_v pulls the triangle forward
            d_v = d_u if virtual_distance is None else float(virtual_distance)
            if virtual_cap is not None:
                d_v = min(d_v, max(float(np.linalg.norm(target_position)) - float(virtual_cap), 0.0))
            norm = np.linalg.norm(force)
            unit_force = force / norm if np.isfinite(norm) and norm > 0 else np.array([1.0, 0.0])
            s1 = d_v * unit_force
    else:
        mode = "heading"
        s1_index = _nearest(
            neighbours, in_boundary & half_disc_mask(neighbours, heading, sensing_range), heading, tie_tolerance
        )
        if s1_index is None:
            mode = "nearest"
            s1_index = _nearest(neighbours, in_boundary, heading, tie_tolerance)
        if s1_index is None:
            mode = "search"

    if s1_index is not None:
        s1 = neighbours[s1_index].copy()
    s2_index = None
    if s1 is not None:
        candidates = np.where(in_boundary)[0]
        exclude_local = None
        if s1_index is not None:
            exclude_local = int(np.searchsorted(candidates, s1_index))
        local = second_neighbour(neighbours[candidates], s1, exclude_local, tie_tolerance)
        s2_index = None if local is None else int(candidates[local])
    return TrackingDecision(
        mode=mode,
        target_index=target_index,
        target_position=target_position,
        force=None if force is None else force.copy(),
        s1=s1,
        s1_index=s1_index,
        s1_is_virtual=s1 is not None and s1_index is None,
        s2=None if s2_index is None else neighbours[s2_index].copy(),
        s2_index=s2_index,
    )


#: the front robot's goal (s1 = r_v): the paper's triangle with r_v and s2, or the lone robot's goal
FRONT_GOALS = ("triangle", "target")


def tracking_goal(
    decision: TrackingDecision, d_u: float, target_position=None, front_goal: str = "triangle"
) -> np.ndarray | None:
    """Next position r_ti (2,) for a decision (docs/algorithms.md C.5 -> B), or None in 'search'.

    - s1 and s2: the local interaction goal of B (with r_v as s1 the triangle drifts to the target).
    - ``front_goal`` 'target' (choice, beyond the paper; default 'triangle', the paper's): a front
      robot (s1 = r_v) leaves s2 out and takes the lone robot's goal below, d_u short of its
      target; its neighbours still take it as their s1 and build the lattice on it. Measured
      (docs/algorithms.md C.5, "The front robot's tension"): with the triangle, C.5's pull and the
      front robot's one real link balance (seed 2, 20 s: lattice term -0.168 m, pull +0.174 m), so
      that link stays stretched (1.37 -> 1.12 m over 15-35 s) and the lattice error above 0.05.
    - only a virtual s1 (no neighbour at all, a target in view): (choice; the B rule is undefined
      with one vertex) the point on the line to the target at d_u short of it, so a lone robot
      heads for its target and holds d_u from it, the side it would keep to a neighbour. Aiming
      at r_v itself (d_u ahead, whatever the distance) drove a lone robot into its target until
      the IR repulsion stopped it (robot-target contacts in the default scenario). Without the
      target position (``target_position`` or the decision's), r_v.
    - only a real s1: hold the link at d_u (:func:`interaction.single_neighbour_goal`, choice).
    """
    if front_goal not in FRONT_GOALS:
        raise ValueError(f"front_goal must be one of {FRONT_GOALS}, got {front_goal!r}")
    if decision.s1 is None:
        return None
    if decision.s2 is not None and not (decision.s1_is_virtual and front_goal == "target"):
        return interaction_goal(decision.s1, decision.s2, d_u)
    if decision.s1_is_virtual:
        g = decision.target_position if target_position is None else target_position
        if g is not None:
            g = np.asarray(g, dtype=float).reshape(2)
            distance = float(np.linalg.norm(g))
            if distance > _TINY:
                return g / distance * (distance - d_u)
        return np.asarray(decision.s1, dtype=float).copy()
    return single_neighbour_goal(decision.s1, d_u)


def target_attraction(target_position, gain: float, stop_distance: float) -> np.ndarray:
    """Gravitation-like pull (2,) towards the followed target, added to the interaction goal.

    (choice, beyond docs/algorithms.md C.5) With the virtual point alone the lattice does not reach a
    target: a front robot whose s1 is r_v and whose s2 sits 60 deg off the target direction at
    d_u is already in an equilateral triangle with them and stops, and with the half disc two
    front robots can also take each other as s1 (measured: 7 robots stalled 3.4 m short of a
    slow target, and moved away from it with a 45 deg A(f_max)). So every robot that sees its
    target adds ``gain * unit(g) * clip(|g| - stop_distance, 0, 1)`` (m) to its goal: the robots
    that see the target pull, the lattice keeps the others with them, and the pull fades out
    within ``stop_distance`` so they gather around the target instead of piling onto it. In the
    same kinematic test the swarm's centroid then ends 0.55 m from the target.
    """
    g = np.asarray(target_position, dtype=float).reshape(2)
    distance = float(np.linalg.norm(g))
    if distance <= _TINY:
        return np.zeros(2)
    return gain * g / distance * float(np.clip(distance - stop_distance, 0.0, 1.0))


#: how keep_standoff moves a goal the target is in the way of
STANDOFF_PATHS = ("radial", "tangent")


def keep_standoff(goal, target_position, min_distance: float, path: str = "radial") -> np.ndarray:
    """The goal (2,) kept out of the disc of ``min_distance`` around the target (robot frame).

    (choice, beyond docs/algorithms.md C.5; the paper does not say how close a tracker may get)
    min_distance is a centre distance: robot radius + target radius + the standoff.

    - ``path`` 'radial' (the default): a goal inside the disc is put on its rim along the line from
      the target through the goal (through the robot when the goal sits on the target), so neither
      the lattice nor the pull nor the feed-forward's goal asks a robot to touch its target. A goal
      outside is returned unchanged.
    - ``path`` 'tangent' (choice): the robot moves straight at its goal, so what matters is the
      segment from the robot (the origin) to the goal. When that segment enters the disc, the goal
      turns onto the tangent from the robot to the rim on the goal's side (the left one when the
      goal lies on the line to the target), with the goal's length: a straight move along it never
      enters the disc, and the next tick bends it round. Measured (docs/algorithms.md C.5, "The
      standoff's path"): with 'radial' a goal just past the target's centre lands on the rim's far
      side, and the robot drives through the target to reach it (default seed 4, 45.9 s, with a 60°
      A(f_max), the gate 0.07, gain 2 and the pull at 1.0 m: 2 robot–target contacts, 0 with
      'tangent'). A robot already inside the disc gets the radial rule.
    """
    if path not in STANDOFF_PATHS:
        raise ValueError(f"path must be one of {STANDOFF_PATHS}, got {path!r}")
    goal = np.asarray(goal, dtype=float).reshape(2)
    g = np.asarray(target_position, dtype=float).reshape(2)
    if path == "tangent":
        to_target = float(np.linalg.norm(g))
        length = float(np.linalg.norm(goal))
        if to_target > min_distance and length > _TINY:
            along = float(np.clip(np.dot(g, goal) / (length * length), 0.0, 1.0))
            if float(np.linalg.norm(g - along * goal)) >= min_distance:
                return goal  # the straight move stays clear of the disc
            side = 1.0 if float(g[0] * goal[1] - g[1] * goal[0]) >= 0.0 else -1.0
            half_angle = side * math.asin(min_distance / to_target)
            c, s = math.cos(half_angle), math.sin(half_angle)
            u = g / to_target
            return length * np.array([c * u[0] - s * u[1], s * u[0] + c * u[1]])
    offset = goal - g
    distance = float(np.linalg.norm(offset))
    if distance >= min_distance:
        return goal
    if distance <= _TINY:
        offset, distance = -g, float(np.linalg.norm(g))
        if distance <= _TINY:
            return goal
    return g + offset / distance * min_distance


def retreat_blocked(obstacle_points, direction, within: float, half_angle: float = math.pi / 3) -> bool:
    """Whether an IR return closer than ``within`` lies within ``half_angle`` of ``direction``.

    obstacle_points (n, 2) IR returns in the robot frame (zero-length = no return, ignored);
    direction (2,) the way the robot would retreat (:func:`step_aside` passes the target's
    velocity). A zero direction blocks nothing.
    """
    points, ranges = close_returns(obstacle_points, within)
    d = np.asarray(direction, dtype=float).reshape(2)
    length = float(np.linalg.norm(d))
    if length <= _TINY or not len(ranges):
        return False
    cosine = points @ (d / length) / ranges
    return bool(np.any(cosine >= math.cos(half_angle)))


def step_aside(target_position, target_velocity, clearance: float, horizon: float) -> np.ndarray:
    """The goal offset (2,) that takes the robot out of its approaching target's path (robot frame).

    (choice, beyond the paper; docs/algorithms.md C.6 "The survey's count") The servo feeds the
    target's velocity forward (eq. 2), so a robot ahead of its target retreats with it; once a wall or
    a neighbour stops that retreat, the target runs into it. With r = -p the robot relative to the
    target at p moving at v (v_hat = v / |v|), along = v_hat . r and the offset from the target's
    path l = r - along v_hat: when the target comes towards the robot (along > 0), will reach it
    within ``horizon`` s (along <= |v| horizon + clearance) and passes closer than ``clearance``
    (|l| < clearance), the offset is (clearance - |l|) l / |l|: sideways, to the path's edge, on the
    robot's side (the left of v when the robot is on the path). Otherwise 0.

    Measured (docs/algorithms.md C.6 "The survey's count"; fast_line seed 2, ``survey_turn: odometry``):
    a target at 0.29 m/s drove robot_4 at the left wall, the wall's push drove the robot back into the
    target, and they touched (2 robot-target contacts; 0 with this, and 0 on all 35 runs of C.6).
    local_interaction applies it only where :func:`retreat_blocked` holds: applied everywhere (with
    the guard's nearest returns at 10°), default seed 5 converged at 38.40 s instead of 18.30 s and the
    crossing's seed 1 ended at a mean error of 0.209.

    target_position (2,), target_velocity (2,) m/s over the floor in the robot's axes (the
    estimator's), clearance m (centre distance: robot + target radius + standoff), horizon s
    (<= 0: off).
    """
    p = np.asarray(target_position, dtype=float).reshape(2)
    v = np.asarray(target_velocity, dtype=float).reshape(2)
    speed = float(np.linalg.norm(v))
    if not horizon > 0.0 or speed <= _TINY:
        return np.zeros(2)
    v_hat = v / speed
    along = float(-p @ v_hat)
    if along <= 0.0 or along > speed * horizon + clearance:
        return np.zeros(2)
    offset = -p - along * v_hat
    distance = float(np.linalg.norm(offset))
    if distance >= clearance:
        return np.zeros(2)
    side = offset / distance if distance > _TINY else np.array([-v_hat[1], v_hat[0]])
    return (clearance - distance) * side


def search_velocity(
    time_since_lost: float,
    heading=(1.0, 0.0),
    angular_speed: float = 0.8,
    forward_speed: float = 0.2,
    rotate_turns: float = 1.0,
) -> tuple[np.ndarray, float]:
    """The 'search' behaviour (docs/algorithms.md C.3): rotate in place, then move along the heading.

    A pure function of the time since the robot last saw anything (s), so the caller keeps the
    only state (when it lost sight). For the first ``rotate_turns`` full turns (2 pi rotate_turns /
    angular_speed s) the robot turns in place at angular_speed (the IR and camera sweep the
    surroundings); afterwards it drives along ``heading`` (unit, robot frame) at forward_speed
    without turning. Returns (linear velocity (2,) m/s in the robot frame, angular velocity rad/s).
    """
    rotate_time = 2.0 * np.pi * rotate_turns / angular_speed if angular_speed > 0 else 0.0
    if time_since_lost < rotate_time:
        return np.zeros(2), float(angular_speed)
    heading = np.asarray(heading, dtype=float).reshape(2)
    norm = np.linalg.norm(heading)
    direction = heading / norm if norm > _TINY else np.array([1.0, 0.0])
    return forward_speed * direction, 0.0


def nearest_pair_assignment(distance) -> np.ndarray:
    """Greedy nearest-pair assignment: (n,) int, each robot's target index or -1.

    distance (n, m): robot i's distance to target k. The closest robot–target pair is matched first,
    then the closest of the pairs left, and so on until robots or targets run out (ties: the lower
    robot, then the lower target). Every target gets a robot when n >= m; the other robots get -1.
    Greedy rather than optimal (Hungarian): the closest pair is always matched, so the target nearest
    to some robot stays with that robot (docs/algorithms.md C.6).
    """
    distance = np.asarray(distance, dtype=float)
    n, m = distance.shape
    assigned = np.full(n, -1, dtype=int)
    robot_of, target_of = np.divmod(np.arange(n * m), max(m, 1))
    taken = np.zeros(m, dtype=bool)
    for pair in np.lexsort((target_of, robot_of, distance.ravel())):
        r, k = robot_of[pair], target_of[pair]
        if assigned[r] < 0 and not taken[k]:
            assigned[r], taken[k] = k, True
            if taken.all():
                break
    return assigned


def _rows(values, width: int) -> np.ndarray:
    """values as a float array of rows (k, >= width); None or an empty input gives (0, width)."""
    if values is None:
        return np.zeros((0, width))
    values = np.asarray(values, dtype=float)
    return np.zeros((0, width)) if values.size == 0 else values.reshape(-1, values.shape[-1])


class TargetMemory:
    """The targets seen in the last ``memory_s`` seconds, in the robot frame (docs/algorithms.md C.6).

    The camera sees 90 deg, so a robot facing one target loses the others. Each remembered target
    keeps its last seen position, carried by the robot's own motion (the odometry's body twist) and
    taken as still; a target seen again is overwritten, one unseen for longer than ``memory_s`` is
    forgotten. Keyed by class id (the target's appearance, as the float the messages carry; robots have no
    identities).

    A sighting farther than the remembered target by more than ``recede_margin`` + ``recede_speed``
    times its age is not taken: a ball cut by the image border looks small, so its size-based range is
    too long, and nothing recedes that fast (robot 0.5 m/s, targets 0.3 m/s at most). Measured
    (three_targets, seed 4): at 1.0 s a robot saw a target 0.92 m away at the edge of the view as 6.2 m
    away; remembered there, its lead towards it drove the robot into the real target (2 robot-target
    contacts). Nearer sightings are always taken, so a first sighting too far is corrected by the next.
    """

    def __init__(self, memory_s: float, recede_speed: float = 1.0, recede_margin: float = 0.5) -> None:
        self.memory_s = float(memory_s)
        self.recede_speed = float(recede_speed)
        self.recede_margin = float(recede_margin)
        self._positions: dict[float, np.ndarray] = {}
        self._ages: dict[float, float] = {}

    def update(self, targets, twist, dt: float) -> None:
        """Move the remembered targets by the robot's motion over ``dt`` s, age them, add this tick's.

        targets (m, 3+): x, y in the robot frame and the class id; twist (3,): the robot's body twist
        vx, vy (m/s), wz (rad/s) over the interval, or None (unknown: taken as still). A point fixed on
        the floor at p is, one interval later, R(-wz dt) (p - v dt) in the new robot frame.
        """
        if twist is not None and self._positions:
            vx, vy, wz = (float(c) for c in np.asarray(twist, dtype=float).reshape(3))
            c, s = math.cos(-wz * dt), math.sin(-wz * dt)
            rotation = np.array([[c, -s], [s, c]])
            for cls, p in self._positions.items():
                self._positions[cls] = rotation @ (p - (vx * dt, vy * dt))
        for cls in list(self._ages):
            self._ages[cls] += dt
            if self._ages[cls] > self.memory_s:
                del self._ages[cls], self._positions[cls]
        for row in _rows(targets, 3):
            cls = float(row[2])
            if cls in self._positions:
                limit = float(np.linalg.norm(self._positions[cls])) + self.recede_margin
                if float(np.linalg.norm(row[:2])) > limit + self.recede_speed * self._ages[cls]:
                    continue  # a range too long to be true: keep the remembered one
            self._positions[cls] = row[:2].copy()
            self._ages[cls] = 0.0

    def known(self) -> tuple[np.ndarray, np.ndarray]:
        """(positions (k, 2), class ids (k,)) of every remembered target, in ascending class id."""
        classes = sorted(self._positions)
        return np.array([self._positions[c] for c in classes]).reshape(-1, 2), np.array(classes, dtype=float)

    def position(self, cls: float) -> np.ndarray | None:
        """The remembered position (2,) of class ``cls``, or None."""
        p = self._positions.get(cls)
        return None if p is None else p.copy()


class TargetAssignment:
    """Which target this robot follows when several are in play (docs/algorithms.md C.6; choice beyond §4.2).

    With the paper's 1/d^2 alone every robot follows its nearest target, so a target that is nobody's
    nearest is left behind: in the default scenario with seed 9 red and blue lie in one camera view of
    most robots, every robot chose blue, and red stayed within some robot's sensing boundary 11 % of
    the time. Here each robot assigns, from its own view only (no messages), the targets it remembers
    (:class:`TargetMemory`) to itself and the neighbours it observes (within the IR's range, the sensing
    boundary) by :func:`nearest_pair_assignment`; the target it is given it follows, seen or remembered. A robot
    given none follows the paper's 1/d^2 among the targets in view. Its current target counts
    ``hysteresis`` m nearer to it alone, so two robots about equally near do not swap it tick by tick.

    Every node that must agree on the followed target (target_tracker, nekf_estimator) keeps its own
    instance and steps it on the same inputs, so they agree bit for bit.
    """

    def __init__(self, memory_s: float, hysteresis: float = 0.0) -> None:
        self.memory = TargetMemory(memory_s)
        self.hysteresis = float(hysteresis)
        self.current: float | None = None  # class id of the target this robot was given at the last step
        self._last_stamp_ns: int | None = None
        self._last_twist: np.ndarray | None = None  # what the memory moves by at the next step

    def record_twist(self, twist) -> None:
        """This tick's odometry body twist (3,) vx, vy, wz (None: unknown), which the next :meth:`step`
        takes for the whole interval. The estimator must choose its target before it has this tick's
        twist, so every node steps with the last one."""
        self._last_twist = None if twist is None else np.asarray(twist, dtype=float)

    def step(self, stamp_ns: int, targets, neighbours) -> tuple[np.ndarray, int | None]:
        """One tick: remember, assign, and say which target to follow.

        stamp_ns: this tick's stamp (the interval since the last step is what the memory moves by, at
        the twist of :meth:`record_twist`; none recorded: not moved); targets (m, 3+): this tick's located
        targets (x, y, class id, ...; None: none); neighbours (n, 2+; None: none): robot centres; both in
        the robot frame.

        Returns (targets' (m', 3): this tick's x, y, class id, the assigned target where the memory has
        it (appended when it is out of view); followed: the assigned target's row in targets', or None when this
        robot is given none and the paper's 1/d^2 chooses).
        """
        targets = _rows(targets, 3)[:, :3]
        dt = 0.0 if self._last_stamp_ns is None else max(stamp_ns - self._last_stamp_ns, 0) * 1e-9
        self._last_stamp_ns = stamp_ns
        self.memory.update(targets, self._last_twist, dt)
        positions, classes = self.memory.known()
        neighbours = _rows(neighbours, 2)[:, :2]
        robots = np.vstack([np.zeros((1, 2)), neighbours])
        distance = np.linalg.norm(robots[:, None, :] - positions[None, :, :], axis=-1)
        if self.current is not None and self.current in classes:
            distance[0, int(np.searchsorted(classes, self.current))] -= self.hysteresis
        mine = int(nearest_pair_assignment(distance)[0])
        self.current = None if mine < 0 else float(classes[mine])
        if self.current is None:
            return targets, None
        in_view = np.nonzero(targets[:, 2] == self.current)[0]
        if len(in_view):  # where the memory has it: this sighting, unless its range was too long to be true
            targets = targets.copy()
            targets[in_view[0], :2] = positions[mine]
            return targets, int(in_view[0])
        return np.vstack([targets, np.r_[positions[mine], self.current]]), len(targets)


def target_assignment(target_choice: str, memory_s: float, hysteresis: float) -> TargetAssignment | None:
    """The assignment ``target_choice`` asks for (the nodes' parameters of that name, config/robot.yaml),
    or None for 'preference', the paper's 1/d^2 alone."""
    if target_choice not in TARGET_CHOICES:
        raise ValueError(f"target_choice must be one of {TARGET_CHOICES}, got {target_choice!r}")
    return None if target_choice == "preference" else TargetAssignment(memory_s, hysteresis)

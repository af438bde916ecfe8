"""Local interaction: the move that makes a robot and its two neighbours an equilateral triangle.

docs/algorithms.md B (paper §4.1, Fig. 4, eq. (1)). Everything is in the robot's own frame
(REP-103, x forward, y left) with the robot at the origin, r_i = 0, so no common frame, identity
or communication is needed: a robot only uses the two neighbour positions N_i = {r_s1, r_s2} it
observed itself.

All geometry functions broadcast over leading axes: positions are (..., 2) arrays, so one call
can evaluate many robots (e.g. a whole swarm in a test or a metric) at once.

Degenerate triangles (docs/algorithms.md B leaves them open; never NaN here, always the same answer):

- r_i on the line s1s2 (collinear, including r_i == s1 or s2): n is the LEFT normal of the
  directed line s1 -> s2 (s1 rotated towards s2 by +90 deg). s1 and s2 are labelled (s1 is the
  tracking function's first neighbour, docs/algorithms.md C.2), so this is deterministic.
- s1 == s2 (the line is undefined): the line is taken perpendicular to r_i - s1, i.e.
  n = unit(r_i - s1): the robot backs away from the double point.
- s1 == s2 == r_i: n = +x (the robot's forward axis).
"""

from __future__ import annotations

import numpy as np

#: Below this length (m) a vector is treated as zero when a direction is needed.
_TINY = 1e-12


def _as_points(*points) -> list[np.ndarray]:
    return [np.asarray(p, dtype=float) for p in points]


def _left_normal(v: np.ndarray) -> np.ndarray:
    """v rotated by +90 deg (not normalised)."""
    return np.stack([-v[..., 1], v[..., 0]], axis=-1)


def _unit(v: np.ndarray, fallback: np.ndarray) -> np.ndarray:
    """v / |v| where |v| > _TINY, else the (unit) fallback, broadcast to v's shape."""
    norm = np.linalg.norm(v, axis=-1, keepdims=True)
    safe = np.where(norm > _TINY, norm, 1.0)
    return np.where(norm > _TINY, v / safe, np.broadcast_to(fallback, v.shape))


def side_normal(r_s1, r_s2, r_i=(0.0, 0.0)) -> np.ndarray:
    """Unit normal n (..., 2) of the line s1s2 pointing to the side of r_i (docs/algorithms.md B).

    Degenerate cases follow the module rules (collinear -> left normal of s1 -> s2; s1 == s2 ->
    unit(r_i - s1); all three equal -> +x).
    """
    r_s1, r_s2, r_i = _as_points(r_s1, r_s2, r_i)
    forward = np.array([1.0, 0.0])
    away_from_double_point = _unit(r_i - r_s1, forward)
    line = r_s2 - r_s1
    left = _unit(_left_normal(line), away_from_double_point)  # s1 == s2: fallback normal
    # Which side of s1s2 is r_i on? Ties (collinear) go to the left normal: sign >= 0.
    side = np.where(np.sum((r_i - r_s1) * left, axis=-1, keepdims=True) >= 0.0, 1.0, -1.0)
    return side * left


def interaction_goal(r_s1, r_s2, d_u: float, r_i=(0.0, 0.0)) -> np.ndarray:
    """Next position r_ti (..., 2) of robot i: r_tc + d_c * n (docs/algorithms.md B, paper §4.1, Fig. 4b).

    r_tc is the centroid of <r_i r_s1 r_s2>, n the unit normal of s1s2 on r_i's side and
    d_c = d_u / sqrt(3) the circumradius of the equilateral triangle of side d_u. In the robot's
    own frame r_i = 0 (the default). If <r_i r_s1 r_s2> is equilateral with side d_u, r_ti = r_i.
    """
    r_s1, r_s2, r_i = _as_points(r_s1, r_s2, r_i)
    centroid = (r_i + r_s1 + r_s2) / 3.0
    return centroid + (d_u / np.sqrt(3.0)) * side_normal(r_s1, r_s2, r_i)


def triangle_polar(r_s1, r_s2, r_i=(0.0, 0.0)) -> tuple[np.ndarray, np.ndarray]:
    """The two control parameters of Fig. 4a: (d_i, alpha_i) (docs/algorithms.md B "polar form").

    d_i = |r_i - r_tc|; alpha_i = signed angle (rad, in (-pi, pi]) from n to r_i - r_tc. The
    interaction drives d_i -> d_c = d_u / sqrt(3) and alpha_i -> 0. alpha_i = 0 when d_i = 0.
    (The brief listed a d_u argument; neither value depends on d_u, so it is not taken.)
    """
    r_s1, r_s2, r_i = _as_points(r_s1, r_s2, r_i)
    offset = r_i - (r_i + r_s1 + r_s2) / 3.0
    n = side_normal(r_s1, r_s2, r_i)
    d_i = np.linalg.norm(offset, axis=-1)
    cross = n[..., 0] * offset[..., 1] - n[..., 1] * offset[..., 0]
    alpha_i = np.arctan2(cross, np.sum(n * offset, axis=-1))
    return d_i, alpha_i


def lyapunov(r_i, r_s1, r_s2, d_u: float) -> np.ndarray:
    """V_i = ((d_i - d_c)^2 + alpha_i^2) / 2 (docs/algorithms.md B; paper §4.1 / abstract).

    Zero exactly at the equilateral configuration of side d_u. For three robots with fixed
    neighbours, sum_i V_i does not increase under :func:`motion_command` (tested).
    """
    d_i, alpha_i = triangle_polar(r_s1, r_s2, r_i)
    return 0.5 * ((d_i - d_u / np.sqrt(3.0)) ** 2 + alpha_i**2)


def distance_changes(r_i, r_s1, r_s2, d_u: float) -> np.ndarray:
    """D_i of eq. (1): sum over the three sides of T_i of (dist(r_m, r_n) - d_u)^2 (m^2)."""
    r_i, r_s1, r_s2 = _as_points(r_i, r_s1, r_s2)
    sides = [r_s1 - r_i, r_s2 - r_i, r_s2 - r_s1]
    return sum((np.linalg.norm(side, axis=-1) - d_u) ** 2 for side in sides)


def lattice_error(r_i, r_s1, r_s2, d_u: float) -> np.ndarray:
    """Dimensionless lattice error sqrt(D_i / 3) / d_u (docs/architecture.md §7, eq. (1)): RMS side error / d_u."""
    return np.sqrt(distance_changes(r_i, r_s1, r_s2, d_u) / 3.0) / d_u


def motion_command(goal, gain: float = 1.0, v_max: float = 0.8) -> np.ndarray:
    """Saturated proportional velocity v_i = sat_vmax(k (r_ti - r_i)) with r_i = 0 (docs/algorithms.md B).

    (choice, docs/algorithms.md B: k = 1 /s.) Saturation scales the whole vector, so the direction to
    the goal is kept: this is what keeps the Lyapunov function non-increasing under saturation.
    """
    velocity = gain * np.asarray(goal, dtype=float)
    speed = np.linalg.norm(velocity, axis=-1, keepdims=True)
    scale = np.where(speed > v_max, v_max / np.where(speed > 0.0, speed, 1.0), 1.0)
    return velocity * scale


def close_returns(points, within: float) -> tuple[np.ndarray, np.ndarray]:
    """The IR returns (k, 2) closer than ``within`` to the robot centre, and their ranges (k,).

    points (n, 2) in the robot frame; zero-length points (no return) are left out."""
    points = np.asarray(points, dtype=float).reshape(-1, 2)
    ranges = np.linalg.norm(points, axis=1)
    close = (ranges > _TINY) & (ranges < within)
    return points[close], ranges[close]


def collision_avoidance(points, safety_distance: float, gain: float = 1.0, full_within: float = 0.0) -> np.ndarray:
    """Repulsive velocity (2,) away from IR returns closer than safety_distance (docs/algorithms.md B last bullet).

    points (n, 2) are IR return points in the robot frame (measured from the robot centre, so a
    body touching ours returns at |p| = rho; docs/algorithms.md B's choice 2 rho + margin therefore keeps
    a gap of about rho + margin). Each point closer than the safety distance has penetration
    w = safety_distance - |p| and pushes along -unit(p).

    (choice) The result is gain * max(w) * (sum w_k^2 (-u_k)) / (sum w_k^2): a mean direction weighted
    by the squared penetration, with the magnitude of the deepest penetration. A plain sum would
    scale with the number of cells that hit an object (a wall gives many more cells than a robot),
    and an average would dilute the closest point; this is bounded by gain * safety_distance and
    cancels by itself between symmetric obstacles. Zero-length points (no return) are ignored.
    The weights are squared since 2026-12-24 (docs/algorithms.md C.6): weighted by w alone, a wall's
    many cells 0.3-0.4 m behind a robot outweighed the few of a target 0.2 m in front, and the push
    drove the robot into the target that had pinned it against the wall (three_targets seed 3 with
    the target assignment: 3 robot-target contacts; 0 with w^2, and 0 on the 35 runs of C.6).

    full_within (m; 0 = off; local_interaction passes its ``guard_distance``; choice, since 2026-12-24
    evening): with a return closer than this, the mean direction is made unit length (when it is not
    about 0), so the push keeps gain * max(w) however the obstacles' directions cancel. Measured
    (docs/algorithms.md C.5 "The guard"): a target at 0.29 m/s drove a robot against a wall. The wall's
    push and the target's nearly cancelled, the robot slid along the wall at about 0.2 m/s while the
    target gained on it, and they touched (2 robot-target contacts on each of two seeds; 0 with this).
    """
    points, ranges = close_returns(points, safety_distance)
    if not len(ranges):
        return np.zeros(2)
    penetration = safety_distance - ranges
    away = -points / ranges[:, None]
    weight = penetration**2  # the nearest obstacle first, however many cells a farther one fills
    mean_direction = (weight[:, None] * away).sum(axis=0) / weight.sum()
    length = float(np.linalg.norm(mean_direction))
    if ranges.min() < full_within and length > 1e-3:  # squeezed: keep the strength, not just the way out
        mean_direction = mean_direction / length
    return gain * penetration.max() * mean_direction


def _nearest_returns(directions: np.ndarray, ranges: np.ndarray, within: float) -> np.ndarray:
    """Mask (n,) of the returns no nearer return lies within ``within`` rad of (ties: the first).

    directions (n, 2) unit, ranges (n,). A return ties with an equally near one only where it comes
    first, so a symmetric pair still yields one constraint."""
    cos_within = np.cos(within)
    near_angle = directions @ directions.T >= cos_within  # (n, n), within the window, itself included
    index = np.arange(len(ranges))
    tie_first = (ranges[None, :] == ranges[:, None]) & (index[None, :] < index[:, None])
    nearer = (ranges[None, :] < ranges[:, None]) | tie_first
    return ~np.any(near_angle & nearer, axis=1)


def guard_goal(goal, points, guard_distance: float, nearest_within: float = 0.0, max_passes: int = 8) -> np.ndarray:
    """The goal (2,) with its components towards IR returns closer than guard_distance removed.

    (choice, beyond docs/algorithms.md B: the paper's collision avoidance is only "avoiding collision
    leads to motion") :func:`collision_avoidance` adds a push that the goal can outweigh: the push is
    a penetration-weighted mean, so two obstacles on opposite sides cancel, and the tracking goal
    (its pull and the standoff's tangent) can point into something the camera does not see. Measured
    (docs/algorithms.md C.5, "The guard"): two targets crossing head on at 0.07 m/s each closed on a
    robot that followed one of them. Its goal of 0.2 m along the tangent round its own target pointed
    at the other target, which was outside the camera's view. That goal cancelled the push of 0.18 m,
    and the other target ran into the robot (2 robot-target contacts).

    For each return p_k with |p_k| < guard_distance, with u_k = p_k / |p_k|, the goal g must
    satisfy g . u_k <= 0 (no approach). Alternating projections g <- g - (g . u_k) u_k onto the most
    violated constraint, at most ``max_passes``; a goal no projection frees (closed in on every side)
    becomes 0, leaving the push alone. guard_distance <= 0: the goal unchanged (off).

    nearest_within (rad; 0 = every close return, the default; choice, opt-in since 2026-12-24 late): only
    the returns that no nearer return lies within this angle of constrain the goal, one per round body
    or flat wall. The distance to a convex body's surface shrinks at the rate g . u of the direction u
    to its nearest point, so a move along the tangent, past a ball or along a wall, does not approach
    it; every return of the body's arc forbids that move as well, which a robot squeezed between two
    bodies needs to escape. Measured (docs/algorithms.md C.6, "The survey's count"): a target at
    0.29 m/s drove robot_3 at a neighbour pinned against the wall. The two arcs within 0.3 m forbade
    every move, the push of the nearer neighbour drove robot_3 into the target, and they touched
    (fast_line seed 2 with ``survey_turn: odometry``: 3 robot-target and 1 robot-wall contacts, 2 and 0
    with 10°). With local_interaction's step aside, which removes them all, 10° changes no contact
    count on the 35 runs of C.6, so it is not the default.

    goal (2,), points (n, 2) IR returns in the robot frame (zero-length = no return, ignored).
    """
    goal = np.asarray(goal, dtype=float).reshape(2)
    if not guard_distance > 0.0:
        return goal
    points, ranges = close_returns(points, guard_distance)
    if not len(ranges):
        return goal
    towards = points / ranges[:, None]
    if nearest_within > 0.0:
        towards = towards[_nearest_returns(towards, ranges, nearest_within)]
    guarded = goal.copy()
    for _ in range(max_passes):
        approach = towards @ guarded
        k = int(np.argmax(approach))
        if approach[k] <= 1e-12:
            return guarded
        guarded = guarded - approach[k] * towards[k]
    return guarded if float(np.max(towards @ guarded)) <= 1e-9 else np.zeros(2)


def single_neighbour_goal(r_s1, d_u: float) -> np.ndarray:
    """Goal (2,) when only one real neighbour s1 is known: the point at distance d_u from s1 on
    the line s1 -> r_i (r_i = 0). (choice; docs/algorithms.md B needs two neighbours: holding the one
    link at d_u is the part of the triangle that is still defined.) If r_s1 == r_i the robot
    backs off along -x.
    """
    r_s1 = np.asarray(r_s1, dtype=float)
    towards_s1 = _unit(r_s1, np.array([1.0, 0.0]))
    return r_s1 - d_u * towards_s1

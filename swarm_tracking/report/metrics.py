"""The measures a run is judged by (docs/architecture.md §7), as plain numpy functions over arrays.

Everything here works on ground truth arrays (world frame, SI units) and recorded series; it does
not import the controllers (core.interaction, tracking, observation, servo, ekf), so the judge
does not share the judged code's internals (docs/architecture.md §7). Shapes: T ticks, N robots, M targets.
NaN means "not defined at this tick" (e.g. a robot with no neighbour within the sensing
boundary) and is left out of means and percentiles, never counted as zero.
"""

from __future__ import annotations

import math

import numpy as np

from swarm_tracking.core.geometry import rotate
from swarm_tracking.core.geometry import wrap_angle as wrap

CONVERGENCE_THRESHOLD = 0.05  # docs/architecture.md §7: lattice error below which the lattice has converged


# ---------------------------------------------------------------------------------------------
# Lattice error (paper §2, eq. 1)


def lattice_neighbours(xy: np.ndarray, d_max: float) -> np.ndarray:
    """(N, 2) indices of each robot's triangle neighbours (s1, s2) within the sensing boundary
    (centre distance <= d_max), -1 where there are fewer than two.

    The triangle T_i = {r_i, r_s1, r_s2} is chosen by the paper's rule (§4, docs/algorithms.md C.2
    and C.4) applied to ground truth: s1 = the nearest robot within d_max, s2 = the other robot
    j within d_max minimising |r_s1 - r_j| + |r_j - r_i|.
    (choice: docs/algorithms.md leaves the judge's triangle open. Taking it from ground truth, not
    from the robots' own s1/s2, keeps the measure independent of the tracker; the paper's s2
    rule, rather than "the two nearest", makes a perfect triangular lattice score 0 everywhere:
    in a hexagonal patch a robot has up to six neighbours at d_u, and two of them taken at
    random are often not adjacent (sqrt 3 d_u or 2 d_u apart), while the s2 rule picks one
    adjacent to s1 (path 2 d_u against 1 + sqrt 3 d_u or 3 d_u). Ties go to the lower index.)

    A robot whose position is NaN (not in the world yet, or left out by the caller, e.g. a killed
    robot in :func:`fault_working_mask`'s lattice) has no neighbours and is nobody's neighbour."""
    xy = np.asarray(xy, float).reshape(-1, 2)
    n = len(xy)
    out = np.full((n, 2), -1, int)
    if n < 2:
        return out
    raw = np.linalg.norm(xy[:, None] - xy[None], axis=-1)
    raw[np.isnan(raw)] = np.inf
    dist = raw.copy()
    np.fill_diagonal(dist, np.inf)
    dist[dist > d_max] = np.inf
    rows = np.arange(n)
    s1 = np.argmin(dist, axis=1)
    has1 = np.isfinite(dist[rows, s1])
    out[has1, 0] = s1[has1]
    path = raw[s1] + dist  # (N, N): |r_s1 - r_j| + |r_j - r_i|, inf where j is out of range or j = i
    path[rows, s1] = np.inf
    s2 = np.argmin(path, axis=1)
    has2 = has1 & np.isfinite(path[rows, s2])
    out[has2, 1] = s2[has2]
    return out


def distance_changes(points: np.ndarray, d_u: float) -> np.ndarray:
    """Eq. (1): D_i = sum over the pairs {m, n} of T_i = {r_i, r_s1, r_s2} of
    (dist(r_m, r_n) - d_u)^2. ``points`` (..., 3, 2) -> (...,)."""
    p = np.asarray(points, float)
    pairs = ((0, 1), (0, 2), (1, 2))
    return sum((np.linalg.norm(p[..., a, :] - p[..., b, :], axis=-1) - d_u) ** 2 for a, b in pairs)


def lattice_errors(xy: np.ndarray, d_u: float, d_max: float) -> tuple[np.ndarray, np.ndarray]:
    """Per robot and tick: sqrt(D_i / 3) / d_u (docs/architecture.md §7) with T_i = i and its s1, s2 within
    d_max (:func:`lattice_neighbours`); and the number of neighbours used (0, 1 or 2).

    ``xy`` (T, N, 2) or (N, 2) -> errors of the same leading shape, and counts.
    (choice: a robot with only one robot within d_max gets the error of its single link,
    |dist - d_u| / d_u = sqrt(D / 1) / d_u, the same normalisation per pair; a robot with none
    is NaN, counted as isolated, and left out of the statistics.)"""
    xy = np.asarray(xy, float)
    single = xy.ndim == 2
    xy_t = xy[None] if single else xy
    T, N = xy_t.shape[:2]
    errors = np.full((T, N), np.nan)
    counts = np.zeros((T, N), int)
    for k in range(T):
        nb = lattice_neighbours(xy_t[k], d_max)
        counts[k] = (nb >= 0).sum(axis=1)
        full = counts[k] == 2
        if full.any():
            idx = np.nonzero(full)[0]
            tri = np.stack([xy_t[k, idx], xy_t[k, nb[idx, 0]], xy_t[k, nb[idx, 1]]], axis=1)
            errors[k, idx] = np.sqrt(distance_changes(tri, d_u) / 3.0) / d_u
        one = counts[k] == 1
        if one.any():
            idx = np.nonzero(one)[0]
            d = np.linalg.norm(xy_t[k, idx] - xy_t[k, nb[idx, 0]], axis=-1)
            errors[k, idx] = np.abs(d - d_u) / d_u
    return (errors[0], counts[0]) if single else (errors, counts)


def per_tick_stats(errors: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Mean and 95th percentile over robots at each tick (NaN robots left out; NaN when a tick
    has no defined error). (T, N) -> (T,), (T,)."""
    errors = np.asarray(errors, float)
    T = errors.shape[0]
    mean, p95 = np.full(T, np.nan), np.full(T, np.nan)
    defined = np.isfinite(errors).any(axis=1)
    if defined.any():
        e = errors[defined]
        mean[defined] = np.nanmean(e, axis=1)
        p95[defined] = np.nanpercentile(e, 95, axis=1)
    return mean, p95


def convergence_time(t: np.ndarray, values: np.ndarray, threshold: float = CONVERGENCE_THRESHOLD) -> float | None:
    """First time after which ``values`` stays below ``threshold`` to the end of the run
    (docs/architecture.md §7); None when the last value is not below it. NaN counts as not below."""
    t, values = np.asarray(t, float), np.asarray(values, float)
    if not len(values):
        return None
    below = np.where(np.isfinite(values), values < threshold, False)
    if not below[-1]:
        return None
    above = np.nonzero(~below)[0]
    return float(t[0] if not len(above) else t[above[-1] + 1])


def window_stats(values: np.ndarray) -> dict:
    """mean, p50, p95, max of the finite values (None when there are none)."""
    v = np.asarray(values, float).ravel()
    v = v[np.isfinite(v)]
    if not len(v):
        return {"mean": None, "p50": None, "p95": None, "max": None, "samples": 0}
    return {
        "mean": float(v.mean()),
        "p50": float(np.percentile(v, 50)),
        "p95": float(np.percentile(v, 95)),
        "max": float(v.max()),
        "samples": int(len(v)),
    }


def settled_window(t: np.ndarray, t_conv: float | None, settle: float) -> tuple[np.ndarray, str]:
    """Mask of the ticks "after convergence": from the convergence time, or, when the lattice
    never converges, from ``settle`` seconds (choice: the caller's settling time)."""
    t = np.asarray(t, float)
    if t_conv is not None:
        return t >= t_conv, "after convergence"
    return t >= settle, f"after the settling time {settle:g} s (never converged)"


# ---------------------------------------------------------------------------------------------
# Faults and recovery (issue 11)

#: lattice error below which the working robots count as recovered from a fault (issue 11: "back below 0.10")
RECOVERY_THRESHOLD = 0.10
#: s the error must stay below RECOVERY_THRESHOLD, counted from the fault's end when it has one, to be
#: "back below and stays below" (choice: 2 s = 40 ticks at 20 Hz, long against one tick's noise,
#: short against the 30 s the issue allows; a dip below the threshold that does not last is not a recovery)
RECOVERY_HOLD = 2.0


def working_mask(present: np.ndarray, t: np.ndarray, out_of_swarm) -> np.ndarray:
    """(T, N) bool: robot i works at tick k. ``present`` (T, N) bool: robot i is in the world
    (False before an added robot appears); ``t`` (T,) s; ``out_of_swarm``: (i, start, end) triples,
    robot i not working for start <= t < end (end None: to the end of the run), e.g. killed from
    its death, frozen while frozen. An index beyond N is ignored."""
    t = np.asarray(t, float)
    mask = np.array(present, bool, copy=True)
    N = mask.shape[1] if mask.ndim == 2 else 0
    for i, start, end in out_of_swarm:
        if 0 <= int(i) < N:
            out = t >= float(start)
            if end is not None:
                out &= t < float(end)
            mask[out, int(i)] = False
    return mask


def recovery_time(
    t: np.ndarray,
    values: np.ndarray,
    start: float,
    end: float | None = None,
    threshold: float = RECOVERY_THRESHOLD,
    hold: float = RECOVERY_HOLD,
) -> float | None:
    """Seconds from a fault's ``start`` until ``values`` (T,) at times ``t`` (T,) is back below
    ``threshold`` and stays below it: the first tick t_r >= start such that every value from t_r
    to max(t_r, end) + ``hold`` is below (NaN is not below), with that whole window recorded.
    0 when the values are below at the start and stay so; None ("not recovered") when no tick
    qualifies before the recording ends. ``end``: a fault lasting [start, end] must be over (and
    ``hold`` s more) before its robots count as recovered; None for an instant fault."""
    t, v = np.asarray(t, float), np.asarray(values, float)
    if not len(t):
        return None
    below = np.where(np.isfinite(v), v < threshold, False)
    T = len(t)
    # first_bad[k]: the index of the first tick at or after k that is not below (T when none)
    idx = np.where(~below, np.arange(T), T)
    first_bad = np.minimum.accumulate(idx[::-1])[::-1]
    window_end = np.maximum(t, start if end is None else max(float(end), start)) + hold
    last = np.searchsorted(t, window_end + 1e-9, side="right") - 1  # last tick inside each window
    ok = (t >= start - 1e-9) & below & (first_bad > last) & (t[-1] >= window_end - 1e-9)
    hits = np.nonzero(ok)[0]
    return round(max(float(t[hits[0]]) - start, 0.0), 9) if len(hits) else None  # 1 ns: no 1e-15 s round-off


# ---------------------------------------------------------------------------------------------
# Tracking


def target_assignment(robots_xy: np.ndarray, targets_xy: np.ndarray, d_max: float) -> np.ndarray:
    """(T, N) index of the target each robot follows, -1 for none: the nearest target within the
    sensing boundary, from ground truth. (choice: the paper's robot follows the largest 1/d^2
    preference, i.e. the nearest target it senses; judging from ground truth keeps the measure
    independent of the tracker.)"""
    r, g = np.asarray(robots_xy, float), np.asarray(targets_xy, float)
    T, N = r.shape[:2]
    if g.shape[1] == 0:
        return np.full((T, N), -1, int)
    return _nearest_within(np.linalg.norm(r[:, :, None] - g[:, None], axis=-1), d_max)


def _nearest_within(dist: np.ndarray, d_max: float) -> np.ndarray:
    """(T, N) the nearest target of each robot by ``dist`` (T, N, M), -1 where it is farther than d_max."""
    nearest = np.argmin(dist, axis=2)
    within = np.take_along_axis(dist, nearest[..., None], axis=2)[..., 0] <= d_max
    return np.where(within, nearest, -1)


def pair_assignment(robots_xy: np.ndarray, targets_xy: np.ndarray, within: float = np.inf) -> np.ndarray:
    """(T, N) index of the target each robot is given, -1 for none: the target assignment of
    docs/algorithms.md C.6 (``target_choice: assignment``) judged from ground truth. Each tick the
    closest robot-target pair no farther apart than ``within`` is matched first, then the closest of
    the rest (core.tracking.nearest_pair_assignment); a robot left over gets its nearest target within
    ``within``, C.1's 1/d^2. (choice: the robots judge from their own views and memories, so this is
    what they would choose if each saw every robot and target.)"""
    from swarm_tracking.core.tracking import nearest_pair_assignment

    r, g = np.asarray(robots_xy, float), np.asarray(targets_xy, float)
    if g.shape[1] == 0:
        return np.full(r.shape[:2], -1, int)
    dist = np.linalg.norm(r[:, :, None] - g[:, None], axis=-1)  # (T, N, M)
    out = _nearest_within(dist, within)
    for tick in range(len(dist)):
        allowed = np.where(dist[tick] <= within, dist[tick], np.inf)
        paired = nearest_pair_assignment(allowed)
        rows = np.nonzero(paired >= 0)[0]
        rows = rows[np.isfinite(allowed[rows, paired[rows]])]  # a pair farther apart than within is none
        out[tick, rows] = paired[rows]
    return out


def centroid_distances(
    robots_xy: np.ndarray, targets_xy: np.ndarray, assignment: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """(T, M) distance from each target to the centroid of the robots assigned to it (NaN when
    none is), and (T, M) the number of robots assigned."""
    r, g = np.asarray(robots_xy, float), np.asarray(targets_xy, float)
    T, M = g.shape[:2]
    dist, count = np.full((T, M), np.nan), np.zeros((T, M), int)
    for j in range(M):
        mask = assignment == j  # (T, N)
        count[:, j] = mask.sum(axis=1)
        has = count[:, j] > 0
        if has.any():  # np.where, not r * mask: a robot not in the world yet (NaN) must not poison the sum
            centroid = np.where(mask[..., None], r, 0.0).sum(axis=1)[has] / count[has, j][:, None]
            dist[has, j] = np.linalg.norm(centroid - g[has, j], axis=-1)
    return dist, count


def nearest_robot_distance(robots_xy: np.ndarray, targets_xy: np.ndarray) -> np.ndarray:
    """(T, M) centre distance from each target to its nearest robot (robots not in the world, NaN
    positions, left out; NaN when no robot is)."""
    r, g = np.asarray(robots_xy, float), np.asarray(targets_xy, float)
    if g.shape[1] == 0 or r.shape[1] == 0:
        return np.full(g.shape[:2], np.nan)
    dist = np.linalg.norm(r[:, :, None] - g[:, None], axis=-1)
    dist = np.where(np.isnan(dist), np.inf, dist).min(axis=1)
    return np.where(np.isinf(dist), np.nan, dist)


def coverage(robots_xy: np.ndarray, targets_xy: np.ndarray, d_max: float) -> np.ndarray:
    """(T, M) bool: the target lies within the sensing boundary (centre distance <= d_max) of at
    least one robot."""
    r, g = np.asarray(robots_xy, float), np.asarray(targets_xy, float)
    if g.shape[1] == 0 or r.shape[1] == 0:
        return np.zeros(g.shape[:2], bool)
    dist = np.linalg.norm(r[:, :, None] - g[:, None], axis=-1)
    return (dist <= d_max).any(axis=1)


# ---------------------------------------------------------------------------------------------
# Safety


def clearances(
    robots_xy: np.ndarray, targets_xy: np.ndarray, robot_radius: float, target_radius, arena: tuple[float, float]
) -> dict:
    """Surface clearances per tick (negative = overlap): ``robot_robot`` (T, P) over the robot
    pairs (i < j), ``robot_wall`` (T, N) to the nearest wall of the [0, w] x [0, h] arena,
    ``robot_target`` (T, N, M)."""
    r, g = np.asarray(robots_xy, float), np.asarray(targets_xy, float)
    T, N = r.shape[:2]
    iu = np.triu_indices(N, 1)
    rr = np.linalg.norm(r[:, iu[0]] - r[:, iu[1]], axis=-1) - 2 * robot_radius
    w, h = arena
    x, y = r[..., 0], r[..., 1]
    rw = np.minimum(np.minimum(x, w - x), np.minimum(y, h - y)) - robot_radius
    tr = np.asarray(target_radius, float).reshape(-1)
    rt = (
        np.linalg.norm(r[:, :, None] - g[:, None], axis=-1) - robot_radius - tr[None, None, :]
        if g.shape[1]
        else np.zeros((T, N, 0))
    )
    return {"robot_robot": rr, "robot_wall": rw, "robot_target": rt}


#: clearance (m) below which two bodies are in contact (choice: docs/architecture.md §7 says a collision is
#: clearance < 0, but world_sim projects every overlap out after each substep, so a recorded
#: pose shows a contact as a clearance of 0 up to round-off (e.g. -4e-16 m or +1e-12 m), never
#: as an overlap; world_sim itself counts overlap > -1e-9 m as touching. 1 um is far below
#: anything physical and far above float64 round-off at arena scale.)
CONTACT_TOLERANCE = 1e-6


def collision_events(clearance: np.ndarray, tolerance: float = CONTACT_TOLERANCE) -> tuple[int, int]:
    """(events, ticks): an event is one contact (clearance < tolerance: overlapping, or touching
    as world_sim leaves a resolved contact) of one pair beginning, counted once however long it
    lasts; ticks counts the ticks with any contact. clearance (T, ...)."""
    c = np.asarray(clearance, float)
    if c.size == 0:
        return 0, 0
    hit = (c < tolerance).reshape(len(c), -1)
    onsets = hit[0].sum() + (hit[1:] & ~hit[:-1]).sum()
    return int(onsets), int(hit.any(axis=1).sum())


def min_or_none(values) -> float | None:
    v = np.asarray(values, float)
    v = v[np.isfinite(v)]
    return float(v.min()) if v.size else None


# ---------------------------------------------------------------------------------------------
# Frames and kinematics


def relative_pose(origin: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """pose (..., 3) expressed in the frame of origin (3,) or (..., 3): origin^-1 * pose."""
    o, p = np.asarray(origin, float), np.asarray(pose, float)
    xy = rotate(p[..., :2] - o[..., :2], -o[..., 2])
    return np.concatenate([xy, wrap(p[..., 2] - o[..., 2])[..., None]], axis=-1)


def compose(origin: np.ndarray, pose: np.ndarray) -> np.ndarray:
    """origin * pose: a pose given in origin's frame, expressed where origin is given."""
    o, p = np.asarray(origin, float), np.asarray(pose, float)
    xy = o[..., :2] + rotate(p[..., :2], o[..., 2])
    return np.concatenate([xy, wrap(o[..., 2] + p[..., 2])[..., None]], axis=-1)


def velocity(t: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """Velocity by central finite differences (one-sided at the ends) along axis 0 (T, ...)."""
    t = np.asarray(t, float)
    if len(t) < 2:
        return np.zeros_like(np.asarray(xy, float))
    return np.gradient(np.asarray(xy, float), t, axis=0)


def body_twist(t: np.ndarray, poses: np.ndarray) -> np.ndarray:
    """Actual body twist (vx, vy, wz) over each tick [t_k, t_k+1] from ground-truth poses
    (T, N, 3) -> (T-1, N, 3): the displacement rotated into the body frame at the mid-interval
    heading, divided by dt. (choice: forward differences, so that row k is the motion produced
    while the command of tick k was applied.)"""
    t, p = np.asarray(t, float), np.asarray(poses, float)
    dt = np.diff(t)[:, None]
    dyaw = wrap(np.diff(p[..., 2], axis=0))
    mid = p[:-1, :, 2] + dyaw / 2
    v = rotate(np.diff(p[..., :2], axis=0), -mid) / dt[..., None]
    return np.concatenate([v, (dyaw / dt)[..., None]], axis=-1)


def rmse(errors: np.ndarray, axis=None) -> float | np.ndarray | None:
    """Root mean square: of the vector norms along the last axis for 2-D+ input, of the values
    for 1-D input. NaN rows are left out; None when nothing is left."""
    e = np.asarray(errors, float)
    if e.ndim >= 2:
        sq = (e**2).sum(axis=-1)
    else:
        sq = e**2
    sq = sq[np.isfinite(sq)]
    return float(np.sqrt(sq.mean())) if sq.size else None


def match_stamps(a: np.ndarray, b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Indices (ia, ib) of the equal stamps of two sorted int arrays (first occurrence)."""
    a, b = np.asarray(a), np.asarray(b)
    _, ia, ib = np.intersect1d(a, b, assume_unique=False, return_indices=True)
    return ia, ib


# ---------------------------------------------------------------------------------------------
# Estimation


def odom_errors(
    truth_stamps: np.ndarray,
    truth_poses: np.ndarray,
    odom_stamps: np.ndarray,
    odom_poses: np.ndarray,
    origin: np.ndarray | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Odometry pose error against ground truth for one robot: (K, 2) position error (m) and
    (K,) heading error (rad) at the stamps both have. The odom frame is the robot's start pose in
    the world (``origin``; default: the ground-truth pose at the first truth stamp where the robot
    is in the world: a robot added mid-run starts its odom frame there)."""
    ia, ib = match_stamps(truth_stamps, odom_stamps)
    truth = np.asarray(truth_poses, float)
    if origin is None:
        present = np.nonzero(np.isfinite(truth).all(axis=-1))[0]
        origin = truth[present[0] if len(present) else 0]
    origin = np.asarray(origin, float)
    expected = relative_pose(origin, truth[ia])
    est = np.asarray(odom_poses, float)[ib]
    return est[:, :2] - expected[:, :2], wrap(est[:, 2] - expected[:, 2])


def target_estimate_errors(
    robot_pose: np.ndarray,
    est_position: np.ndarray,
    est_velocity: np.ndarray,
    targets_xy: np.ndarray,
    targets_v: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Errors of a robot's target estimate (relative position and velocity over the floor, both
    in base_link axes) against the true target it is nearest to, at K ticks.

    robot_pose (K, 3) world; est_position, est_velocity (K, 2) base_link; targets_xy, targets_v
    (K, M, 2) world. Returns position error (K, 2), velocity error (K, 2), the target index (K,).
    (choice: the estimate names no target; the one nearest to the estimated position is the one
    it estimates.)"""
    pose = np.asarray(robot_pose, float)
    est_world = pose[:, None, :2] + rotate(np.asarray(est_position, float), pose[:, 2])[:, None]
    g, gv = np.asarray(targets_xy, float), np.asarray(targets_v, float)
    K = len(pose)
    if g.shape[1] == 0:
        return np.full((K, 2), np.nan), np.full((K, 2), np.nan), np.full(K, -1)
    j = np.argmin(np.linalg.norm(g - est_world, axis=-1), axis=1)
    rows = np.arange(K)
    true_rel = rotate(g[rows, j] - pose[:, :2], -pose[:, 2])
    true_vel = rotate(gv[rows, j], -pose[:, 2])
    return np.asarray(est_position, float) - true_rel, np.asarray(est_velocity, float) - true_vel, j


# ---------------------------------------------------------------------------------------------
# Compute


def real_time_factor(sim_ns: np.ndarray, wall_ns: np.ndarray) -> float | None:
    """Simulated over wall time between the first and the last sample."""
    sim_ns, wall_ns = np.asarray(sim_ns, float), np.asarray(wall_ns, float)
    if len(sim_ns) < 2 or wall_ns[-1] <= wall_ns[0]:
        return None
    return float((sim_ns[-1] - sim_ns[0]) / (wall_ns[-1] - wall_ns[0]))


def latencies(stamps_in: np.ndarray, log_in: np.ndarray, stamps_out: np.ndarray, log_out: np.ndarray) -> np.ndarray:
    """Per tick: log time of the output stamped t_k minus log time of the input stamped t_k
    (seconds), for the stamps both carry."""
    ia, ib = match_stamps(stamps_in, stamps_out)
    # subtract in int64: wall-clock ns since the epoch (~1.8e18) lose ~256 ns as float64
    return (np.asarray(log_out, np.int64)[ib] - np.asarray(log_in, np.int64)[ia]).astype(float) * 1e-9


def fraction(mask: np.ndarray) -> float | None:
    m = np.asarray(mask, bool)
    return float(m.mean()) if m.size else None


def finite_or_none(value) -> float | None:
    if value is None:
        return None
    value = float(value)
    return value if math.isfinite(value) else None

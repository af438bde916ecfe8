"""Sensor models of the world: the servo IR sweep and the wheel encoders.

docs/algorithms.md A.1 (paper §3, "measurement step"): one servo sweep of K cells gives a distance
array D[k] at angles Theta[k]; a cell without return holds 0, valid cells have
d_min <= D[k] <= d_max.

Conventions (docs/architecture.md §3, shared with ir_scanner and the LaserScan conversion):
- World frame: the arena is [0, width] x [0, height] with walls on its four sides.
- Robot frame REP-103 (x forward, y left). Cell k looks along ``-pi + k * 2 pi / K`` in the
  robot frame, i.e. LaserScan ``angle_min = -pi``, ``angle_increment = 2 pi / K``.
- A range is measured from the robot CENTRE to the first surface on the ray: another robot's
  disc, a target's disc or a wall. The robot's own disc is ignored (the sensor sits inside it).
- The sweep is planar; obstacles are discs in that plane. For a target sphere the caller chooses
  the disc radius (its full radius, or its cross-section at the IR height, see
  :func:`sphere_section_radius`).

Nothing here knows about ROS.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from swarm_tracking.core.scene import Scene


def ray_angles(cells: int) -> np.ndarray:
    """Cell angles (K,) in the robot frame: ``-pi + k * 2 pi / K`` (LaserScan angle_min = -pi)."""
    return -np.pi + np.arange(cells) * (2.0 * np.pi / cells)


def laserscan_fields(cells: int, d_min: float, d_max: float) -> dict[str, float]:
    """The sensor_msgs/LaserScan geometry fields of a sweep (angle_max is the last cell's angle)."""
    increment = 2.0 * np.pi / cells
    return {
        "angle_min": -np.pi,
        "angle_max": -np.pi + (cells - 1) * increment,
        "angle_increment": increment,
        "range_min": float(d_min),
        "range_max": float(d_max),
    }


def sphere_section_radius(sphere_radius, centre_height, plane_height) -> np.ndarray:
    """Radius of a sphere's cross-section with the horizontal plane z = plane_height (0 if it misses).

    A target resting on the floor has centre_height = sphere_radius; an IR beam at 0.05 m sees a
    0.15 m ball as a disc of radius ~0.11 m.
    """
    r = np.asarray(sphere_radius, dtype=float)
    dz = np.asarray(plane_height, dtype=float) - np.asarray(centre_height, dtype=float)
    return np.sqrt(np.clip(r * r - dz * dz, 0.0, None))


def _own_disc_index(n_robots: int, n_discs: int, self_index) -> np.ndarray:
    """Disc index of each robot's own body (-1 = none). Default: disc i is robot i."""
    if self_index is None:
        if n_discs < n_robots:
            raise ValueError(f"self_index=None needs the first {n_robots} discs to be the robots, got {n_discs} discs")
        return np.arange(n_robots)
    own = np.asarray(self_index, dtype=int).reshape(n_robots)
    if np.any(own >= n_discs):
        raise ValueError("self_index points past the disc list")
    return own


def true_ranges(
    robot_xy: np.ndarray,
    robot_theta: np.ndarray,
    disc_xy: np.ndarray,
    disc_radius: np.ndarray,
    arena_size: tuple[float, float],
    cells: int,
    self_index=None,
    max_range: float = np.inf,
) -> np.ndarray:
    """Noise-free distance (N, K) float64 from each robot centre to the first surface on each ray.

    Discs whose nearest point is farther than ``max_range`` are left out (their hit could only be
    farther than max_range, which the sensor reports as "no return" anyway), and each disc is
    tested only against the cells it can cover, so the work follows what is actually in reach.
    A ray that hits nothing within max_range but reaches a wall returns the wall distance; inf
    only if the robot is outside the arena.
    """
    p = np.asarray(robot_xy, dtype=float).reshape(-1, 2)
    theta = np.asarray(robot_theta, dtype=float).reshape(-1)
    centres = np.asarray(disc_xy, dtype=float).reshape(-1, 2)
    radii = np.broadcast_to(np.asarray(disc_radius, dtype=float), (len(centres),))
    n, k = len(p), int(cells)
    width, height = float(arena_size[0]), float(arena_size[1])

    phi = theta[:, None] + ray_angles(k)[None, :]  # world ray directions (N, K)
    dx, dy = np.cos(phi), np.sin(phi)

    # Walls: the arena is convex and the robot inside it, so the nearest positive crossing of the
    # four lines x=0, x=w, y=0, y=h along the ray is the wall hit.
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        tx = np.where(dx > 0, (width - p[:, 0:1]) / dx, np.where(dx < 0, -p[:, 0:1] / dx, np.inf))
        ty = np.where(dy > 0, (height - p[:, 1:2]) / dy, np.where(dy < 0, -p[:, 1:2] / dy, np.inf))
    ranges = np.minimum(tx, ty)
    ranges = np.where(ranges >= 0.0, ranges, np.inf)

    if len(centres) == 0 or n == 0:
        return ranges

    # Robot -> disc pairs in reach, without each robot's own disc.
    rel = centres[None, :, :] - p[:, None, :]  # (N, D, 2)
    dist2 = np.einsum("ndx,ndx->nd", rel, rel)
    reach = np.sqrt(dist2) - radii[None, :] <= max_range
    own = _own_disc_index(n, len(centres), self_index)
    has_own = own >= 0
    reach[np.nonzero(has_own)[0], own[has_own]] = False
    robot_of, disc_of = np.nonzero(reach)
    if len(robot_of) == 0:
        return ranges

    # A disc only covers the cells within its angular half-width asin(r / dist) of its bearing, so
    # test just those (plus one cell either side for rounding): the work is the sum of the discs'
    # angular sizes instead of N*K*D (measured 28 ms -> 3.5 ms for N=100, K=180, D=110).
    rel_p = rel[robot_of, disc_of]  # (P, 2)
    dist_p = np.sqrt(dist2[robot_of, disc_of])
    r_p = radii[disc_of]
    c_p = dist_p**2 - r_p**2  # |c|^2 - r^2, < 0 if the robot centre is inside the disc
    increment = 2.0 * np.pi / k
    bearing = np.arctan2(rel_p[:, 1], rel_p[:, 0]) - theta[robot_of]
    half = np.where(dist_p > r_p, np.arcsin(np.clip(r_p / np.maximum(dist_p, 1e-12), 0.0, 1.0)), np.pi)
    first = np.floor((bearing - half + np.pi) / increment).astype(np.int64) - 1
    count = np.minimum(np.floor((bearing + half + np.pi) / increment).astype(np.int64) + 2 - first, k)
    pair = np.repeat(np.arange(len(robot_of)), count)
    offset = np.arange(len(pair)) - np.repeat(np.cumsum(count) - count, count)
    cell = (first[pair] + offset) % k
    robot = robot_of[pair]

    # Ray p + t*d against circle |x - c| = r:  t^2 - 2 b t + (|c|^2 - r^2) = 0 with b = d.c.
    phi = theta[robot] + ray_angles(k)[cell]
    b = np.cos(phi) * rel_p[pair, 0] + np.sin(phi) * rel_p[pair, 1]
    disc = b * b - c_p[pair]
    root = np.sqrt(np.maximum(disc, 0.0))
    # Outside the disc the entry point b - root is the hit (only if ahead, b > 0); a centre inside
    # another disc (deep collision) sees that disc's far wall, b + root.
    t = np.where(c_p[pair] < 0.0, b + root, b - root)
    hit = (disc >= 0.0) & (t > 0.0)
    flat = ranges.reshape(-1)  # a view: the scatter-min writes into ranges
    np.minimum.at(flat, robot[hit] * k + cell[hit], t[hit])
    return ranges


def scene_discs(scene: Scene, plane_height: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Every body of ``scene`` in the IR plane: centres (N + M, 2) and radii (N + M,), robots first.

    Targets are balls resting on the floor: the plane at ``plane_height`` cuts them below their
    full radius (:func:`sphere_section_radius`); None takes their full radius.
    """
    target_r = scene.target_radius
    if plane_height is not None:
        target_r = sphere_section_radius(scene.target_radius, scene.target_radius, plane_height)
    discs_xy = np.vstack([scene.robot_xy, scene.target_xy.reshape(-1, 2)])
    discs_r = np.concatenate([np.full(scene.robot_count, scene.robot_radius), target_r])
    return discs_xy, discs_r


def noisy_ranges(
    exact: np.ndarray,
    d_min: float,
    d_max: float,
    range_noise_std: float | np.ndarray,
    dropout_prob: float | np.ndarray,
    rng: np.random.Generator,
) -> np.ndarray:
    """The IR noise model on true ranges (N, K): ranges (N, K) float32, 0 = no return (docs/algorithms.md A.1).

    True range r outside [d_min, d_max] -> 0; else r + N(0, range_noise_std), then each cell
    is dropped to 0 with probability dropout_prob, and a noisy value outside [d_min, d_max] reads
    0. Both may be scalars or arrays broadcasting to (N, K), e.g. (N, 1) per robot. The rng
    always draws one normal and one uniform per cell (N*K each, in that order), so the noise stream
    does not depend on what the robots see.
    """
    shape = exact.shape
    # scalars, or arrays broadcasting to (N, K) (per robot, a fault's noise factor or dropout):
    # the draws are the same either way
    std = float(range_noise_std) if np.ndim(range_noise_std) == 0 else np.asarray(range_noise_std, float)
    prob = float(dropout_prob) if np.ndim(dropout_prob) == 0 else np.asarray(dropout_prob, float)
    noise = rng.normal(0.0, 1.0, shape) * std
    dropped = rng.random(shape) < prob
    noisy = exact + noise
    valid = (exact >= d_min) & (exact <= d_max) & ~dropped & (noisy >= d_min) & (noisy <= d_max)
    return np.where(valid, noisy, 0.0).astype(np.float32)


def ir_sweep(
    scene: Scene,
    cells: int,
    d_min: float,
    d_max: float,
    range_noise_std: float | np.ndarray,
    dropout_prob: float | np.ndarray,
    rng: np.random.Generator,
    plane_height: float | None = None,
    viewers: Sequence[int] | None = None,
) -> np.ndarray:
    """One noisy IR sweep per robot of ``scene`` (docs/algorithms.md A.1): ranges (N, K) float32, 0 = no return.

    Every robot disc and every target (cut by the IR plane at ``plane_height``, :func:`scene_discs`)
    is an obstacle; a robot's own disc is left out of its sweep. ``viewers`` picks the robots that
    sweep (default all, in order; the result has one row each). Noise: :func:`noisy_ranges`.
    """
    discs_xy, discs_r = scene_discs(scene, plane_height)
    if viewers is None:
        robot_xy, robot_theta, own = scene.robot_xy, scene.robot_theta, None
    else:
        own = np.asarray(viewers, dtype=int).reshape(-1)
        robot_xy, robot_theta = scene.robot_xy[own], scene.robot_theta[own]
    exact = true_ranges(robot_xy, robot_theta, discs_xy, discs_r, scene.arena_size, cells, own, max_range=d_max)
    return noisy_ranges(exact, d_min, d_max, range_noise_std, dropout_prob, rng)


def noisy_wheel_speeds(true_speeds: np.ndarray, noise_std: float | np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Encoder wheel speeds (N, 3) rad/s: true speeds plus independent N(0, noise_std) per wheel
    (``noise_std`` a scalar or an array broadcasting to (N, 3), e.g. (N, 1) per robot)."""
    true_speeds = np.asarray(true_speeds, dtype=float)
    std = float(noise_std) if np.ndim(noise_std) == 0 else np.asarray(noise_std, float)
    return true_speeds + rng.normal(0.0, 1.0, true_speeds.shape) * std

"""A.4 recognition, the model fits of a segment (docs/algorithms.md A.4): chord by the law of cosines,
total-least-squares line (border), circle of known radius rho (robot), free-radius circle (size check),
the A.4 centre point and the visibility contradictions of a disc hypothesis."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from swarm_tracking.core.geometry import wrap_angle_unit_circle
from swarm_tracking.core.observation.measurement import IrMeasurement

try:  # numpy's own LAPACK kernels (gelsd, syevd, gesdd), without np.linalg's wrappers
    from numpy.linalg import _umath_linalg as _lapack_module

    _LSTSQ_KERNEL: Any = _lapack_module.lstsq
    _EIGH_KERNEL: Any = _lapack_module.eigh_lo
    _SVD_KERNEL: Any = _lapack_module.svd_s
    _SOLVE1_KERNEL: Any = _lapack_module.solve1
except (ImportError, AttributeError):  # a numpy without them: the public functions
    _LSTSQ_KERNEL = _EIGH_KERNEL = _SVD_KERNEL = _SOLVE1_KERNEL = None
_EPS = float(np.finfo(float).eps)


def _raise_singular(err, flag):
    raise np.linalg.LinAlgError("Singular matrix")


def solve_vector(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``np.linalg.solve(a, b)`` for float64 a (n, n) and b (n,), bit for bit (LinAlgError on a singular a).

    Speed (issue 9): the estimator solves two or three such systems a tick (NIS gate, the NEKF's
    evidence gate); np.linalg.solve's array checks, type promotion and wrapping cost more than the
    solve. The kernel it calls (gesv), in the same error state (a singular matrix raises)."""
    if _SOLVE1_KERNEL is None or a.dtype != np.float64 or b.dtype != np.float64 or a.ndim != 2 or b.ndim != 1:
        return np.linalg.solve(a, b)
    with np.errstate(call=_raise_singular, invalid="call", over="ignore", divide="ignore", under="ignore"):
        return _SOLVE1_KERNEL(a, b, signature="dd->d")


def lstsq_solution(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """``np.linalg.lstsq(a, b, rcond=None)[0]`` for float64 a (m, n), b (m,), bit for bit.

    Speed (issue 9): the Gauss-Newton fits below solve ~45 small systems per robot per tick, and
    the public wrapper (type checks, an errstate context, copies) costs ~2/3 of each call
    (107 against 37 us, loaded machine). The kernel is the one the wrapper calls, with its
    arguments (rcond = eps max(m, n)), so results are identical; test_observation_fits checks it.
    A LAPACK failure gives NaN (and a RuntimeWarning) here instead of LinAlgError: the fits then
    reject the fit (rms or radius not finite).
    """
    if _LSTSQ_KERNEL is None or a.shape[0] == 0:
        return np.linalg.lstsq(a, b, rcond=None)[0]
    x = _LSTSQ_KERNEL(a, b[:, None], _EPS * max(a.shape), signature="ddd->ddid")[0]
    return x[:, 0]


def symmetric_eigh(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``np.linalg.eigh(a)`` of a float64 symmetric (n, n): (eigenvalues (n,), eigenvectors (n, n)), bit for bit.

    Speed (issue 9): the kernel np.linalg.eigh calls (lower triangle), without its wrapper; a
    LAPACK failure gives NaN instead of LinAlgError (the line fit is then rejected: rms NaN).
    """
    if _EIGH_KERNEL is None:
        return np.linalg.eigh(a)
    with np.errstate(invalid="ignore"):
        return _EIGH_KERNEL(a, signature="d->dd")


def pinv_entry(a: np.ndarray, row: int, col: int) -> float:
    """``np.linalg.pinv(a)[row, col]`` of a float64 (n, n), bit for bit (pinv's own steps on the SVD kernel).

    Speed (issue 9): one call per free-radius fit; the wrapper chain (pinv, svd, errstate) cost
    more than the SVD. Same rcond (1e-15), cutoff, reciprocal and matmul as np.linalg.pinv.
    """
    if _SVD_KERNEL is None:
        return float(np.linalg.pinv(a)[row, col])
    with np.errstate(invalid="ignore"):
        u, s, vt = _SVD_KERNEL(a, signature="d->ddd")
    cutoff = 1e-15 * float(s.max())  # NaN if the SVD failed: then no value is large, as in pinv
    s = np.array([1.0 / value if value > cutoff else 0.0 for value in s.tolist()])  # IEEE 1 / s, on floats
    return float(np.matmul(vt.T, s[:, None] * u.T)[row, col])


def row_norms(vectors: np.ndarray) -> np.ndarray:
    """``np.linalg.norm(vectors, axis=1)`` of float64 rows, bit for bit, without its dispatch."""
    return np.sqrt(np.add.reduce(vectors * vectors, axis=1))


def vector_norm(vector: np.ndarray) -> float:
    """``np.linalg.norm(vector)`` of a float64 1-D vector, bit for bit (sqrt of its dot product)."""
    return math.sqrt(float(vector.dot(vector)))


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
    mean = np.add.reduce(points, axis=0) / len(points)  # points.mean(axis=0), without its wrapper
    centred = points - mean
    eigenvalues, eigenvectors = symmetric_eigh(centred.T @ centred / len(points))
    return LineFit(mean, eigenvectors[:, 1], math.sqrt(max(float(eigenvalues[0]), 0.0)))


def _linearise_distance(
    centre_column: np.ndarray, columns: np.ndarray, g: np.ndarray, d: np.ndarray, sq: np.ndarray
) -> None:
    """The circle fits' Gauss-Newton linearisation of d_j = |p_j - c| at c, into buffers.

    ``centre_column`` (2, 1) c, ``columns`` (2, n) the points' x and y rows; d (n,) := |p_j - c|
    (the squared norm x^2 + y^2 summed as row_norms sums it, floored at 1e-12) and g (2, n) :=
    -(p_j - c) / d_j, the negated unit offsets (c - p is -(p - c) exactly: IEEE rounding is
    sign-symmetric). ``sq`` (2, n) is overwritten. Speed (issue 9): six numpy calls on both
    coordinates at once (nine on one coordinate at a time before), the same operation on every element.
    """
    np.subtract(centre_column, columns, out=g)
    np.multiply(g, g, out=sq)
    np.add(sq[0], sq[1], out=d)
    np.sqrt(d, out=d)
    np.maximum(d, 1e-12, out=d)
    np.divide(g, d, out=g)


def fit_circle_known_radius(points, radius: float, initial_centre, iterations: int = 20) -> CircleFit:
    """Least-squares centre of a circle of known radius through points (n, 2) (choice for A.4).

    Minimises sum_j (|p_j - c| - radius)^2 by Gauss-Newton from ``initial_centre`` (the A.4
    point (c_dis + rho) u(c_ang), which lies behind the surface; GN stays on that side). With the
    radius known, two parameters remain, so even a short, partly occluded arc fixes the centre.
    The fit is rejected (rms = inf) if the centre ends up nearer to the sensor than the surface
    it explains (a circle seen from inside is not a robot).

    Speed (issue 9): the same float operations as the plain form (offset, norm, -offset / norm,
    lstsq, centre += step), on the points' coordinate rows (2, n) with fewer numpy calls: the negated
    offset c - p is -(p - c) exactly (IEEE rounding is sign-symmetric), so -offset / norm is one
    division, and its squares are the same; a row's squared norm is x^2 + y^2, the sum row_norms
    takes; the lstsq kernel is called on the buffers directly (a column-major Jacobian holds the
    same matrix, and the kernel copies it to LAPACK's layout either way).
    """
    points = np.asarray(points, dtype=float).reshape(-1, 2)
    centre = np.asarray(initial_centre, dtype=float).reshape(2).copy()
    n = len(points)
    if _LSTSQ_KERNEL is None or n == 0:
        return _fit_circle_known_radius_plain(points, radius, centre, iterations)
    columns = np.ascontiguousarray(points.T)
    buffers = np.empty((5, n))
    g, sq, norms = buffers[:2], buffers[2:4], buffers[4]
    distance = buffers[4:5].T  # (n, 1), the lstsq rhs
    jacobian = g.T  # (n, 2), columns gx, gy
    centre_column = centre[:, None]
    rcond = _EPS * max(n, 2)
    kernel = _LSTSQ_KERNEL
    for _ in range(iterations):
        _linearise_distance(centre_column, columns, g, norms, sq)
        np.subtract(radius, norms, out=norms)  # -(d - r)
        step = kernel(jacobian, distance, rcond, signature="ddd->ddid")[0][:, 0]
        centre += step
        if math.sqrt(float(step.dot(step))) < 1e-7:
            break
    # residual |p - c| - r, and |p|: squares of the coordinate rows summed x^2 + y^2 as row_norms does
    np.subtract(columns, centre_column, out=g)
    np.multiply(g, g, out=sq)
    np.add(sq[0], sq[1], out=norms)
    residual = np.sqrt(norms, out=norms)
    residual -= radius
    rms = math.sqrt(float(np.add.reduce(residual * residual) / n))  # np.mean(residual**2)
    np.multiply(columns, columns, out=sq)
    np.add(sq[0], sq[1], out=norms)
    if vector_norm(centre) <= math.sqrt(float(norms.min())) or not math.isfinite(rms):
        rms = np.inf
    return CircleFit(centre, rms)


def _fit_circle_known_radius_plain(points: np.ndarray, radius: float, centre: np.ndarray, iterations: int) -> CircleFit:
    """fit_circle_known_radius through the public lstsq (no kernel, or no points)."""
    for _ in range(iterations):
        offset = points - centre
        distance = np.maximum(row_norms(offset), 1e-12)
        step = lstsq_solution(-offset / distance[:, None], radius - distance)
        centre += step
        if vector_norm(step) < 1e-7:
            break
    residual = row_norms(points - centre) - radius
    rms = math.sqrt(float(np.add.reduce(residual * residual) / len(residual))) if len(residual) else math.nan
    if not len(points) or vector_norm(centre) <= row_norms(points).min() or not math.isfinite(rms):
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
    along = measurement.rays @ centre
    radicand = along * along  # along**2
    radicand -= centre @ centre
    radicand += radius**2
    crosses = radicand > 0.0
    crosses &= along > 0.0
    r_hit = along - np.sqrt(np.where(crosses, radicand, 0.0))
    judged = crosses & (r_hit <= d_max)
    judged &= r_hit > 0.0
    r_hit += tolerance
    seen_through = np.count_nonzero(judged & measurement.valid & (measurement.distances > r_hit))
    unseen = judged & measurement.no_return
    unseen_all = np.count_nonzero(unseen)
    unseen_at_ends = 0
    if segment_cells is not None and len(segment_cells):
        k = measurement.cells
        ends = {int(segment_cells[0] - 1) % k, int(segment_cells[-1] + 1) % k}
        unseen_at_ends = sum(1 for cell in ends if unseen[cell])
    return int(seen_through), int(unseen_all - unseen_at_ends), unseen_at_ends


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

    Speed (issue 9): the same float operations as the plain form, into preallocated buffers
    (coordinate columns and the negated offset, as in :func:`fit_circle_known_radius`), the lstsq
    kernel called on them,
    finiteness checked on Python floats, and the one entry of pinv(J^T J) it needs
    (:func:`pinv_entry`).
    """
    points = np.asarray(points, dtype=float).reshape(-1, 2)
    n = len(points)
    x = np.empty(3)
    x[:2] = np.asarray(initial_centre, dtype=float).reshape(2)
    x[2] = float(initial_radius)
    columns = np.ascontiguousarray(points.T)
    buffers = np.empty((5, n))
    buffers[2] = -1.0
    g, distance, residual = buffers[:2], buffers[3], buffers[4:5].T  # residual: (n, 1), the rhs
    residual_flat = buffers[4]
    sq = np.empty((2, n))
    jacobian = buffers[:3].T  # (n, 3), columns gx, gy, -1
    kernel = _LSTSQ_KERNEL
    rcond = _EPS * max(n, 3)
    centre_column = x[:2, None]

    def linearise(sign: float) -> None:  # the Jacobian at x, and sign * (r - distance) into residual
        _linearise_distance(centre_column, columns, g, distance, sq)  # the last column stays -1
        if sign > 0.0:
            np.subtract(x[2], distance, out=residual_flat)  # -(distance - r), exactly
        else:
            np.subtract(distance, x[2], out=residual_flat)

    for _ in range(iterations):
        linearise(1.0)
        if kernel is None or n == 0:
            step = lstsq_solution(jacobian, residual_flat)
        else:
            step = kernel(jacobian, residual, rcond, signature="ddd->ddid")[0][:, 0]
        x += step
        cx, cy, r = x.tolist()
        if not (math.isfinite(cx) and math.isfinite(cy) and math.isfinite(r)) or abs(r) > 100.0:
            return x[:2], np.inf, np.inf
        if math.sqrt(float(step.dot(step))) < 1e-8:
            break
    linearise(-1.0)
    variance = max(float(residual_flat @ residual_flat) / max(n - 3, 1), noise_floor**2)
    rows = np.ascontiguousarray(jacobian)  # row-major, as the plain form's J: the same J^T J product
    radius_variance = variance * pinv_entry(rows.T @ rows, 2, 2)
    return x[:2], abs(float(x[2])), math.sqrt(max(radius_variance, 0.0))


def chord_length(distances, angles) -> float:
    """dist(r_min, r_max) by the law of cosines between a segment's end cells (A.4)."""
    return chord_between(float(distances[0]), float(distances[-1]), float(angles[0]), float(angles[-1]))


def chord_between(d_a: float, d_b: float, angle_a: float, angle_b: float) -> float:
    """:func:`chord_length` of a segment whose end cells are (d_a, angle_a) and (d_b, angle_b), on floats.

    Speed (issue 9): the same operations as the array form (numpy's cos, IEEE arithmetic and sqrt
    on Python floats give the same bits), for the ~35 chords a sweep's split search takes.
    """
    cosine = float(np.cos(angle_b - angle_a))
    return math.sqrt(max(d_a**2 + d_b**2 - 2.0 * d_a * d_b * cosine, 0.0))


def central_cell(angles) -> int:
    """A.4 c_ang: position of the cell whose angle is nearest the segment's (circular) mean angle."""
    angles = np.asarray(angles, dtype=float)
    mean = np.arctan2(np.sin(angles).sum(), np.cos(angles).sum())
    return int(np.argmin(np.abs(wrap_angle_unit_circle(angles - mean))))


def run_middle(cells: np.ndarray, measurement: IrMeasurement) -> int | None:
    """:func:`central_cell` of the cells' angles, when it is known without computing it, else None.

    Speed (issue 9), exact: for an odd number n of consecutive cells (mod K) of the uniform cell
    angles (:func:`~swarm_tracking.core.observation.measurement.cell_angles`), n <= K / 4, the
    circular mean is the middle cell's angle up to rounding (the angles are symmetric about it,
    and their cosines about it sum to more than 0), and every other cell is at least one cell
    spacing from it: the argmin is the middle cell n // 2, with no tie to break. (An even n has
    two cells equally near the mean and needs the rounding of central_cell.)
    """
    n, k = len(cells), measurement.cells
    if n % 2 == 0 or 4 * n > k or not measurement.uniform_angles or (int(cells[-1]) - int(cells[0])) % k != n - 1:
        return None
    return n // 2


def paper_centre(distances, angles, radius: float, middle: int | None = None) -> np.ndarray:
    """A.4 robot centre: (c_dis + rho) (cos c_ang, sin c_ang), c_ang the central cell's angle
    (``middle``: that cell's position when known, :func:`run_middle`)."""
    c = central_cell(angles) if middle is None else middle
    angle = angles[c]
    reach = float(distances[c]) + radius
    return np.array([reach * np.cos(angle), reach * np.sin(angle)])  # the same products, one array

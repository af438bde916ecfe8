"""The speed forms of the observation core (issue 9) against their plain reference forms, bit for bit.

The plain forms below are the fits and helpers as they were written before the speed work (numpy's
public wrappers, np.roll, np.mean, np.linalg.pinv); the lockstep digest depends on every bit of
them, so each speed form must give np.array_equal / identical floats on any input, not just close.
Also camera_render's in-place pixel noise (world_sim's images) against the allocating form.
"""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from swarm_tracking.core.camera_render import add_pixel_noise
from swarm_tracking.core.observation import fits, recognition
from swarm_tracking.core.observation.measurement import IrMeasurement, cell_angles, next_cells, previous_cells

# --------------------------------------------------------------------------- the reference forms


def reference_fit_line(points):
    points = np.asarray(points, dtype=float).reshape(-1, 2)
    mean = points.mean(axis=0)
    centred = points - mean
    eigenvalues, eigenvectors = np.linalg.eigh(centred.T @ centred / len(points))
    return mean, eigenvectors[:, 1], float(np.sqrt(max(eigenvalues[0], 0.0)))


def reference_known_radius(points, radius, initial_centre, iterations=20):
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
    return centre, rms


def reference_free_radius(points, initial_centre, initial_radius, noise_floor=0.005, iterations=30):
    points = np.asarray(points, dtype=float).reshape(-1, 2)
    x = np.r_[np.asarray(initial_centre, dtype=float).reshape(2), float(initial_radius)]
    jacobian = np.full((len(points), 3), -1.0)
    for _ in range(iterations):
        offset = points - x[:2]
        distance = np.maximum(np.linalg.norm(offset, axis=1), 1e-12)
        jacobian[:, :2] = -offset / distance[:, None]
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


def reference_disc_contradictions(centre, radius, measurement, tolerance, d_max, segment_cells=None):
    centre = np.asarray(centre, dtype=float).reshape(2)
    along = measurement.rays @ centre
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


def reference_chord_length(distances, angles):
    d_a, d_b = float(distances[0]), float(distances[-1])
    return float(np.sqrt(max(d_a**2 + d_b**2 - 2.0 * d_a * d_b * np.cos(angles[-1] - angles[0]), 0.0)))


# --------------------------------------------------------------------------- inputs

coordinate = st.floats(-3.0, 3.0, allow_nan=False)


@st.composite
def arcs(draw, min_points=3, max_points=16):
    """Points on a noisy arc of a circle (what a segment of a robot looks like), and a start centre."""
    n = draw(st.integers(min_points, max_points))
    centre = np.array([draw(st.floats(0.3, 2.5)), draw(coordinate)])
    radius = draw(st.floats(0.05, 0.4))
    start, span = draw(st.floats(-np.pi, np.pi)), draw(st.floats(0.1, 2.0 * np.pi))
    seed = draw(st.integers(0, 2**32 - 1))
    noise = draw(st.sampled_from([0.0, 0.002, 0.02, 0.2]))
    angles = start + np.linspace(0.0, span, n)
    points = centre + radius * np.column_stack([np.cos(angles), np.sin(angles)])
    points += np.random.default_rng(seed).normal(0.0, noise, points.shape)
    guess = centre + np.random.default_rng(seed + 1).normal(0.0, 0.05, 2)
    return points, radius, guess


def same(a, b) -> bool:
    return np.array_equal(np.asarray(a), np.asarray(b), equal_nan=True)


# --------------------------------------------------------------------------- the tests


@settings(max_examples=100, deadline=None)
@given(arcs(min_points=2))
def test_fit_line_matches_the_reference(arc):
    points, _, _ = arc
    line = fits.fit_line(points)
    mean, direction, rms = reference_fit_line(points)
    assert same(line.point, mean) and same(line.direction, direction) and line.rms == rms


@settings(max_examples=100, deadline=None)
@given(arcs(), st.sampled_from([20, 10, 3]))
def test_known_radius_fit_matches_the_reference(arc, iterations):
    points, radius, guess = arc
    fit = fits.fit_circle_known_radius(points, radius, guess, iterations=iterations)
    centre, rms = reference_known_radius(points, radius, guess, iterations=iterations)
    assert same(fit.centre, centre) and same(fit.rms, rms)


@settings(max_examples=100, deadline=None)
@given(arcs(), st.floats(0.05, 0.5))
def test_free_radius_fit_matches_the_reference(arc, initial_radius):
    points, _, guess = arc
    centre, radius, se = fits.fit_circle_free_radius(points, guess, initial_radius)
    ref_centre, ref_radius, ref_se = reference_free_radius(points, guess, initial_radius)
    assert same(centre, ref_centre) and same(radius, ref_radius) and same(se, ref_se)


def test_free_radius_fit_of_straight_points_runs_away_like_the_reference():
    points = np.column_stack([np.full(8, 1.0), np.linspace(-0.2, 0.2, 8)])
    got, ref = fits.fit_circle_free_radius(points, [1.2, 0.0], 0.18), reference_free_radius(points, [1.2, 0.0], 0.18)
    assert got[1] == ref[1] == np.inf and all(same(a, b) for a, b in zip(got, ref))


@settings(max_examples=200, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(2, 40))
def test_chord_on_floats_matches_the_array_form(seed, cells):
    rng = np.random.default_rng(seed)
    distances = rng.uniform(0.05, 2.5, cells)
    angles = rng.uniform(-np.pi, np.pi, cells)
    distances[rng.random(cells) < 0.2] = distances[0]  # equal ends too: the clamp at 0
    expected = reference_chord_length(distances, angles)
    assert fits.chord_length(distances, angles) == expected
    assert fits.chord_between(*distances[[0, -1]].tolist(), *angles[[0, -1]].tolist()) == expected


@settings(max_examples=100, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(8, 200))
def test_pinv_entry_and_eigh_match_numpy(seed, scale_exponent):
    rng = np.random.default_rng(seed)
    a = rng.normal(size=(int(rng.integers(2, 12)), 3)) * 10.0 ** rng.integers(-8, 8, size=3)
    normal = a.T @ a
    normal[:, 2] *= rng.choice([1.0, 0.0, 1e-20])  # rank-deficient too: pinv's cutoff decides
    normal = 0.5 * (normal + normal.T)
    for row, col in ((2, 2), (0, 1)):
        assert fits.pinv_entry(normal, row, col) == np.linalg.pinv(normal)[row, col]
    values, vectors = fits.symmetric_eigh(normal[:2, :2].copy())
    ref_values, ref_vectors = np.linalg.eigh(normal[:2, :2])
    assert same(values, ref_values) and same(vectors, ref_vectors)


@settings(max_examples=100, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(1, 200))
def test_circular_neighbours_match_np_roll(seed, cells):
    rng = np.random.default_rng(seed)
    for values in (rng.normal(size=cells), rng.random(cells) < 0.5):
        assert same(previous_cells(values), np.roll(values, 1)) and same(next_cells(values), np.roll(values, -1))
    assert len(previous_cells(np.zeros(0))) == len(next_cells(np.zeros(0))) == 0


@settings(max_examples=100, deadline=None)
@given(
    st.integers(0, 2**32 - 1),
    st.sampled_from([36, 90, 180]),
    st.floats(0.05, 0.3),
    st.booleans(),
    st.booleans(),
)
def test_disc_contradictions_match_the_reference(seed, cells, radius, with_segment, with_returned):
    rng = np.random.default_rng(seed)
    valid = rng.random(cells) < 0.7
    distances = np.where(valid, rng.uniform(0.05, 2.5, cells), 0.0)
    returned = (valid | (rng.random(cells) < 0.2)) if with_returned else None
    measurement = IrMeasurement(distances, cell_angles(cells), valid, returned)
    centre = rng.uniform(-2.0, 2.0, 2)
    segment = None
    if with_segment:
        start, length = int(rng.integers(0, cells)), int(rng.integers(1, cells + 1))
        segment = (start + np.arange(length)) % cells
    got = fits.disc_contradictions(centre, radius, measurement, 0.03, 2.5, segment)
    assert got == reference_disc_contradictions(centre, radius, measurement, 0.03, 2.5, segment)


@settings(max_examples=200, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(6, 40), st.sampled_from([90, 180, 360]), st.booleans())
def test_split_chords_decide_as_chord_between(seed, cells, sweep_cells, near_diameter):
    rng = np.random.default_rng(seed)
    run = (int(rng.integers(0, sweep_cells)) + np.arange(cells)) % sweep_cells
    distances, angles = rng.uniform(0.05, 2.5, cells), cell_angles(sweep_cells)[run]
    diameter = 0.42
    if near_diameter:  # prefixes whose chord is the diameter to the last bits: the guard's recomputation decides
        for stop in range(3, cells - 2, 2):
            distances[stop - 1] = distances[0]
            diameter = fits.chord_between(distances[0], distances[stop - 1], angles[0], angles[stop - 1])
    left, right = recognition._chords_within(distances, angles, distances.tolist(), angles.tolist(), 3, cells, diameter)
    js = range(3, cells - 3 + 1)
    chord = fits.chord_between
    assert left == [not chord(distances[0], distances[j - 1], angles[0], angles[j - 1]) > diameter for j in js]
    assert right == [not chord(distances[j], distances[-1], angles[j], angles[-1]) > diameter for j in js]


@settings(max_examples=200, deadline=None)
@given(st.integers(0, 2**32 - 1), st.sampled_from([36, 90, 180, 360]), st.integers(1, 120))
def test_run_middle_is_the_central_cell(seed, sweep_cells, cells):
    rng = np.random.default_rng(seed)
    cells = min(cells, sweep_cells)
    run = (int(rng.integers(0, sweep_cells)) + np.arange(cells)) % sweep_cells
    measurement = IrMeasurement(np.ones(sweep_cells), cell_angles(sweep_cells), np.ones(sweep_cells, bool))
    middle = fits.run_middle(run, measurement)
    if cells % 2 and 4 * cells <= sweep_cells:
        assert middle == fits.central_cell(measurement.angles[run]) == cells // 2
    else:
        assert middle is None
    shifted = IrMeasurement(measurement.distances, measurement.angles + 1e-3, measurement.valid)
    assert fits.run_middle(run, shifted) is None  # not the uniform cell angles: computed


@settings(max_examples=50, deadline=None)
@given(st.integers(0, 2**32 - 1), st.sampled_from([0.0, 0.5, 2.0, 40.0]))
def test_pixel_noise_in_place_matches_the_allocating_form(seed, std):
    image = np.random.default_rng(seed).integers(0, 256, (12, 16, 3), dtype=np.uint8)
    expected = add_pixel_noise(image, std, np.random.default_rng(seed + 1))
    rng = np.random.default_rng(seed + 1)
    buffer = image.copy()
    assert add_pixel_noise(buffer, std, rng, out=buffer) is buffer and np.array_equal(buffer, expected)
    # the same draws: the generators are in the same state afterwards
    assert rng.integers(0, 2**31) == (lambda g: (add_pixel_noise(image, std, g), g.integers(0, 2**31))[1])(
        np.random.default_rng(seed + 1)
    )

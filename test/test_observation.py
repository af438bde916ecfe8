"""Observation function (docs/algorithms.md A): synthetic sweeps from sensors.ir_sweep and hand-made arrays."""

import numpy as np
import pytest

from swarm_tracking.core import observation as ob
from swarm_tracking.core.scene import Scene
from swarm_tracking.core.sensors import ir_sweep, ray_angles

RHO = 0.185  # config/default.yaml robot.radius
TARGET_RADIUS = 0.11  # 0.15 m ball cut at the IR height
CELLS, D_MIN, D_MAX, NOISE, DROPOUT = 180, 0.05, 2.5, 0.005, 0.01
ARENA = (8.0, 8.0)


def rotation(theta):
    c, s = np.cos(theta), np.sin(theta)
    return np.array([[c, -s], [s, c]])


def sweep_from(me, theta, neighbours_rel, seed, targets_rel=(), noise=NOISE, dropout=DROPOUT):
    """One noisy sweep of the robot at world pose (me, theta); others given in ITS frame."""
    me = np.asarray(me, dtype=float)
    rel = np.asarray(neighbours_rel, dtype=float).reshape(-1, 2)
    targets = np.asarray(targets_rel, dtype=float).reshape(-1, 2)
    world = me + rel @ rotation(theta).T
    target_world = me + targets @ rotation(theta).T
    scene = Scene(
        np.vstack([me, world]), np.full(1 + len(rel), theta), RHO, 0.0, target_world, TARGET_RADIUS, (), ARENA
    )
    rng = np.random.default_rng(seed)
    sweep = ir_sweep(scene, CELLS, D_MIN, D_MAX, noise, dropout, rng, viewers=[0])
    return sweep[0]


def wall_lines_in_robot_frame(me, theta):
    """The four arena walls as (point, unit normal) in the robot frame."""
    me = np.asarray(me, dtype=float)
    back = rotation(theta).T
    walls = [
        ((0.0, 0.0), (1.0, 0.0)),
        ((ARENA[0], 0.0), (1.0, 0.0)),
        ((0.0, 0.0), (0.0, 1.0)),
        ((0.0, ARENA[1]), (0.0, 1.0)),
    ]
    return [((np.asarray(p) - me) @ back.T, np.asarray(n) @ back.T) for p, n in walls]


def distance_to_walls(points, me, theta):
    lines = wall_lines_in_robot_frame(me, theta)
    return np.min([np.abs((points - p) @ n) for p, n in lines], axis=0)


def assert_centres_match(found, truth, tolerance=0.02):
    found = np.asarray(found).reshape(-1, 2)
    truth = np.asarray(truth).reshape(-1, 2)
    assert len(found) == len(truth), f"found {len(found)} robots {found.round(3)}, expected {truth.round(3)}"
    for t in truth:
        assert np.min(np.linalg.norm(found - t, axis=1)) < tolerance, (found.round(3), t)


# ---------------------------------------------------------------------------------------------
# A.1-A.3 on hand-made arrays


def test_cell_angles_follow_the_sensor_convention():
    np.testing.assert_allclose(ob.cell_angles(CELLS), ray_angles(CELLS))
    assert ob.cell_angles(4)[0] == pytest.approx(-np.pi)


def test_measurement_arrays_mark_out_of_range_cells_invalid():
    m = ob.measurement_arrays([0.0, 0.01, 1.0, 3.0, np.inf, np.nan], D_MIN, D_MAX)
    np.testing.assert_array_equal(m.valid, [False, False, True, False, False, False])
    np.testing.assert_array_equal(m.distances, [0, 0, 1.0, 0, 0, 0])


def test_calibration_offset_and_scale_per_cell_and_scalar():
    raw = ob.measurement_arrays(np.r_[np.full(6, 1.0), np.zeros(4)], D_MIN, D_MAX)
    scalar = ob.update_measurement(raw, calibration_offset=0.02, calibration_scale=0.5, d_min=D_MIN, d_max=D_MAX)
    np.testing.assert_allclose(scalar.distances[:6], 0.52)
    assert not scalar.valid[6:].any()  # no return stays no return, the offset does not invent one
    offsets = np.linspace(0.0, 0.09, 10)
    per_cell = ob.update_measurement(raw, calibration_offset=offsets, d_min=D_MIN, d_max=D_MAX)
    np.testing.assert_allclose(per_cell.distances[:6], 1.0 + offsets[:6])
    pushed_out = ob.update_measurement(raw, calibration_scale=3.0, d_min=D_MIN, d_max=D_MAX)
    assert not pushed_out.valid.any()  # corrected beyond d_max -> invalid


def test_isolated_single_cell_returns_are_removed():
    ranges = np.zeros(CELLS)
    ranges[50] = 1.2  # isolated
    ranges[100:105] = 1.0  # a surface
    ranges[179] = 0.8  # isolated across the +-pi seam (neighbours 178 and 0)
    m = ob.update_measurement(ob.measurement_arrays(ranges, D_MIN, D_MAX))
    assert not m.valid[50] and not m.valid[179]
    assert m.valid[100:105].all() and m.valid.sum() == 5
    assert m.had_return[50]  # still evidence that the ray hit something


def test_single_dropout_inside_a_surface_is_filled():
    ranges = np.zeros(CELLS)
    ranges[100:110] = 1.0
    ranges[104] = 0.0
    m = ob.update_measurement(ob.measurement_arrays(ranges, D_MIN, D_MAX))
    assert m.valid[100:110].all() and m.distances[104] == pytest.approx(1.0)


def test_sobel_of_a_step_and_its_circular_wrap():
    d = np.ones(12)
    d[6:] = 2.0
    smoothed, gradient = ob.edge_gradient(d, np.ones(12, dtype=bool))
    # [1 2 1]/4 then [-1 0 1]/2 spreads a unit step as 1/8, 3/8, 3/8, 1/8 ...
    np.testing.assert_allclose(gradient[4:8], [0.125, 0.375, 0.375, 0.125])
    # ... and the step back down from cell 11 to cell 0 is seen across the seam.
    np.testing.assert_allclose(gradient[[10, 11, 0, 1]], [-0.125, -0.375, -0.375, -0.125])
    np.testing.assert_allclose(smoothed[2], 1.0)


def test_sobel_does_not_see_no_return_as_an_edge():
    d = np.zeros(20)
    d[5:10] = 1.0
    _, gradient = ob.edge_gradient(d, d > 0)
    np.testing.assert_allclose(gradient, 0.0)


def test_segmentation_cuts_at_the_depth_step_itself():
    d = np.zeros(CELLS)
    d[20:30] = 1.0
    d[30:40] = 2.0
    cut = ob.segment_cuts(d, d > 0)
    segments = ob.segment_sweep(d > 0, cut)
    assert [list(s) for s in segments] == [list(range(20, 30)), list(range(30, 40))]


def test_segment_across_plus_minus_pi_is_one_segment():
    valid = np.zeros(CELLS, dtype=bool)
    valid[[177, 178, 179, 0, 1, 2]] = True
    valid[[60, 61, 62]] = True
    d = np.where(valid, 1.0, 0.0)
    segments = ob.segment_sweep(valid, ob.segment_cuts(d, valid))
    assert sorted(map(list, segments)) == [[60, 61, 62], [177, 178, 179, 0, 1, 2]]
    everything = ob.segment_sweep(np.ones(8, dtype=bool), np.zeros(8, dtype=bool))
    assert [list(s) for s in everything] == [list(range(8))]


def test_known_radius_circle_fit_recovers_a_partly_seen_disc():
    centre = np.array([1.2, 0.4])
    phi = np.linspace(np.pi - 0.3, np.pi + 0.5, 7)  # a one-sided piece of the near face
    points = centre + RHO * np.column_stack([np.cos(phi), np.sin(phi)])
    fit = ob.fit_circle_known_radius(points, RHO, centre * 1.1)
    np.testing.assert_allclose(fit.centre, centre, atol=1e-6)
    assert fit.rms < 1e-6


# ---------------------------------------------------------------------------------------------
# A.4 on synthetic sweeps (sensors.ir_sweep, noise and dropout on, seeded)

ME, THETA = (1.1, 4.0), 2.6  # 1.1 m from the wall x = 0, which lies ahead-left at this heading


@pytest.mark.parametrize("seed", range(8))
def test_two_neighbours_and_a_wall(seed):
    neighbours = np.array([[0.85, 0.35], [0.15, -0.95]])
    sweep = sweep_from(ME, THETA, neighbours, seed)
    result = ob.observe(sweep)
    assert_centres_match(result.robot_centres, neighbours)
    assert len(result.border_segments) >= 1
    # every border return really is on a wall, and the wall in front is found as a line
    assert distance_to_walls(result.border_points, ME, THETA).max() < 0.03
    assert len(result.border_points) > 30
    labels = result.cell_labels
    assert (labels[~result.measurement.valid] == ob.CELL_NO_RETURN).all()  # filled dropouts are valid
    assert (labels == ob.CELL_ROBOT).sum() >= 15


@pytest.mark.parametrize("seed", range(8))
def test_two_touching_robots_are_split_into_two(seed):
    a = np.array([0.95, -0.1])
    b = a + 2.0 * RHO * 1.002 * np.array([np.cos(1.9), np.sin(1.9)])  # side by side, touching
    sweep = sweep_from((4.0, 4.0), 0.3, [a, b], seed)
    # precondition: their arcs form one segment whose chord exceeds the diameter, so the plain
    # A.4 chord rule would call it arena border
    m = ob.update_measurement(ob.measurement_arrays(sweep, D_MIN, D_MAX))
    segments = ob.segment_sweep(m.valid, ob.segment_cuts(m.distances, m.valid))
    assert len(segments) == 1
    assert ob.chord_length(m.distances[segments[0]], m.angles[segments[0]]) > 2 * RHO + 0.05
    result = ob.observe(sweep)
    assert_centres_match(result.robot_centres, [a, b])
    assert len(result.border_segments) == 0


@pytest.mark.parametrize("seed", range(4))
def test_neighbour_behind_across_plus_minus_pi(seed):
    behind = np.array([-0.9, 0.03])  # its arc spans cells ..., 178, 179, 0, 1, ...
    sweep = sweep_from((4.0, 4.0), 1.0, [behind, [0.4, 0.8]], seed)
    result = ob.observe(sweep)
    assert_centres_match(result.robot_centres, [behind, [0.4, 0.8]])
    wrapped = [s for s in result.segments if s.kind == "robot" and 0 in s.cells and CELLS - 1 in s.cells]
    assert len(wrapped) == 1


def test_arena_corner_is_border_not_robot():
    me, theta = (0.9, 0.8), -2.4  # looking into the corner (0, 0)
    for seed in range(6):
        result = ob.observe(sweep_from(me, theta, [], seed))
        assert len(result.robot_centres) == 0
        assert len(result.border_segments) >= 2  # the two walls, split at the corner
        assert distance_to_walls(result.border_points, me, theta).max() < 0.03


def test_least_squares_centre_beats_the_plain_formula_on_a_partly_occluded_disc():
    near, far = np.array([0.6, 0.0]), np.array([1.3, 0.33])  # near hides about half of far
    sweep = sweep_from((4.0, 4.0), 0.0, [near, far], seed=3, dropout=0.0)
    result = ob.observe(sweep)
    assert_centres_match(result.robot_centres, [near, far])
    far_segment = next(s for s in result.segments if s.kind == "robot" and np.linalg.norm(s.centre - far) < 0.05)
    m = result.measurement
    plain = ob.paper_centre(m.distances[far_segment.cells], m.angles[far_segment.cells], RHO)
    assert np.linalg.norm(far_segment.centre - far) < 0.01
    assert np.linalg.norm(plain - far) > 0.03  # the A.4 point is biased for a partly seen disc


# ---------------------------------------------------------------------------------------------
# A.5 targets


def bearing_and_range(p):
    return float(np.arctan2(p[1], p[0])), float(np.linalg.norm(p))


@pytest.mark.parametrize("seed", range(6))
def test_target_seen_by_the_ir_is_not_a_robot(seed):
    target = np.array([1.1, 0.35])
    neighbours = np.array([[0.6, -0.75], [1.1, 0.35 + RHO + TARGET_RADIUS + 0.01]])  # one touches the target
    sweep = sweep_from((4.0, 4.0), 0.2, neighbours, seed, targets_rel=[target])
    bearing, distance = bearing_and_range(target)
    result = ob.observe(
        sweep,
        ob.ObservationParams(target_radius=TARGET_RADIUS),
        target_bearings=[bearing + 0.004],  # ~half a pixel of camera bearing error
        target_ranges_from_size=[1.15 * distance],  # apparent size: a rough range
        target_class_ids=[2],
    )
    assert_centres_match(result.robot_centres, neighbours)
    targets = result.targets
    assert targets.from_ir[0] and targets.class_ids[0] == 2
    assert np.linalg.norm(targets.positions[0] - target) < 0.02
    assert (result.cell_labels == ob.CELL_TARGET).sum() >= 4


def test_target_range_from_ir_only_when_the_ir_sees_a_target_sized_disc():
    me, theta = (6.5, 4.0), 0.0  # the wall x = 8 is 1.5 m ahead
    target = np.array([0.9, 0.7])
    sweep = sweep_from(me, theta, [], seed=0, targets_rel=[target], noise=0.0, dropout=0.0)
    angles = ob.cell_angles(CELLS)
    bearing, distance = bearing_and_range(target)
    located = ob.locate_targets(
        [bearing, bearing, 0.0],
        [distance * 1.1, 0.5 * distance, 1.45],
        sweep,
        angles,
        [0, 1, 2],
        target_radius=TARGET_RADIUS,
    )
    # 0: size range roughly right -> the IR range replaces it
    assert located.from_ir[0] and np.linalg.norm(located.positions[0] - target) < 0.005
    # 1: the size range disagrees with the IR (something else in the way): size range kept
    assert not located.from_ir[1] and located.ranges[1] == pytest.approx(0.5 * distance)
    # 2: the IR sees the wall at a consistent range, but a wall goes on past a target's flanks
    assert not located.from_ir[2] and located.ranges[2] == pytest.approx(1.45)
    np.testing.assert_allclose(located.positions[2], [1.45, 0.0])
    target_returns = ob.measurement_arrays(sweep, D_MIN, D_MAX).points[located.cells]
    assert len(target_returns) >= 4
    assert np.all(np.linalg.norm(target_returns - target, axis=1) < TARGET_RADIUS + 0.01)
    empty = ob.locate_targets([], [], sweep, angles)
    assert empty.positions.shape == (0, 2) and not empty.cells.any()


def test_params_from_scenario_reads_the_robot_and_ir_sections():
    scenario = {"robot": {"radius": 0.2}, "ir": {"d_min": 0.1, "d_max": 2.0, "range_noise_std": 0.01}}
    params = ob.ObservationParams.from_scenario(scenario, target_radius=0.1)
    assert (params.robot_radius, params.d_min, params.d_max, params.target_radius) == (0.2, 0.1, 2.0, 0.1)
    assert params.fit_tolerance == pytest.approx(0.025)
    two_balls = {"ir": {"height": 0.05}, "targets": [{"radius": 0.15}, {"radius": 0.15}]}
    balls = ob.ObservationParams.from_scenario(two_balls)
    assert balls.target_radius == pytest.approx(np.sqrt(0.15**2 - 0.1**2))  # the ball's cut at the IR height


def test_the_fits_fast_linear_algebra_is_bit_identical_to_numpys():
    """Speed (issue 9): fits.py solves its Gauss-Newton steps with numpy's lstsq kernel directly;
    a lockstep result must not change, so every value must equal np.linalg's bit for bit."""
    from swarm_tracking.core.observation.fits import lstsq_solution, row_norms, vector_norm

    rng = np.random.default_rng(7)
    for rows, cols in [(3, 2), (12, 2), (40, 2), (4, 3), (25, 3), (2, 3)]:
        for _ in range(50):
            a = rng.normal(size=(rows, cols)) * rng.uniform(1e-3, 1e3)
            b = rng.normal(size=rows)
            assert np.array_equal(lstsq_solution(a, b), np.linalg.lstsq(a, b, rcond=None)[0])
            assert np.array_equal(row_norms(a[:, :2].copy()), np.linalg.norm(a[:, :2], axis=1))
            assert vector_norm(b) == np.linalg.norm(b)
    singular = np.ones((5, 2))  # rank 1: the minimum-norm solution, as np.linalg.lstsq gives it
    assert np.array_equal(lstsq_solution(singular, np.arange(5.0)), np.linalg.lstsq(singular, np.arange(5.0))[0])

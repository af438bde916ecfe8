"""IR sweep and encoder models (core.sensors, docs/algorithms.md A.1)."""

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from swarm_tracking.core import sensors
from swarm_tracking.core.scene import Scene

K = 180
ARENA = (8.0, 8.0)


def brute_force_ranges(robot_xy, robot_theta, disc_xy, disc_radius, arena, cells, own):
    """Reference: one ray at a time, every disc, the four walls."""
    out = np.full((len(robot_xy), cells), np.inf)
    for i, (p, theta) in enumerate(zip(robot_xy, robot_theta)):
        for k, angle in enumerate(sensors.ray_angles(cells)):
            d = np.array([math.cos(theta + angle), math.sin(theta + angle)])
            best = math.inf
            for j, (c, r) in enumerate(zip(disc_xy, disc_radius)):
                if j == own[i]:
                    continue
                rel = c - p
                b, cc = d @ rel, rel @ rel - r * r
                if b * b - cc < 0:
                    continue
                t = b + math.sqrt(b * b - cc) if cc < 0 else b - math.sqrt(b * b - cc)
                if t > 0:
                    best = min(best, t)
            for axis, size in enumerate(arena):
                if d[axis] > 0:
                    best = min(best, (size - p[axis]) / d[axis])
                elif d[axis] < 0:
                    best = min(best, -p[axis] / d[axis])
            out[i, k] = best
    return out


def sweep(
    robot_xy,
    robot_theta,
    disc_xy,
    disc_radius,
    rng=None,
    arena=ARENA,
    cells=K,
    d_min=0.05,
    d_max=2.5,
    noise=0.0,
    dropout=0.0,
    self_index=None,
):
    rng = rng or np.random.default_rng(0)
    exact = sensors.true_ranges(
        np.asarray(robot_xy, float),
        np.asarray(robot_theta, float),
        np.asarray(disc_xy, float),
        np.asarray(disc_radius, float),
        arena,
        cells,
        self_index,
        max_range=d_max,
    )
    return sensors.noisy_ranges(exact, d_min, d_max, noise, dropout, rng)


def test_ray_angles_follow_laserscan_convention():
    angles = sensors.ray_angles(K)
    assert angles.shape == (K,)
    assert angles[0] == pytest.approx(-math.pi)
    assert angles[K // 2] == pytest.approx(0.0, abs=1e-12)  # straight ahead
    assert angles[K // 4] == pytest.approx(-math.pi / 2)  # right
    assert angles[3 * K // 4] == pytest.approx(math.pi / 2)  # left
    assert np.allclose(np.diff(angles), 2 * math.pi / K)
    fields = sensors.laserscan_fields(K, 0.05, 2.5)
    assert fields["angle_min"] == pytest.approx(-math.pi)
    assert fields["angle_max"] == pytest.approx(angles[-1])
    assert fields["angle_increment"] == pytest.approx(2 * math.pi / K)


@given(
    theta=st.floats(-math.pi, math.pi),
    cell=st.integers(0, K - 1),
    distance=st.floats(0.5, 2.2),
    radius=st.floats(0.05, 0.3),
)
def test_disc_range_is_centre_distance_minus_radius_in_its_cell(theta, cell, distance, radius):
    robot = np.array([4.0, 4.0])
    bearing = theta + sensors.ray_angles(K)[cell]
    disc = robot + distance * np.array([math.cos(bearing), math.sin(bearing)])
    ranges = sweep([robot], [theta], [robot, disc], [0.185, radius], d_max=3.0)
    assert ranges.dtype == np.float32 and ranges.shape == (1, K)
    assert ranges[0, cell] == pytest.approx(distance - radius, abs=1e-5)
    # The cell pointing away from the disc sees a wall (> 3 m from the centre of an 8 m arena: none).
    assert ranges[0, (cell + K // 2) % K] == 0.0


def test_walls_give_axis_and_diagonal_distances():
    robot, theta = np.array([[2.0, 3.0]]), np.array([0.0])
    exact = sensors.true_ranges(robot, theta, robot, [0.185], ARENA, K)
    assert exact[0, K // 2] == pytest.approx(6.0)  # ahead (+x): wall x = 8
    assert exact[0, 3 * K // 4] == pytest.approx(5.0)  # left (+y): wall y = 8
    assert exact[0, 0] == pytest.approx(2.0)  # behind: wall x = 0
    assert exact[0, K // 4] == pytest.approx(3.0)  # right: wall y = 0
    oblique = K // 2 + K // 6  # 60 deg left: y = 8 (5 m / sin 60) before x = 8 (6 m / cos 60)
    assert exact[0, oblique] == pytest.approx(5.0 / math.sin(math.pi / 3))
    # Heading rotates the sweep: facing +y, straight ahead is the wall y = 8.
    turned = sensors.true_ranges(robot, np.array([math.pi / 2]), robot, [0.185], ARENA, K)
    assert turned[0, K // 2] == pytest.approx(5.0)
    assert turned[0, 0] == pytest.approx(3.0)


def test_walls_within_range_are_reported_with_noise_off():
    ranges = sweep([[0.5, 0.5]], [0.0], [[0.5, 0.5]], [0.185], d_max=2.5)
    assert ranges[0, 0] == pytest.approx(0.5, abs=1e-6)  # wall behind
    assert ranges[0, K // 4] == pytest.approx(0.5, abs=1e-6)  # wall on the right
    assert ranges[0, K // 2] == 0.0  # 7.5 m ahead: out of range


def test_own_disc_is_ignored_and_self_index_overrides():
    robot = np.array([[4.0, 4.0]])
    alone = sweep(robot, [0.0], robot, [0.185], d_max=10.0)
    assert np.all(alone >= 4.0 - 1e-5)  # only walls
    # Explicit self_index: the robot's own disc listed second, a neighbour first.
    neighbour = [5.0, 4.0]
    ranges = sweep(robot, [0.0], [neighbour, robot[0]], [0.185, 0.185], d_max=10.0, self_index=[1])
    assert ranges[0, K // 2] == pytest.approx(1.0 - 0.185, abs=1e-5)
    assert ranges[0, 0] == pytest.approx(4.0, abs=1e-5)
    # self_index = -1: no own disc at all, every disc is an obstacle.
    ranges = sweep(robot, [0.0], [neighbour], [0.185], d_max=10.0, self_index=[-1])
    assert ranges[0, K // 2] == pytest.approx(0.815, abs=1e-5)


def test_out_of_range_reads_zero():
    robot = np.array([[4.0, 4.0]])
    far = sweep(robot, [0.0], robot, [0.185], d_max=2.5)
    assert np.all(far == 0.0)  # walls 4+ m away
    # A disc closer than d_min (surface 0.03 m from the centre) reads 0; one at 1 m does not.
    close = sweep(robot, [0.0], [robot[0], [4.2, 4.0], [3.0, 4.0]], [0.185, 0.17, 0.1], d_min=0.05)
    assert close[0, K // 2] == 0.0
    assert close[0, 0] == pytest.approx(0.9, abs=1e-5)


def test_nearest_surface_wins_and_discs_shadow_each_other():
    robot = np.array([[2.0, 2.0]])
    discs = [robot[0], [3.0, 2.0], [3.6, 2.0]]  # the second disc is behind the first
    ranges = sweep(robot, [0.0], discs, [0.185, 0.2, 0.3], d_max=3.0)
    assert ranges[0, K // 2] == pytest.approx(0.8, abs=1e-5)


@given(seed=st.integers(0, 2**31 - 1), n=st.integers(1, 12), m=st.integers(0, 6))
def test_matches_brute_force_reference(seed, n, m):
    rng = np.random.default_rng(seed)
    robot_xy = rng.uniform(0.3, 7.7, (n, 2))
    robot_theta = rng.uniform(-math.pi, math.pi, n)
    disc_xy = np.vstack([robot_xy, rng.uniform(0.0, 8.0, (m, 2))])
    disc_r = np.concatenate([np.full(n, 0.185), rng.uniform(0.05, 0.5, m)])
    cells = 36
    got = sensors.true_ranges(robot_xy, robot_theta, disc_xy, disc_r, ARENA, cells)
    want = brute_force_ranges(robot_xy, robot_theta, disc_xy, disc_r, ARENA, cells, own=np.arange(n))
    assert np.allclose(got, want, atol=1e-9)
    # Leaving out discs beyond max_range changes nothing within it.
    limited = sensors.true_ranges(robot_xy, robot_theta, disc_xy, disc_r, ARENA, cells, max_range=2.5)
    inside = want <= 2.5
    assert np.allclose(limited[inside], want[inside]) and np.all(limited[~inside] > 2.5)


def test_robot_centre_inside_another_disc_sees_its_far_wall():
    robot = np.array([[4.0, 4.0]])
    ranges = sensors.true_ranges(robot, [0.0], [robot[0], [4.1, 4.0]], [0.185, 0.185], ARENA, K)
    assert ranges[0, K // 2] == pytest.approx(0.1 + 0.185)
    assert ranges[0, 0] == pytest.approx(0.185 - 0.1)


def test_noise_dropout_statistics():
    # Many robots in a 2x2 arena: every cell has a valid wall return, so all zeros are dropouts.
    rng = np.random.default_rng(11)
    n = 200
    robot_xy = rng.uniform(0.8, 1.2, (n, 2))
    theta = rng.uniform(-math.pi, math.pi, n)
    arena = (2.0, 2.0)
    exact = sensors.true_ranges(robot_xy, theta, np.zeros((0, 2)), np.zeros(0), arena, K, self_index=np.full(n, -1))
    ranges = sweep(
        robot_xy,
        theta,
        np.zeros((0, 2)),
        np.zeros(0),
        rng=rng,
        arena=arena,
        noise=0.01,
        dropout=0.1,
        self_index=np.full(n, -1),
    )
    dropped = ranges == 0.0
    cells = dropped.size
    assert abs(dropped.mean() - 0.1) < 4 * math.sqrt(0.1 * 0.9 / cells)
    error = ranges[~dropped] - exact[~dropped]
    assert abs(error.mean()) < 4 * 0.01 / math.sqrt(error.size)
    assert error.std() == pytest.approx(0.01, rel=0.03)


def test_noisy_values_outside_limits_read_zero():
    # Robots facing a wall exactly d_max ahead: about half the noisy readings land beyond d_max
    # and must read 0; the neighbouring cells are truly out of range (1/cos(2 deg) m).
    n = 400
    robot_xy = np.tile([1.0, 4.0], (n, 1))
    ranges = sweep(
        robot_xy,
        np.full(n, math.pi),
        np.zeros((0, 2)),
        np.zeros(0),
        rng=np.random.default_rng(5),
        d_max=1.0,
        noise=0.01,
        self_index=np.full(n, -1),
    )
    assert ranges.max() <= 1.0
    ahead = ranges[:, K // 2]
    assert abs((ahead == 0.0).mean() - 0.5) < 4 * 0.5 / math.sqrt(n)
    assert np.all(ranges[:, K // 2 + 1] == 0.0) and np.all(ranges[:, K // 2 - 1] == 0.0)


def test_seeded_reproducibility():
    rng = np.random.default_rng(3)
    robot_xy = rng.uniform(1, 7, (7, 2))
    theta = rng.uniform(-3, 3, 7)
    discs = np.vstack([robot_xy, [[4.0, 4.0], [2.0, 6.0]]])
    radii = np.r_[np.full(7, 0.185), 0.15, 0.15]
    a = sweep(robot_xy, theta, discs, radii, rng=np.random.default_rng(42), noise=0.005, dropout=0.01)
    b = sweep(robot_xy, theta, discs, radii, rng=np.random.default_rng(42), noise=0.005, dropout=0.01)
    c = sweep(robot_xy, theta, discs, radii, rng=np.random.default_rng(43), noise=0.005, dropout=0.01)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)


def test_noisy_wheel_speeds():
    true = np.tile([1.0, -2.0, 3.0], (4000, 1))
    a = sensors.noisy_wheel_speeds(true, 0.02, np.random.default_rng(1))
    b = sensors.noisy_wheel_speeds(true, 0.02, np.random.default_rng(1))
    assert a.shape == true.shape and np.array_equal(a, b)
    assert (a - true).std() == pytest.approx(0.02, rel=0.05)
    assert np.array_equal(sensors.noisy_wheel_speeds(true, 0.0, np.random.default_rng(1)), true)


def test_sphere_section_radius():
    assert sensors.sphere_section_radius(0.15, 0.15, 0.15) == pytest.approx(0.15)
    assert sensors.sphere_section_radius(0.15, 0.15, 0.05) == pytest.approx(math.sqrt(0.15**2 - 0.1**2))
    assert sensors.sphere_section_radius(0.15, 0.15, 0.4) == 0.0


def test_ir_sweep_of_a_scene_is_the_disc_model_with_the_ir_plane_cut_and_own_discs_left_out():
    """ir_sweep(Scene): robots are discs of robot_radius, targets discs cut at the IR plane, each
    robot's own disc left out; viewers picks rows (the same noise stream as the disc-level calls)."""
    rng = np.random.default_rng(4)
    robot_xy = rng.uniform(0.5, 7.5, (5, 2))
    theta = rng.uniform(-math.pi, math.pi, 5)
    target_xy, target_r = rng.uniform(0.5, 7.5, (3, 2)), np.array([0.15, 0.1, 0.2])
    scene = Scene(robot_xy, theta, 0.185, 0.21, target_xy, target_r, (), ARENA)
    got = sensors.ir_sweep(scene, K, 0.05, 2.5, 0.005, 0.05, np.random.default_rng(9), plane_height=0.05)
    cut = sensors.sphere_section_radius(target_r, target_r, 0.05)
    assert np.all(cut < target_r)
    discs, radii = np.vstack([robot_xy, target_xy]), np.r_[np.full(5, 0.185), cut]
    exact = sensors.true_ranges(robot_xy, theta, discs, radii, ARENA, K, max_range=2.5)
    want = sensors.noisy_ranges(exact, 0.05, 2.5, 0.005, 0.05, np.random.default_rng(9))
    assert got.dtype == np.float32 and np.array_equal(got, want)
    some = sensors.ir_sweep(scene, K, 0.05, 2.5, 0.0, 0.0, np.random.default_rng(0), viewers=[3, 1])
    full = sensors.true_ranges(
        robot_xy, theta, np.vstack([robot_xy, target_xy]), np.r_[np.full(5, 0.185), target_r], ARENA, K
    )
    for row, i in enumerate([3, 1]):
        valid = (full[i] >= 0.05) & (full[i] <= 2.5)
        np.testing.assert_allclose(some[row][valid], full[i][valid], atol=1e-5)
        assert np.all(some[row][~valid] == 0.0)

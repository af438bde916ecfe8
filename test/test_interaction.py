"""Local interaction (docs/algorithms.md B): fixed point, Lyapunov decrease, degenerate inputs, commands."""

import numpy as np
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st

from swarm_tracking.core.interaction import (
    collision_avoidance,
    distance_changes,
    guard_goal,
    interaction_goal,
    lattice_error,
    lyapunov,
    motion_command,
    side_normal,
    single_neighbour_goal,
    triangle_polar,
)

angles = st.floats(-np.pi, np.pi, allow_nan=False)
coordinates = st.floats(-50.0, 50.0, allow_nan=False)


def rotation(theta):
    c, s = np.cos(theta), np.sin(theta)
    return np.array([[c, -s], [s, c]])


def to_frame(points, origin, theta):
    """World points (..., 2) in the frame of a robot at origin with heading theta."""
    return (np.asarray(points) - origin) @ rotation(theta)


def from_frame(points, origin, theta):
    return np.asarray(points) @ rotation(theta).T + origin


def triangle_area(p):
    a, b = p[1] - p[0], p[2] - p[0]
    return 0.5 * abs(a[0] * b[1] - a[1] * b[0])


@given(
    d_u=st.floats(0.05, 20.0),
    theta=angles,
    frame_theta=angles,
    offset_x=coordinates,
    offset_y=coordinates,
    vertex=st.integers(0, 2),
    swap=st.booleans(),
)
def test_equilateral_triangle_is_a_fixed_point_in_any_frame(d_u, theta, frame_theta, offset_x, offset_y, vertex, swap):
    phi = theta + np.arange(3) * 2.0 * np.pi / 3.0
    corners = d_u / np.sqrt(3.0) * np.column_stack([np.cos(phi), np.sin(phi)])
    corners += [offset_x, offset_y]
    me = corners[vertex]
    s1, s2 = corners[(vertex + 1) % 3], corners[(vertex + 2) % 3]
    if swap:
        s1, s2 = s2, s1
    local_s1, local_s2 = to_frame([s1, s2], me, frame_theta)
    goal = interaction_goal(local_s1, local_s2, d_u)
    np.testing.assert_allclose(goal, [0.0, 0.0], atol=1e-9 * max(d_u, 1.0) + 1e-9 * (abs(offset_x) + abs(offset_y)))
    d_i, alpha_i = triangle_polar(local_s1, local_s2)
    assert d_i == pytest.approx(d_u / np.sqrt(3.0), rel=1e-9)
    assert abs(alpha_i) < 1e-7
    assert lyapunov([0.0, 0.0], local_s1, local_s2, d_u) < 1e-12
    assert lattice_error([0.0, 0.0], local_s1, local_s2, d_u) < 1e-7


@given(
    frame_theta=angles,
    offset=st.tuples(coordinates, coordinates),
    xs=st.lists(st.floats(-3.0, 3.0), min_size=4, max_size=4),
)
def test_goal_is_frame_invariant(frame_theta, offset, xs):
    """Rotating / translating the robot's frame moves the goal with it (non-degenerate triangles;
    the degenerate fallbacks are frame-bound by design, see the next tests)."""
    me = np.array(offset)
    s1, s2 = me + np.array(xs[:2]), me + np.array(xs[2:])
    assume(triangle_area(np.array([me, s1, s2])) > 1e-3)
    world_goal = interaction_goal(s1, s2, 1.0, r_i=me)
    local = to_frame([s1, s2], me, frame_theta)
    local_goal = interaction_goal(local[0], local[1], 1.0)
    np.testing.assert_allclose(from_frame(local_goal, me, frame_theta), world_goal, atol=1e-9 * (1 + np.abs(me).max()))


def swarm_lyapunov(positions, d_u):
    """sum_i V_i over the three robots, each with the two others as its (fixed) neighbours."""
    return sum(float(lyapunov(positions[i], positions[(i + 1) % 3], positions[(i + 2) % 3], d_u)) for i in range(3))


@given(
    corners=st.lists(st.tuples(st.floats(-2.0, 2.0), st.floats(-2.0, 2.0)), min_size=3, max_size=3),
    headings=st.lists(angles, min_size=3, max_size=3),
    d_u=st.floats(0.5, 1.5),
)
def test_three_robots_lyapunov_never_increases_and_triangle_converges(corners, headings, d_u):
    positions = np.array(corners, dtype=float)
    sides = [np.linalg.norm(positions[i] - positions[(i + 1) % 3]) for i in range(3)]
    assume(min(sides) > 0.1 and triangle_area(positions) > 0.05)  # non-degenerate start
    dt, v_max = 0.02, 0.8
    value = swarm_lyapunov(positions, d_u)
    for _ in range(1500):
        velocities = []
        for i in range(3):  # each robot: its own frame, its own observation of the two others
            me, theta = positions[i], headings[i]
            s1, s2 = to_frame([positions[(i + 1) % 3], positions[(i + 2) % 3]], me, theta)
            local_velocity = motion_command(interaction_goal(s1, s2, d_u), gain=1.0, v_max=v_max)
            velocities.append(local_velocity @ rotation(theta).T)  # back to the simulation frame
            assert np.linalg.norm(local_velocity) <= v_max + 1e-12
        positions = positions + dt * np.array(velocities)
        new_value = swarm_lyapunov(positions, d_u)
        assert new_value <= value + 1e-10, (value, new_value)
        value = new_value
        if lattice_error(positions[0], positions[1], positions[2], d_u) < 0.01:
            break
    assert lattice_error(positions[0], positions[1], positions[2], d_u) < 0.01


def test_lattice_error_is_the_rms_side_error_of_eq_1():
    r_i, r_s1, r_s2 = np.array([0.0, 0.0]), np.array([1.0, 0.0]), np.array([0.0, 1.3])
    sides = np.array([1.0, 1.3, np.hypot(1.0, 1.3)])
    assert distance_changes(r_i, r_s1, r_s2, 1.0) == pytest.approx(np.sum((sides - 1.0) ** 2))
    assert lattice_error(r_i, r_s1, r_s2, 1.0) == pytest.approx(np.sqrt(np.sum((sides - 1.0) ** 2) / 3.0))
    assert lattice_error(2 * r_i, 2 * r_s1, 2 * r_s2, 2.0) == pytest.approx(lattice_error(r_i, r_s1, r_s2, 1.0))


def test_goal_lies_on_the_robots_side_of_its_neighbours():
    goal = interaction_goal([1.0, 1.0], [1.0, -1.0], 1.0)  # neighbours ahead, line x = 1
    assert goal[0] < 1.0
    centroid = np.array([2.0, 0.0]) / 3.0
    np.testing.assert_allclose(goal, centroid + [-1.0 / np.sqrt(3.0), 0.0])


@pytest.mark.parametrize(
    "r_s1, r_s2, expected_normal",
    [
        ([1.0, 0.0], [2.0, 0.0], [0.0, 1.0]),  # r_i on the line s1s2: left normal of s1 -> s2
        ([2.0, 0.0], [1.0, 0.0], [0.0, -1.0]),  # swapped labels: the other side, deterministically
        ([-1.0, 0.0], [1.0, 0.0], [0.0, 1.0]),  # r_i between s1 and s2
        ([1.0, 0.0], [1.0, 0.0], [-1.0, 0.0]),  # s1 == s2: back away from the double point
        ([0.0, 0.0], [0.0, 0.0], [1.0, 0.0]),  # everything at r_i: +x
        ([0.0, 0.0], [1.0, 0.0], [0.0, 1.0]),  # r_i == s1
    ],
)
def test_degenerate_neighbours_give_a_finite_documented_goal(r_s1, r_s2, expected_normal):
    normal = side_normal(r_s1, r_s2)
    np.testing.assert_allclose(normal, expected_normal, atol=1e-12)
    goal = interaction_goal(r_s1, r_s2, 1.0)
    d_i, alpha_i = triangle_polar(r_s1, r_s2)
    assert np.all(np.isfinite(goal)) and np.isfinite(d_i) and np.isfinite(alpha_i)
    assert np.isfinite(lyapunov([0, 0], r_s1, r_s2, 1.0)) and np.isfinite(lattice_error([0, 0], r_s1, r_s2, 1.0))


def test_functions_broadcast_over_many_robots():
    rng = np.random.default_rng(0)
    s1, s2 = rng.normal(size=(5, 2)), rng.normal(size=(5, 2))
    batch = interaction_goal(s1, s2, 1.0)
    single = np.array([interaction_goal(a, b, 1.0) for a, b in zip(s1, s2)])
    np.testing.assert_allclose(batch, single)
    assert motion_command(batch, 1.0, 0.1).shape == (5, 2)
    assert triangle_polar(s1, s2)[0].shape == (5,)


def test_motion_command_is_saturated_proportional():
    np.testing.assert_allclose(motion_command([0.1, -0.2], gain=1.0, v_max=0.8), [0.1, -0.2])
    v = motion_command([3.0, 4.0], gain=1.0, v_max=0.5)
    np.testing.assert_allclose(v, [0.3, 0.4])  # direction kept, speed capped
    np.testing.assert_allclose(motion_command([0.0, 0.0], 1.0, 0.5), [0.0, 0.0])
    np.testing.assert_allclose(motion_command([0.2, 0.0], gain=2.0, v_max=1.0), [0.4, 0.0])


def test_collision_avoidance_pushes_away_from_close_returns_only():
    safety = 2 * 0.185 + 0.05
    np.testing.assert_allclose(collision_avoidance(np.zeros((0, 2)), safety, 1.0), [0.0, 0.0])
    np.testing.assert_allclose(collision_avoidance([[1.0, 0.0]], safety, 1.0), [0.0, 0.0])  # far
    v = collision_avoidance([[0.3, 0.0]], safety, 2.0)
    np.testing.assert_allclose(v, [-2.0 * (safety - 0.3), 0.0])
    # a wall returning on many cells pushes no harder than one return at the same distance
    wall = np.column_stack([np.full(20, 0.3), np.zeros(20)])
    np.testing.assert_allclose(collision_avoidance(wall, safety, 2.0), v)
    # symmetric obstacles cancel; no-return points (0, 0) are ignored
    symmetric = collision_avoidance([[0.3, 0.0], [-0.3, 0.0], [0.0, 0.0]], safety, 1.0)
    np.testing.assert_allclose(symmetric, [0.0, 0.0], atol=1e-12)
    assert np.linalg.norm(collision_avoidance([[0.01, 0.02], [0.2, -0.1]], safety, 1.0)) <= safety


def test_the_push_leaves_the_nearest_obstacle_however_many_cells_a_farther_one_fills():
    """three_targets seed 3 (docs/algorithms.md C.6): a robot pinned between a wall 0.35 m behind its centre and
    a target (radius 0.11 m in the IR plane) centred 0.38 m in front, as a 1-degree IR sweep sees them: 163
    cells of wall, 33 of target. Weighted by the penetration alone, the wall's cells outweighed the target's
    and the push drove the robot into the target (+0.23 m along x); by its square, it leaves the target."""
    cells = []
    for degree in range(360):
        u = np.array([np.cos(np.radians(degree)), np.sin(np.radians(degree))])
        ranges = [-0.35 / u[0]] if u[0] < -1e-9 else []
        b = 0.38 * u[0]
        if b * b - (0.38**2 - 0.11**2) >= 0.0 and b > 0.0:
            ranges.append(b - np.sqrt(b * b - (0.38**2 - 0.11**2)))
        if ranges and min(ranges) < 2.5:
            cells.append(min(ranges) * u)
    push = collision_avoidance(np.array(cells), 0.5, 1.0, full_within=0.3)
    assert push[0] < 0.0 and abs(push[1]) < 1e-9


def test_within_the_guard_the_push_keeps_its_strength_between_obstacles_on_opposite_sides():
    """core.interaction.collision_avoidance ``full_within`` (local_interaction passes guard_distance;
    docs/algorithms.md B, C.5 "The guard"): a robot pinned between a wall behind-left and a target
    ahead-right. The penetration-weighted mean direction nearly cancels, so the plain push is weak;
    within the guard distance it keeps the deepest penetration's strength along that direction."""
    safety = 0.5
    returns = [[-0.05, 0.28], [0.2, -0.15]]  # the wall 0.285 m off, the target 0.25 m off
    plain = collision_avoidance(returns, safety, 1.0)
    full = collision_avoidance(returns, safety, 1.0, full_within=0.3)
    deepest = safety - np.hypot(0.2, -0.15)
    assert np.linalg.norm(plain) < 0.5 * deepest
    np.testing.assert_allclose(np.linalg.norm(full), deepest)
    np.testing.assert_allclose(full / np.linalg.norm(full), plain / np.linalg.norm(plain))
    # beyond the guard distance nothing changes, and an exact squeeze stays 0 (no way out to name)
    np.testing.assert_allclose(collision_avoidance(returns, safety, 1.0, full_within=0.2), plain)
    symmetric = [[0.25, 0.0], [-0.25, 0.0]]
    np.testing.assert_allclose(collision_avoidance(symmetric, safety, 1.0, full_within=0.3), [0.0, 0.0], atol=1e-12)


def test_guard_removes_only_the_approach_to_close_returns():
    """core.interaction.guard_goal: no component towards a return inside guard_distance survives."""
    np.testing.assert_allclose(guard_goal([0.3, 0.2], [[0.25, 0.0]], 0.0), [0.3, 0.2])  # off
    np.testing.assert_allclose(guard_goal([0.3, 0.2], [[0.4, 0.0]], 0.3), [0.3, 0.2])  # return too far
    np.testing.assert_allclose(guard_goal([0.3, 0.2], [[0.25, 0.0]], 0.3), [0.0, 0.2])  # approach cut
    np.testing.assert_allclose(guard_goal([-0.3, 0.2], [[0.25, 0.0]], 0.3), [-0.3, 0.2])  # moving away kept
    np.testing.assert_allclose(guard_goal([0.3, 0.2], [[0.0, 0.0]], 0.3), [0.3, 0.2])  # no return
    # squeezed from both sides (the crossing targets of "The guard"): only the way out is left
    squeeze = [[0.2, 0.1], [-0.2, 0.1]]
    np.testing.assert_allclose(guard_goal([0.05, -0.2], squeeze, 0.3), [0.05, -0.2])  # already the way out
    out = guard_goal([0.15, 0.05], squeeze, 0.3)
    assert np.all(np.asarray(squeeze) @ out <= 1e-9)
    # closed in on every side: nothing is left of the goal (the push alone moves the robot)
    ring = 0.25 * np.column_stack(
        [np.cos(np.linspace(0, 2 * np.pi, 12, endpoint=False)), np.sin(np.linspace(0, 2 * np.pi, 12, endpoint=False))]
    )
    np.testing.assert_allclose(guard_goal([0.3, -0.1], ring, 0.3), [0.0, 0.0], atol=1e-9)


def _ir_sweep(bodies, step_deg=2.0, max_range=2.5):
    """IR returns (n, 2) of round bodies [(centre (2,), radius), ...] in a sweep of ``step_deg`` cells."""
    cells = []
    for degree in np.arange(-180.0, 180.0, step_deg):
        u = np.array([np.cos(np.radians(degree)), np.sin(np.radians(degree))])
        ranges = []
        for centre, radius in bodies:
            b = float(u @ centre)
            disc = b * b - (float(centre @ centre) - radius**2)
            if disc >= 0.0 and b > 0.0:
                ranges.append(b - np.sqrt(disc))
        if ranges and min(ranges) < max_range:
            cells.append(min(ranges) * u)
    return np.array(cells)


def test_the_guard_keeps_the_move_along_the_tangent_between_two_bodies():
    """core.interaction.guard_goal ``nearest_within``: fast_line seed 2 at 38.1 s (docs/algorithms.md C.6,
    "The survey's count"). robot_3 between a neighbour (radius 0.185 m) centred 0.47 m behind and the
    target (0.11 m in the IR plane) 0.40 m ahead, closing at 0.29 m/s (0.42 m at 38.1 s, where the
    sensor's noise brought its returns within 0.3 m; noise-free, they come within at 0.40 m). Its lattice goal points
    sideways, the only way out. Every return of the two arcs within 0.3 m forbids it, and the goal
    became 0; with only each body's nearest return the sideways move is kept, and it approaches
    neither body's centre."""
    neighbour, target = np.array([-0.46, -0.11]), np.array([0.40, 0.05])
    returns = _ir_sweep([(neighbour, 0.185), (target, 0.11)])
    goal = np.array([0.15, 0.5])
    np.testing.assert_allclose(guard_goal(goal, returns, 0.3), [0.0, 0.0], atol=1e-9)  # every return
    kept = guard_goal(goal, returns, 0.3, nearest_within=np.radians(10.0))
    assert kept[1] > 0.45
    for centre in (neighbour, target):  # within a 2-degree cell of the body's centre direction
        assert kept @ centre / np.linalg.norm(centre) <= np.linalg.norm(kept) * np.sin(np.radians(2.0))


@given(
    st.lists(st.tuples(st.floats(-0.5, 0.5), st.floats(-0.5, 0.5)), min_size=1, max_size=6),
    st.tuples(st.floats(-1.0, 1.0), st.floats(-1.0, 1.0)),
)
def test_guarded_goal_never_approaches_a_close_return_and_never_grows(points, goal):
    points = np.array(points)
    guarded = guard_goal(goal, points, 0.3)
    ranges = np.linalg.norm(points, axis=1)
    close = (ranges > 1e-12) & (ranges < 0.3)
    assert np.linalg.norm(guarded) <= np.linalg.norm(goal) + 1e-9
    if close.any():
        assert np.all(points[close] / ranges[close, None] @ guarded <= 1e-9)
    else:
        np.testing.assert_allclose(guarded, goal)


@given(
    st.lists(st.tuples(st.floats(-0.5, 0.5), st.floats(-0.5, 0.5)), min_size=1, max_size=6),
    st.tuples(st.floats(-1.0, 1.0), st.floats(-1.0, 1.0)),
    st.floats(0.01, np.pi),
)
def test_guarded_goal_never_approaches_the_nearest_return_of_any_window(points, goal, within):
    """With ``nearest_within`` the goal never approaches the nearest close return (the constraint of the
    whole body), nor any close return that no nearer one lies within ``within`` of; it never grows."""
    points = np.array(points)
    guarded = guard_goal(goal, points, 0.3, nearest_within=within)
    ranges = np.linalg.norm(points, axis=1)
    close = (ranges > 1e-12) & (ranges < 0.3)
    assert np.linalg.norm(guarded) <= np.linalg.norm(goal) + 1e-9
    if not close.any():
        np.testing.assert_allclose(guarded, goal)
        return
    units, near = points[close] / ranges[close, None], ranges[close]
    nearest = int(np.argmin(near))
    assert units[nearest] @ guarded <= 1e-9
    for k in range(len(near)):
        alone = not np.any((units @ units[k] >= np.cos(within)) & (near < near[k]))
        if alone and not np.any((units @ units[k] >= np.cos(within)) & (near == near[k]) & (np.arange(len(near)) < k)):
            assert units[k] @ guarded <= 1e-9


def test_single_neighbour_goal_holds_the_link_at_d_u():
    np.testing.assert_allclose(single_neighbour_goal([2.0, 0.0], 1.0), [1.0, 0.0])
    np.testing.assert_allclose(single_neighbour_goal([0.0, 0.5], 1.0), [0.0, -0.5])
    assert np.all(np.isfinite(single_neighbour_goal([0.0, 0.0], 1.0)))

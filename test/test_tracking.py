"""Target tracking (docs/algorithms.md C): preference, areas, choice of s1 / virtual point / s2, search."""

import numpy as np
import pytest
from hypothesis import assume, given
from hypothesis import strategies as st

from swarm_tracking.core.tracking import (
    choose_neighbours,
    gravitational_preference,
    half_disc_mask,
    retreat_blocked,
    same_target_neighbours,
    search_velocity,
    second_neighbour,
    step_aside,
    tracking_goal,
)

D_U, SB = 1.0, 2.5


def test_gravitational_preference_is_inverse_square_towards_each_target():
    targets = np.array([[2.0, 0.0], [0.0, -1.0], [3.0, 4.0]])
    forces, best = gravitational_preference(targets)
    np.testing.assert_allclose(np.linalg.norm(forces, axis=1), [1 / 4, 1.0, 1 / 25])
    np.testing.assert_allclose(forces[1], [0.0, -1.0])
    np.testing.assert_allclose(forces[2], np.array([3.0, 4.0]) / 5 / 25)
    assert best == 1  # the nearest target attracts most
    assert gravitational_preference(np.zeros((0, 2)))[1] is None
    forces, best = gravitational_preference([[0.0, 0.0]])
    assert best == 0 and not np.isnan(forces).any()


def test_half_disc_mask():
    points = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.3, 3.0], [2.0, -2.0]])
    # [3] is ahead but beyond the sensing boundary
    np.testing.assert_array_equal(half_disc_mask(points, [1.0, 0.0], SB), [True, False, False, False, False])
    np.testing.assert_array_equal(half_disc_mask(points, [2.0, 0.0], 10.0), [True, False, False, True, True])
    np.testing.assert_array_equal(half_disc_mask(points, [0.0, 1.0], 10.0), [False, False, True, True, False])
    assert not half_disc_mask(points, [0.0, 0.0], SB).any()


def test_tracking_follows_the_nearest_target_and_its_nearest_neighbour_in_a_f_max():
    targets = np.array([[0.0, 3.0], [-1.5, 0.2]])  # the second is nearer
    neighbours = np.array([[1.0, 0.2], [-0.9, -0.5], [-0.8, 0.6], [-2.0, 0.0]])
    decision = choose_neighbours(neighbours, targets, d_u=D_U, sensing_range=SB)
    assert decision.mode == "target" and decision.target_index == 1
    np.testing.assert_allclose(decision.target_position, targets[1])
    assert decision.s1_index == 2 and not decision.s1_is_virtual  # nearest with p . f > 0
    # s2 = argmin |r_s1 - r_j| + |r_j|: neighbour 1 (0.61 + 1.03) beats 0 (1.84 + 1.02) and 3 (1.34 + 2)
    assert decision.s2_index == 1
    np.testing.assert_allclose(decision.force, targets[1] / np.linalg.norm(targets[1]) ** 3)
    # B by hand: centroid of (0, s1, s2) = (-0.5667, 0.0333); n = the normal of s1s2 on r_i's side,
    # (1.1, -0.1) / 1.1045; r_ti = centroid + n / sqrt(3) = (0.0083, -0.0189)
    np.testing.assert_allclose(tracking_goal(decision, D_U), [0.00831, -0.01894], atol=1e-4)


def test_virtual_point_when_no_neighbour_faces_the_target():
    targets = np.array([[2.0, 0.0]])
    neighbours = np.array([[-0.8, 0.3], [-0.5, -0.9]])
    decision = choose_neighbours(neighbours, targets, d_u=D_U, sensing_range=SB)
    assert decision.mode == "target" and decision.s1_is_virtual and decision.s1_index is None
    np.testing.assert_allclose(decision.s1, [D_U, 0.0])  # r_v = d_v unit(f_max), d_v = d_u
    assert decision.s2_index == 0  # |r_v - r_j| + |r_j|: 1.84 + 0.85 < 1.79 + 1.03
    custom = choose_neighbours(neighbours, targets, d_u=D_U, sensing_range=SB, virtual_distance=0.5)
    np.testing.assert_allclose(custom.s1, [0.5, 0.0])
    # B with r_v as s1, by hand: centroid of (0, (1, 0), (-0.8, 0.3)) = (0.0667, 0.1); n = (-0.3, -1.8) / 1.8248;
    # r_ti = centroid + n / sqrt(3) = (-0.0282, -0.4695)
    np.testing.assert_allclose(tracking_goal(decision, D_U), [-0.02825, -0.46951], atol=1e-4)


def test_with_a_virtual_cap_the_virtual_point_does_not_pass_the_target():
    """virtual_cap (issue 10's exploration of d_v): r_v at most |g| - cap from the robot; None is the paper's
    r_v at d_v whatever the target's distance."""
    targets = np.array([[2.0, 0.0]])
    neighbours = np.array([[-0.8, 0.3]])
    paper = choose_neighbours(neighbours, targets, d_u=D_U, sensing_range=SB, virtual_distance=3.0)
    np.testing.assert_allclose(paper.s1, [3.0, 0.0])  # beyond the target
    at_target = choose_neighbours(neighbours, targets, d_u=D_U, sensing_range=SB, virtual_distance=3.0, virtual_cap=0.0)
    np.testing.assert_allclose(at_target.s1, [2.0, 0.0])
    short = choose_neighbours(neighbours, targets, d_u=D_U, sensing_range=SB, virtual_distance=3.0, virtual_cap=0.5)
    np.testing.assert_allclose(short.s1, [1.5, 0.0])
    near = choose_neighbours(neighbours, targets, d_u=D_U, sensing_range=SB, virtual_distance=1.0, virtual_cap=0.5)
    np.testing.assert_allclose(near.s1, [1.0, 0.0])  # d_v already short of the cap: unchanged
    assert at_target.s1_is_virtual and at_target.s2_index == 0


def test_lone_robot_with_a_target_heads_for_it_and_holds_d_u_from_it():
    decision = choose_neighbours(np.zeros((0, 2)), [[0.0, -3.0]], d_u=D_U, sensing_range=SB)
    assert decision.mode == "target" and decision.s1_is_virtual and decision.s2 is None
    np.testing.assert_allclose(decision.s1, [0.0, -D_U])  # r_v
    np.testing.assert_allclose(tracking_goal(decision, D_U), [0.0, -(3.0 - D_U)])
    close = choose_neighbours(np.zeros((0, 2)), [[0.5 * D_U, 0.0]], d_u=D_U, sensing_range=SB)
    np.testing.assert_allclose(tracking_goal(close, D_U), [-0.5 * D_U, 0.0])  # too close: backs off
    np.testing.assert_allclose(tracking_goal(close, D_U, target_position=[2.0 * D_U, 0.0]), [D_U, 0.0])


def test_without_target_a_h_then_nearest_then_search():
    neighbours = np.array([[-0.5, 0.1], [1.2, 0.4], [0.8, -1.5]])
    heading = choose_neighbours(neighbours, np.zeros((0, 2)), heading=(1.0, 0.0), d_u=D_U, sensing_range=SB)
    assert heading.mode == "heading" and heading.s1_index == 1 and heading.force is None
    assert heading.target_index is None and heading.s2_index in (0, 2)

    behind = np.array([[-0.5, 0.1], [-1.2, 0.4]])
    nearest = choose_neighbours(behind, [], heading=(1.0, 0.0), d_u=D_U, sensing_range=SB)
    assert nearest.mode == "nearest" and nearest.s1_index == 0 and nearest.s2_index == 1

    other_heading = choose_neighbours(behind, [], heading=(-1.0, 0.0), d_u=D_U, sensing_range=SB)
    assert other_heading.mode == "heading" and other_heading.s1_index == 0

    nobody = choose_neighbours(np.zeros((0, 2)), np.zeros((0, 2)), d_u=D_U, sensing_range=SB)
    assert nobody.mode == "search" and nobody.s1 is None and nobody.s2 is None
    assert tracking_goal(nobody, D_U) is None


def test_neighbours_outside_the_sensing_boundary_are_ignored():
    neighbours = np.array([[3.0, 0.0], [0.0, 2.0]])
    decision = choose_neighbours(neighbours, [], d_u=D_U, sensing_range=SB)
    assert decision.mode == "nearest" and decision.s1_index == 1 and decision.s2 is None
    np.testing.assert_allclose(tracking_goal(decision, D_U), [0.0, 1.0])  # hold the link at d_u
    assert choose_neighbours(neighbours, [], sensing_range=1.0).mode == "search"


def test_second_neighbour_minimises_the_path_through_it():
    neighbours = np.array([[1.0, 0.0], [0.5, 0.5], [3.0, 3.0]])
    assert second_neighbour(neighbours, neighbours[0], exclude=0) == 1
    assert second_neighbour(neighbours[:1], neighbours[0], exclude=0) is None
    assert second_neighbour(np.zeros((0, 2)), [1.0, 0.0]) is None


@given(
    theta=st.floats(-np.pi, np.pi),
    points=st.lists(st.tuples(st.floats(-2.0, 2.0), st.floats(-2.0, 2.0)), min_size=0, max_size=6),
    targets=st.lists(st.tuples(st.floats(-4.0, 4.0), st.floats(-4.0, 4.0)), min_size=0, max_size=3),
)
def test_decision_rotates_with_the_frame(theta, points, targets):
    """The choice depends on geometry only: rotating everything (heading too) rotates the decision."""
    c, s = np.cos(theta), np.sin(theta)
    rot = np.array([[c, -s], [s, c]])
    neighbours = np.array(points, dtype=float).reshape(-1, 2)
    goals = np.array(targets, dtype=float).reshape(-1, 2)
    if len(neighbours):
        neighbours = neighbours[np.linalg.norm(neighbours, axis=1) > 0.2]
    if len(goals):
        goals = goals[np.linalg.norm(goals, axis=1) > 0.2]
    # keep clear of ties and of the half-plane border, where rounding may flip a choice
    distances = np.sort(np.linalg.norm(neighbours, axis=1))
    if len(distances) > 1 and np.min(np.diff(distances)) < 1e-6:
        return
    a = choose_neighbours(neighbours, goals, heading=(1.0, 0.0), sensing_range=SB)
    for direction in (a.force, np.array([1.0, 0.0])):
        if direction is None or not len(neighbours):
            continue
        if np.min(np.abs(neighbours @ direction)) / np.linalg.norm(direction) < 1e-6:
            return
    b = choose_neighbours(neighbours @ rot.T, goals @ rot.T, heading=rot @ [1.0, 0.0], sensing_range=SB)

    def summary(decision):
        return decision.mode, decision.target_index, decision.s1_index, decision.s1_is_virtual

    assert summary(a) == summary(b)
    assert (a.s2 is None) == (b.s2 is None)
    if a.s1 is not None:
        np.testing.assert_allclose(b.s1, rot @ a.s1, atol=1e-9)
        if a.s2 is not None and b.s2 is not None:
            np.testing.assert_allclose(b.s2, rot @ a.s2, atol=1e-9)


def test_search_rotates_in_place_then_moves_along_the_heading():
    v, w = search_velocity(0.0, angular_speed=0.5)
    np.testing.assert_allclose(v, [0.0, 0.0])
    assert w == pytest.approx(0.5)
    full_turn = 2 * np.pi / 0.5
    v, w = search_velocity(full_turn - 0.01, angular_speed=0.5)
    assert w > 0 and np.allclose(v, 0.0)
    v, w = search_velocity(full_turn + 0.01, heading=(0.0, 2.0), angular_speed=0.5, forward_speed=0.3)
    np.testing.assert_allclose(v, [0.0, 0.3])
    assert w == 0.0


def interaction_params(**values):
    """local_interaction's parameters (config/robot.yaml's defaults, d_u from default.yaml) with ``values`` set."""
    from types import SimpleNamespace

    from swarm_tracking.core.config_files import node_parameter_defaults

    defaults = {name: value for name, (value, _, _) in node_parameter_defaults("local_interaction").items()}
    defaults["d_u"] = D_U
    return SimpleNamespace(**(defaults | values))


def test_only_robots_at_the_front_are_pulled_by_their_target():
    """local_interaction (choice, argued in its docstring): the target's pull goes to the robots
    with nobody in A(f_max) (s1 = r_v) or nobody at all; the others follow through the lattice."""
    from swarm_tracking.nodes.local_interaction import interaction_goal_with_avoidance

    p = interaction_params(attraction_gain=0.5, attraction_stop=0.0, standoff_path="radial", standoff=-1.0)
    target = np.array([3.0, 0.0, 0.0])
    no_obstacles = np.zeros((0, 2))
    # an equilateral triangle with real s1 and s2: a fixed point, and no pull
    follower = np.array([[D_U * 0.5, D_U * np.sqrt(3) / 2, 0.0], [D_U, 0.0, 0.0]])
    np.testing.assert_allclose(
        interaction_goal_with_avoidance(follower, target, no_obstacles, p), [0.0, 0.0], atol=1e-12
    )
    # s1 virtual (flag 1.0): the lattice goal plus the pull towards the target
    front = np.array([[D_U, 0.0, 1.0], [D_U * 0.5, D_U * np.sqrt(3) / 2, 0.0]])
    # (0, r_v, s2) is equilateral with side d_u: B's goal is r_i itself, and the pull is
    # gain * clip(3 - d_u, 0, 1) = 0.5 m towards the target (attraction_stop 0 = d_u)
    goal = interaction_goal_with_avoidance(front, target, no_obstacles, p)
    np.testing.assert_allclose(goal, [0.5, 0.0], atol=1e-12)
    # front_goal 'target': s2 left out, the lone robot's goal (d_u short of the target) plus the pull
    p.front_goal = "target"
    np.testing.assert_allclose(interaction_goal_with_avoidance(front, target, no_obstacles, p), [2.5, 0.0], atol=1e-12)
    np.testing.assert_allclose(
        interaction_goal_with_avoidance(follower, target, no_obstacles, p), [0.0, 0.0], atol=1e-12
    )
    p.front_goal = "triangle"
    p.attraction_robots = "all"
    assert interaction_goal_with_avoidance(follower, target, no_obstacles, p)[0] == pytest.approx(0.5)


def test_a_front_robot_with_front_goal_target_heads_for_its_target_whatever_its_s2():
    """core.tracking.tracking_goal, ``front_goal`` (docs/algorithms.md C.5, "The front robot's tension"):
    'triangle' (the paper's) gives a front robot (s1 = r_v) B's goal with r_v and s2; 'target' leaves s2
    out and gives the lone robot's goal, d_u short of the target on the line to it. A robot whose s1 is
    real keeps B's goal either way, and an unknown choice names itself."""
    from swarm_tracking.core.interaction import interaction_goal
    from swarm_tracking.core.tracking import TrackingDecision, tracking_goal

    target = np.array([2.4, 1.8])  # 3 m off
    r_v = target / np.linalg.norm(target) * D_U
    rng = np.random.default_rng(11)
    for s2 in rng.uniform(-2.0, 2.0, (50, 2)):
        front = TrackingDecision("target", 0, target, None, r_v, None, True, s2, 1)
        np.testing.assert_allclose(tracking_goal(front, D_U, target), interaction_goal(r_v, s2, D_U))
        lone_goal = tracking_goal(front, D_U, target, front_goal="target")
        np.testing.assert_allclose(lone_goal, target / 3.0 * (3.0 - D_U), atol=1e-12)
        s1 = rng.uniform(-2.0, 2.0, 2)
        follower = TrackingDecision("target", 0, target, None, s1, 0, False, s2, 1)
        for choice in ("triangle", "target"):
            np.testing.assert_allclose(
                tracking_goal(follower, D_U, target, front_goal=choice), interaction_goal(s1, s2, D_U)
            )
    with pytest.raises(ValueError, match="front_goal"):
        tracking_goal(front, D_U, target, front_goal="ahead")


def lattice_choice_flips(rotation: float, tie_tolerance: float, rng, trials: int = 8) -> bool:
    angles = rotation + np.arange(6) * np.pi / 3
    ring = D_U * np.c_[np.cos(angles), np.sin(angles)]
    chosen = set()
    for _ in range(trials):
        noisy = ring + rng.normal(0.0, 0.005, ring.shape)  # the IR's range noise
        decision = choose_neighbours(
            noisy, np.zeros((0, 2)), heading=(1.0, 0.0), d_u=D_U, sensing_range=SB, tie_tolerance=tie_tolerance
        )
        chosen.add((decision.s1_index, decision.s2_index))
    return len(chosen) > 1


def test_lattice_ties_are_broken_the_same_way_under_sensor_noise():
    """In a lattice the six neighbours are all at d_u: with a tie tolerance above the noise the
    choice of s1 and s2 does not follow the noise (memoryless, no identifiers), except within
    the noise of the boundaries between two choices; the plain argmin flips almost everywhere."""
    rng = np.random.default_rng(7)
    rotations = np.radians(np.arange(0.0, 60.0, 0.5))
    flips = np.array([lattice_choice_flips(r, 0.05, rng) for r in rotations])
    plain = np.array([lattice_choice_flips(r, 0.0, rng) for r in rotations])
    assert not flips[0] and not flips[60]  # a neighbour straight ahead; two mirror images about h
    assert flips.mean() <= 0.10, np.degrees(rotations[flips])
    assert plain.mean() >= 0.5


def test_standoff_keeps_every_goal_off_the_target():
    """core.tracking.keep_standoff: a goal inside robot radius + target radius + standoff of the
    target moves radially onto that rim; a goal outside stays; a goal on the target moves towards the robot."""
    from swarm_tracking.core.tracking import keep_standoff

    rim = 0.185 + 0.15 + 0.05
    target = np.array([1.0, 0.5])
    rng = np.random.default_rng(4)
    for goal in target + rng.uniform(-1.0, 1.0, (200, 2)):
        kept = keep_standoff(goal, target, rim)
        assert np.linalg.norm(kept - target) >= rim - 1e-12
        if np.linalg.norm(goal - target) >= rim:
            np.testing.assert_array_equal(kept, goal)
        else:  # radially: the same direction from the target
            offset, moved = goal - target, kept - target
            assert offset @ moved == pytest.approx(np.linalg.norm(offset) * rim)
    on_target = keep_standoff(target, target, rim)
    np.testing.assert_allclose(on_target, target - target / np.linalg.norm(target) * rim)


def _segment_distance(point: np.ndarray, end: np.ndarray) -> float:
    """Distance from ``point`` to the segment from the origin to ``end``."""
    along = float(np.clip(point @ end / max(end @ end, 1e-300), 0.0, 1.0))
    return float(np.linalg.norm(point - along * end))


@given(
    goal=st.tuples(st.floats(-3.0, 3.0), st.floats(-3.0, 3.0)),
    target=st.tuples(st.floats(-2.5, 2.5), st.floats(-2.5, 2.5)),
)
def test_the_tangent_standoff_never_sends_a_robot_through_its_target(goal, target):
    """keep_standoff(path='tangent'), the robot at the origin outside the disc: the straight move to
    the returned goal stays clear of the disc (to rounding), keeps the goal's length and its side of
    the line to the target, and a move that was clear is unchanged."""
    from swarm_tracking.core.tracking import keep_standoff

    rim = 0.185 + 0.15 + 0.05
    goal, target = np.array(goal), np.array(target)
    assume(np.linalg.norm(target) > rim * 1.001 and np.linalg.norm(goal) > 1e-6)
    kept = keep_standoff(goal, target, rim, path="tangent")
    assert _segment_distance(target, kept) >= rim - 1e-9
    assert np.linalg.norm(kept) == pytest.approx(np.linalg.norm(goal))
    if _segment_distance(target, goal) >= rim:
        np.testing.assert_array_equal(kept, goal)
    else:
        cross = lambda a, b: a[0] * b[1] - a[1] * b[0]  # noqa: E731
        assert cross(target, kept) * cross(target, goal) >= 0.0  # the goal's side (left when on the line)
        assert cross(target, kept) != 0.0


def test_the_radial_standoff_can_send_a_robot_through_its_target_and_the_tangent_one_goes_round():
    """The case that made the tangent rule (docs/algorithms.md C.5, "The standoff's path"): a goal
    just past the target's centre is moved radially onto the rim's far side, and the straight move
    there crosses the target (contact at 0.335 m); the tangent rule turns it aside, to the goal's
    side. A robot already inside the disc gets the radial rule from both."""
    from swarm_tracking.core.tracking import keep_standoff

    rim = 0.185 + 0.15 + 0.05
    target, goal = np.array([0.52, 0.0]), np.array([0.73, 0.23])  # seed 4, 45.45 s, robot_0's frame
    radial = keep_standoff(goal, target, rim)
    assert np.linalg.norm(radial - target) == pytest.approx(rim) and _segment_distance(target, radial) < 0.335
    tangent = keep_standoff(goal, target, rim, path="tangent")
    assert _segment_distance(target, tangent) == pytest.approx(rim) and tangent[1] > 0.0
    close = np.array([0.3, 0.1])  # the robot already inside the disc: the radial rule for both
    np.testing.assert_array_equal(keep_standoff(goal, close, rim, path="tangent"), keep_standoff(goal, close, rim))
    with pytest.raises(ValueError, match="path"):
        keep_standoff(goal, target, rim, path="around")


def test_the_pull_and_the_lattice_never_ask_for_a_goal_inside_the_standoff():
    """local_interaction with the default standoff: a lone robot pulled towards a target 0.5 m
    ahead is not sent closer than 0.385 m to its centre (contact is at 0.335 m); standoff < 0 (off) does."""
    from swarm_tracking.nodes.local_interaction import interaction_goal_with_avoidance

    p = interaction_params(
        attraction_gain=0.5, attraction_stop=0.01, attraction_robots="all", standoff_path="radial", safety_distance=0.0
    )
    target = np.array([0.5, 0.0, 0.0])
    neighbours = np.zeros((0, 3))  # alone: the pull alone puts the goal 0.255 m from the target's centre
    goal = interaction_goal_with_avoidance(neighbours, target, np.zeros((0, 2)), p)
    assert np.linalg.norm(goal - target[:2]) >= 0.385 - 1e-9
    p.standoff = -1.0
    unguarded = interaction_goal_with_avoidance(neighbours, target, np.zeros((0, 2)), p)
    assert np.linalg.norm(unguarded - target[:2]) < 0.385


def test_the_guard_lets_the_push_move_a_robot_off_a_target_it_does_not_follow():
    """local_interaction's guard_distance (core.interaction.guard_goal; docs/algorithms.md C.5 "The guard").

    The inputs are robot_0's at 24.3 s of two targets crossing head on (docs C.5; every third close IR
    return): it follows the target ahead, 0.42 m off, and the other closes in on its right, outside the
    camera. Without the guard its goal plus the push still approaches that target, and the target
    ran into it; with the guard the move leaves it."""
    from swarm_tracking.nodes.local_interaction import interaction_goal_with_avoidance

    p = interaction_params()
    neighbours = np.array([[0.896, 0.631, 0.0], [-0.065, 0.803, 0.0]])
    followed = np.array([0.417, 0.002, 0.0])
    other = np.array([[-0.14, -0.264], [-0.101, -0.251], [-0.068, -0.239], [-0.043, -0.241], [-0.018, -0.25]])
    own = np.array([[0.364, -0.091], [0.313, -0.044], [0.317, -0.011], [0.309, 0.022], [0.322, 0.057]])
    returns = np.vstack([other, own])
    guarded = interaction_goal_with_avoidance(neighbours, followed, returns, p)
    assert np.all(other @ guarded < 0.0)
    p.guard_distance = 0.0
    unguarded = interaction_goal_with_avoidance(neighbours, followed, returns, p)
    assert np.all(other @ unguarded > 0.0)


def test_with_split_targets_a_robot_ties_itself_only_to_neighbours_of_its_own_target():
    """core.tracking split_targets: two targets 4 m apart; this robot is nearer the one at +x. Its
    nearest neighbour (behind it, nearer the other target) is no s1 / s2 candidate with the split;
    without it (the paper's C.2-C.4) it is taken as s2."""
    targets = np.array([[1.5, 0.0], [-2.5, 0.0]])
    neighbours = np.array([[-0.9, 0.2], [0.3, 1.0]])  # 0: the other target's; 1: this target's
    half = {"ahead_rule": "half_plane"}  # the paper's A(f_max), so the split alone is tested
    paper = choose_neighbours(neighbours, targets, d_u=D_U, sensing_range=SB, **half)
    split = choose_neighbours(neighbours, targets, d_u=D_U, sensing_range=SB, split_targets=True, **half)
    assert paper.target_index == split.target_index == 0
    assert 0 in (paper.s1_index, paper.s2_index)
    assert split.s1_index != 0 and split.s2_index != 0 and 1 in (split.s1_index, split.s2_index)
    one = choose_neighbours(neighbours, targets[:1], d_u=D_U, sensing_range=SB, split_targets=True, **half)
    assert 0 in (one.s1_index, one.s2_index)  # one target in view: every neighbour counts


def test_with_a_split_margin_a_neighbour_far_beyond_this_robot_is_dropped_with_one_target_in_view():
    """core.tracking split_margin: only the followed target in view (+x, 1.5 m). A neighbour 1.6 m behind
    this robot (3.1 m from the target, 1.6 m farther than this robot) is s2 without the margin, since
    with one target in view the split cannot judge it; with a margin of 1.2 m it is bound elsewhere and
    this robot keeps only its lattice neighbour ahead."""
    target = np.array([[1.5, 0.0]])
    neighbours = np.array([[-1.6, 0.3], [0.3, 1.0]])  # 0: far behind, bound elsewhere; 1: this target's
    kw = {"d_u": D_U, "sensing_range": SB, "split_targets": True, "ahead_rule": "half_plane"}
    plain = choose_neighbours(neighbours, target, **kw)
    margin = choose_neighbours(neighbours, target, split_margin=1.2, **kw)
    assert (plain.s1_index, plain.s2_index) == (1, 0)
    assert (margin.s1_index, margin.s2_index) == (1, None)
    # the paper's rule (no split) ignores the margin
    paper = choose_neighbours(neighbours, target, **{**kw, "split_targets": False}, split_margin=1.2)
    assert (paper.s1_index, paper.s2_index) == (1, 0)


@given(
    st.lists(st.tuples(st.floats(-2.5, 2.5), st.floats(-2.5, 2.5)), min_size=1, max_size=8),
    st.tuples(st.floats(-4.0, 4.0), st.floats(-4.0, 4.0)),
    st.floats(0.0, 3.0),
)
def test_a_split_margin_never_drops_a_neighbour_nearer_than_the_margin(points, target, margin):
    """Triangle inequality: a neighbour at |p| <= margin is at most |p| farther from the target than this
    robot, so the margin keeps every neighbour the 1/d^2 rule gives this target within that distance
    (every lattice link, for a margin above d_u); those it drops are farther than it, and farther
    from the target by more than it."""
    neighbours, targets = np.array(points), np.array([target])
    kept = same_target_neighbours(neighbours, targets, 0, farther_margin=margin)
    distance = np.linalg.norm(neighbours, axis=1)
    assert kept[distance <= margin - 1e-9].all()  # 1e-9: round-off of a collinear neighbour
    dropped = ~kept
    beyond = np.linalg.norm(neighbours - targets[0], axis=1) - np.linalg.norm(targets[0])
    assert (beyond[dropped] > margin).all() and (distance[dropped] > margin).all()
    np.testing.assert_array_equal(same_target_neighbours(neighbours, targets, 0), np.ones(len(points), bool))


def test_with_ahead_rule_nearer_target_the_robot_nearest_its_target_is_the_front_one():
    """core.tracking ahead_rule: two robots side by side 1.3-1.4 m behind a target. With the paper's half
    disc each has the other in A(f_max) and takes it as s1, so neither has r_v; with 'nearer_target'
    only the farther one does (its neighbour is nearer the target), and the nearer one's s1 is r_v."""
    target = np.array([1.3, 0.0])
    beside = np.array([[0.3, 0.98]])  # the other robot, 1.39 m from the target: farther than this one
    kw = {"d_u": D_U, "sensing_range": SB, "tie_tolerance": 0.05}
    paper = choose_neighbours(beside, target[None], ahead_rule="half_plane", **kw)
    near = choose_neighbours(beside, target[None], ahead_rule="nearer_target", **kw)
    assert paper.s1_index == 0 and not paper.s1_is_virtual
    assert near.s1_is_virtual and near.s2_index == 0
    np.testing.assert_allclose(near.s1, [D_U, 0.0])
    # seen from the other robot (at the origin now), this one is nearer the target: its s1
    other_target = target - beside[0]
    other = choose_neighbours(-beside, other_target[None], ahead_rule="nearer_target", **kw)
    assert other.s1_index == 0 and not other.s1_is_virtual
    # within tie_tolerance of each other both count as front
    tied = choose_neighbours(np.array([[0.0, 1.0]]), np.array([[1.0, 0.5]]), ahead_rule="nearer_target", **kw)
    assert tied.s1_is_virtual
    with pytest.raises(ValueError, match="ahead_rule"):
        choose_neighbours(beside, target[None], ahead_rule="ahead", **kw)


def test_with_mutual_s1_nearer_virtual_the_nearer_of_a_mutual_pair_takes_the_virtual_point():
    """core.tracking mutual_rule: two robots side by side behind a target, each in the other's half disc
    (the mutual-s1 stall of docs/algorithms.md C.2). 'keep' (the paper) leaves both on each other;
    'nearer_virtual' gives r_v to the one nearer the target only, 'both_virtual' to both. A third robot
    between the neighbour and the target is the neighbour's s1, so there is no mutual pair to break."""
    target = np.array([1.3, 0.0])
    beside = np.array([[0.3, 0.98]])  # 1.39 m from the target: farther than this robot (1.3 m)
    kw = {"d_u": D_U, "sensing_range": SB, "tie_tolerance": 0.05}
    paper = choose_neighbours(beside, target[None], mutual_rule="keep", **kw)
    assert paper.s1_index == 0 and not paper.s1_is_virtual
    near = choose_neighbours(beside, target[None], mutual_rule="nearer_virtual", **kw)
    assert near.s1_is_virtual and near.s2_index == 0
    np.testing.assert_allclose(near.s1, [D_U, 0.0])
    # the other robot's view (it at the origin): its s1 (this robot) is nearer the target, so it keeps it
    other_target = target - beside[0]
    other = choose_neighbours(-beside, other_target[None], mutual_rule="nearer_virtual", **kw)
    assert other.s1_index == 0 and not other.s1_is_virtual
    both = choose_neighbours(-beside, other_target[None], mutual_rule="both_virtual", **kw)
    assert both.s1_is_virtual
    # a robot ahead of the neighbour, nearer to it than this one: the neighbour's s1 is that robot
    crowd = np.array([[0.3, 0.98], [1.0, 1.2]])
    busy = choose_neighbours(crowd, target[None], mutual_rule="both_virtual", **kw)
    assert not busy.s1_is_virtual
    # this robot behind its s1 (outside the neighbour's half disc towards the target): no stall
    ahead = choose_neighbours(np.array([[0.8, 0.2]]), target[None], mutual_rule="both_virtual", **kw)
    assert ahead.s1_index == 0 and not ahead.s1_is_virtual
    with pytest.raises(ValueError, match="mutual_rule"):
        choose_neighbours(beside, target[None], mutual_rule="swap", **kw)


def _wall_returns(x: float, step_deg: float = 2.0, max_range: float = 2.5) -> np.ndarray:
    """IR returns (n, 2) of a flat wall x = ``x`` < 0 behind the robot, one per ``step_deg`` cell."""
    cells = []
    for degree in np.arange(-180.0, 180.0, step_deg):
        u = np.array([np.cos(np.radians(degree)), np.sin(np.radians(degree))])
        if u[0] < -1e-9 and x / u[0] < max_range:
            cells.append(x / u[0] * u)
    return np.array(cells)


def test_a_robot_a_wall_stops_from_retreating_steps_out_of_its_targets_path():
    """local_interaction's step_aside_horizon (core.tracking.step_aside, retreat_blocked; docs/algorithms.md
    C.6 "The survey's count"): fast_line seed 2 at 39.3 s with ``survey_turn: odometry``. robot_4 has the
    left wall 0.3 m behind its centre; its target, 0.57 m ahead, comes at it at (-0.26, -0.13) m/s. Its
    lattice goal points at the wall, so the guard leaves nothing of it and the robot stayed in the
    target's path until they touched. Stepping aside, it leaves the path on its own side (+y, the target
    drifts to -y); with nothing behind it the feed-forward's retreat is enough and nothing changes."""
    from swarm_tracking.nodes.local_interaction import interaction_goal_with_avoidance

    p = interaction_params()
    neighbours = np.array([[0.49, -0.57, 0.0], [0.54, 0.61, 0.0]])
    target, velocity = np.array([0.57, 0.0, 0.0]), np.array([-0.26, -0.13])
    wall = _wall_returns(-0.3)
    aside = interaction_goal_with_avoidance(neighbours, target, wall, p, velocity)
    stays = interaction_goal_with_avoidance(neighbours, target, wall, p, None)
    assert aside[1] - stays[1] > 0.1
    p.step_aside_horizon = 0.0
    np.testing.assert_allclose(interaction_goal_with_avoidance(neighbours, target, wall, p, velocity), stays)
    p = interaction_params()
    open_floor = np.zeros((0, 2))
    np.testing.assert_allclose(
        interaction_goal_with_avoidance(neighbours, target, open_floor, p, velocity),
        interaction_goal_with_avoidance(neighbours, target, open_floor, p, None),
    )


@given(
    st.tuples(st.floats(-2.0, 2.0), st.floats(-2.0, 2.0)),
    st.tuples(st.floats(-1.0, 1.0), st.floats(-1.0, 1.0)),
    st.floats(0.1, 3.0),
)
def test_stepping_aside_ends_on_the_edge_of_the_targets_path(position, velocity, horizon):
    """core.tracking.step_aside: either nothing, or the robot moved sideways (perpendicular to the target's
    velocity) exactly to the clearance from its path, and only for a target coming at it within the horizon."""
    p, v = np.array(position), np.array(velocity)
    assume(np.linalg.norm(v) > 1e-3 and np.linalg.norm(p) > 1e-3)
    clearance = 0.385
    offset = step_aside(p, v, clearance, horizon)
    v_hat = v / np.linalg.norm(v)
    along = float(-p @ v_hat)
    lateral = -p - along * v_hat
    if not np.any(offset):
        assert along <= 0.0 or along > np.linalg.norm(v) * horizon + clearance or np.linalg.norm(lateral) >= clearance
        return
    assert 0.0 < along <= np.linalg.norm(v) * horizon + clearance
    assert abs(offset @ v_hat) < 1e-9
    moved = -p + offset
    np.testing.assert_allclose(np.linalg.norm(moved - (moved @ v_hat) * v_hat), clearance, rtol=1e-9)
    assert not np.any(step_aside(p, -v, clearance, horizon)) or float(p @ v_hat) > 0.0  # moving away: nothing
    assert not np.any(step_aside(p, v, clearance, 0.0))


def test_only_a_close_return_the_way_of_the_retreat_blocks_it():
    """core.tracking.retreat_blocked: within the distance and the 60-degree cone of the direction only."""
    assert retreat_blocked([[-0.3, 0.0]], [-1.0, 0.0], 0.5)
    assert retreat_blocked([[-0.3, 0.45]], [-1.0, 0.0], 0.6)  # 56 degrees off
    assert not retreat_blocked([[-0.3, 0.6]], [-1.0, 0.0], 0.7)  # 63 degrees off
    assert not retreat_blocked([[-0.6, 0.0]], [-1.0, 0.0], 0.5)  # too far
    assert not retreat_blocked([[0.3, 0.0]], [-1.0, 0.0], 0.5)  # ahead
    assert not retreat_blocked([[-0.3, 0.0]], [0.0, 0.0], 0.5)  # no direction
    assert not retreat_blocked(np.zeros((0, 2)), [-1.0, 0.0], 0.5)
    assert not retreat_blocked([[0.0, 0.0]], [-1.0, 0.0], 0.5)  # no return

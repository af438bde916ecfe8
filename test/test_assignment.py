"""Target assignment (docs/algorithms.md C.6): nearest pairs, the target memory, the tracker's and the
estimator's use of the assigned target."""

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from swarm_tracking.core.ekf import EkfNoise, TargetTrackingEkf
from swarm_tracking.core.estimator_tick import EstimatorTick
from swarm_tracking.core.omni import OmniGeometry
from swarm_tracking.core.tracking import (
    TargetAssignment,
    TargetMemory,
    choose_neighbours,
    nearest_pair_assignment,
    target_assignment,
)

RED, BLUE = 7.0, 8.0  # class ids
TICK_NS = 50_000_000


def test_nearest_pairs_are_matched_first():
    # robot 1 is nearest to target 0 (1.0), so robot 0 gets target 1 although target 0 is nearer to it
    distance = np.array([[1.5, 3.0], [1.0, 2.5], [4.0, 4.0]])
    np.testing.assert_array_equal(nearest_pair_assignment(distance), [1, 0, -1])
    np.testing.assert_array_equal(nearest_pair_assignment(np.array([[2.0, 2.0]])), [0])  # tie: lower target
    np.testing.assert_array_equal(nearest_pair_assignment(np.array([[2.0], [2.0]])), [0, -1])  # lower robot
    assert nearest_pair_assignment(np.zeros((0, 2))).shape == (0,)
    np.testing.assert_array_equal(nearest_pair_assignment(np.zeros((2, 0))), [-1, -1])


@given(
    st.integers(1, 7).flatmap(
        lambda n: st.integers(1, 4).flatmap(
            lambda m: st.lists(st.floats(0.0, 10.0), min_size=n * m, max_size=n * m).map(
                lambda v: np.array(v).reshape(n, m)
            )
        )
    )
)
def test_the_assignment_is_one_to_one_and_no_unmatched_pair_is_closer_than_a_match(distance):
    n, m = distance.shape
    assigned = nearest_pair_assignment(distance)
    matched = assigned[assigned >= 0]
    assert len(matched) == min(n, m) and len(set(matched.tolist())) == len(matched)
    # greedy: a robot left without a target, or a target left without a robot, was never closer to an
    # unmatched partner than that partner's own match
    for r in range(n):
        for k in range(m):
            if assigned[r] != k and (assigned[r] < 0 or k not in matched):
                own = distance[r, assigned[r]] if assigned[r] >= 0 else math.inf
                partner = np.nonzero(assigned == k)[0]
                theirs = distance[partner[0], k] if len(partner) else math.inf
                assert distance[r, k] >= min(own, theirs)


def test_memory_carries_a_still_target_through_a_turn_and_a_move_then_forgets_it():
    memory = TargetMemory(memory_s=1.0)
    memory.update(np.array([[2.0, 0.0, RED]]), None, 0.0)
    dt, wz = 0.05, 0.5
    for _ in range(10):  # turning left on the spot for 0.5 s: the target's bearing goes right by 0.25 rad
        memory.update(np.zeros((0, 3)), (0.0, 0.0, wz), dt)
    positions, classes = memory.known()
    np.testing.assert_allclose(positions[0], 2.0 * np.array([math.cos(-0.25), math.sin(-0.25)]), atol=1e-12)
    assert classes.tolist() == [RED]
    p = positions[0].copy()
    for _ in range(5):  # straight ahead at 0.2 m/s for 0.25 s: 0.05 m nearer along x
        memory.update(np.zeros((0, 3)), (0.2, 0.0, 0.0), dt)
    np.testing.assert_allclose(memory.position(RED), p - (0.05, 0.0), atol=1e-12)
    for _ in range(4):  # 0.95 s unseen: still kept; 1.0 s + a tick: forgotten
        memory.update(np.zeros((0, 3)), None, dt)
    assert memory.position(RED) is not None
    memory.update(np.zeros((0, 3)), None, 0.1)
    assert memory.position(RED) is None and memory.known()[0].shape == (0, 2)


def test_a_target_seen_again_replaces_its_memory():
    memory = TargetMemory(memory_s=5.0)
    memory.update(np.array([[2.0, 0.0, RED], [0.0, 3.0, BLUE]]), None, 0.0)
    memory.update(np.array([[1.0, 1.0, RED]]), (0.3, 0.0, 0.0), 0.05)
    np.testing.assert_allclose(memory.position(RED), [1.0, 1.0])
    np.testing.assert_allclose(memory.position(BLUE), [-0.015, 3.0])


def test_a_robot_whose_neighbour_is_nearer_the_nearer_target_follows_the_other():
    """Default seed 9's trap: red and blue in one view, blue nearer to everybody; the neighbour nearest blue
    keeps blue and this robot, nearest red of the rest, takes red (the paper's 1/d^2 would take blue)."""
    targets = np.array([[2.0, 0.5, BLUE], [4.0, -1.0, RED]])
    neighbours = np.array([[1.0, 0.8], [-0.9, 0.1]])
    assignment = TargetAssignment(memory_s=5.0)
    rows, followed = assignment.step(0, targets, neighbours)
    assert followed == 1 and rows.shape == (2, 3) and assignment.current == RED
    decision = choose_neighbours(neighbours, rows[:, :2], d_u=1.0, sensing_range=2.5, followed_index=followed)
    assert decision.target_index == 1
    assert choose_neighbours(neighbours, rows[:, :2], d_u=1.0, sensing_range=2.5).target_index == 0


def test_the_assigned_target_out_of_view_is_followed_where_it_is_remembered():
    assignment = TargetAssignment(memory_s=5.0)
    assignment.step(0, np.array([[2.0, 0.5, BLUE], [4.0, -1.0, RED]]), np.array([[1.0, 0.8]]))
    # the robot turned left at 1 rad/s for a tick and red left the view; blue is still in it
    assignment.record_twist((0, 0, 1.0))
    rows, followed = assignment.step(TICK_NS, np.array([[2.0, 0.3, BLUE]]), np.array([[1.0, 0.7]]))
    assert followed == 1 and rows[1, 2] == RED
    c, s = math.cos(-0.05), math.sin(-0.05)
    np.testing.assert_allclose(rows[1, :2], [4.0 * c + 1.0 * s, 4.0 * s - 1.0 * c], atol=1e-12)


def test_a_robot_given_no_target_is_left_to_the_preference():
    # two robots nearer each target than this one
    neighbours = np.array([[2.0, 0.0], [0.0, 2.0]])
    rows, followed = TargetAssignment(5.0).step(0, np.array([[2.5, 0.0, RED], [0.0, 2.5, BLUE]]), neighbours)
    assert followed is None and rows.shape == (2, 3)


def test_hysteresis_keeps_the_target_against_a_neighbour_slightly_nearer():
    targets = np.array([[2.0, 0.0, RED]])
    far = np.array([[-1.0, 0.0]])  # 3 m from red: this robot, 2 m, is given it
    for nearer, kept in ((np.array([[0.2, 0.0]]), True), (np.array([[0.5, 0.0]]), False)):  # 0.2 / 0.5 m nearer
        sticky, plain = TargetAssignment(5.0, hysteresis=0.3), TargetAssignment(5.0)
        for a in (sticky, plain):
            assert a.step(0, targets, far)[1] == 0
        assert plain.step(TICK_NS, targets, nearer)[1] is None
        assert (sticky.step(TICK_NS, targets, nearer)[1] == 0) is kept


def test_followed_leads_beyond_makes_a_far_assigned_robot_a_front_robot():
    targets = np.array([[3.0, 0.0]])
    neighbours = np.array([[0.9, 0.2], [0.2, -0.9]])  # the first is ahead, in A(f_max)
    kw = {"d_u": 1.0, "sensing_range": 2.5, "followed_index": 0}
    assert choose_neighbours(neighbours, targets, **kw).s1_index == 0
    lead = choose_neighbours(neighbours, targets, followed_leads_beyond=1.2, **kw)
    assert lead.s1_is_virtual and lead.s2 is not None
    near = choose_neighbours(neighbours, np.array([[1.1, 0.0]]), followed_leads_beyond=1.2, **kw)
    assert not near.s1_is_virtual  # within the distance: the paper's s1 again


def test_the_estimator_filters_the_assigned_target_and_none_out_of_view():
    def fresh():
        return TargetTrackingEkf(OmniGeometry(0.05, 0.2), EkfNoise())

    targets = np.array([[2.0, 0.5, BLUE, 0.0], [4.0, -1.0, RED, 0.0]])
    plain, assigned, out_of_view = fresh(), fresh(), fresh()
    EstimatorTick().step([plain], 0, np.zeros(3), targets)
    EstimatorTick().step([assigned], 0, np.zeros(3), targets, followed=1)
    EstimatorTick().step([out_of_view], 0, np.zeros(3), targets, followed=2)
    np.testing.assert_allclose(plain.target_in_robot_frame()[0][:2], [2.0, 0.5], atol=1e-9)
    np.testing.assert_allclose(assigned.target_in_robot_frame()[0][:2], [4.0, -1.0], atol=1e-9)
    assert not out_of_view.has_target


def test_target_choice_names_its_choices():
    assert target_assignment("preference", 5.0, 0.3) is None
    assert isinstance(target_assignment("assignment", 5.0, 0.3), TargetAssignment)
    with pytest.raises(ValueError, match="target_choice"):
        target_assignment("nearest", 5.0, 0.3)


def test_a_sighting_too_far_to_be_true_is_not_remembered_but_a_nearer_one_is():
    """three_targets seed 4: a ball 0.92 m away at the edge of the view, cut by the border, measured 6.2 m."""
    memory = TargetMemory(memory_s=5.0)
    memory.update(np.array([[0.72, -0.57, RED]]), None, 0.0)
    memory.update(np.array([[4.49, -4.27, RED]]), None, 0.05)
    np.testing.assert_allclose(memory.position(RED), [0.72, -0.57])
    memory.update(np.array([[1.2, -0.6, RED]]), None, 0.05)  # 0.49 m farther after 0.1 s: possible
    np.testing.assert_allclose(memory.position(RED), [1.2, -0.6])
    memory.update(np.array([[0.3, 0.1, RED]]), None, 0.05)  # nearer: always taken
    np.testing.assert_allclose(memory.position(RED), [0.3, 0.1])
    # the follower is handed the remembered position, not the sighting
    assignment = TargetAssignment(5.0)
    assignment.step(0, np.array([[0.72, -0.57, RED]]), None)
    rows, followed = assignment.step(TICK_NS, np.array([[4.49, -4.27, RED]]), None)
    np.testing.assert_allclose(rows[followed, :2], [0.72, -0.57])


def test_any_finite_class_id_is_remembered_and_followed():
    """The class id travels as a float (position.z); test_fuzz_nodes sent 1e30, which no C long holds."""
    rows, followed = TargetAssignment(5.0).step(0, np.array([[2.0, 0.0, 1e30], [3.0, 0.0, -7.5]]), None)
    assert followed == 0 and rows[followed, 2] == 1e30

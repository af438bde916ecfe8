"""Partly occluded targets (issue 10; docs/algorithms.md A.5 "Occlusion", E "Occluded measurements"):
the observation function flags a target a nearer neighbour partly hides, and the estimator does not take
such a measurement's gate miss for a lost track (``occluded_measurement``)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from swarm_tracking.core.ekf import TargetTrackingEkf, range_bearing
from swarm_tracking.core.estimator_tick import EstimatorTick
from swarm_tracking.core.observation import ObservationParams, partly_occluded
from swarm_tracking.core.scene import Scene
from swarm_tracking.core.sensors import ir_sweep
from swarm_tracking.nodes.observation import observe_scan
from swarm_tracking.ros import convert, parse

pytestmark = [pytest.mark.unit]

RHO, TARGET_R = 0.185, 0.11  # config/default.yaml robot.radius; a 0.15 m ball cut at the IR plane
TICK = 0.05


def _cone_hits_disc(target, centre, radius, rays=2001) -> bool:
    """Brute force: does any ray from the origin through the target's disc also cross the neighbour's disc?"""
    d_t = math.hypot(*target)
    half = math.asin(min(1.0, TARGET_R / d_t))
    b = math.atan2(target[1], target[0])
    angles = b + np.linspace(-half, half, rays)
    directions = np.column_stack([np.cos(angles), np.sin(angles)])
    along = directions @ np.asarray(centre)
    lateral_sq = float(np.dot(centre, centre)) - along**2
    return bool(np.any((along > 0.0) & (lateral_sq <= radius**2)))


@settings(max_examples=100, deadline=None)
@given(
    d_t=st.floats(0.8, 2.5),
    b_t=st.floats(-math.pi, math.pi),
    front=st.floats(0.0, 1.0),
    lateral=st.floats(-0.8, 0.8),
)
def test_a_nearer_neighbour_disc_across_the_line_of_sight_flags_one_clear_of_it_does_not(d_t, b_t, front, lateral):
    """Against ray casting: flagged exactly when some ray of the target's disc crosses the neighbour's disc
    (a neighbour clearly in front: its centre at least rho + r_t nearer along the line of sight)."""
    along = 0.4 + front * (d_t - RHO - TARGET_R - 0.4)
    u = np.array([math.cos(b_t), math.sin(b_t)])
    n = np.array([-u[1], u[0]])
    centre = along * u + lateral * n
    target = d_t * u
    assume(math.hypot(*centre) > RHO + 0.05)  # not inside the robot itself
    hit = _cone_hits_disc(target, centre, RHO)
    # away from the tangency, where the sampled rays and the closed form may disagree by a ray
    assume(_cone_hits_disc(target, centre, RHO + 0.01) == hit == _cone_hits_disc(target, centre, RHO - 0.01))
    flagged = partly_occluded(target[None], centre[None], RHO, TARGET_R)
    assert flagged.tolist() == [hit]
    if abs(lateral) < RHO:  # the disc crosses the line to the target's centre: always flagged
        assert flagged[0]


@given(d_t=st.floats(0.8, 2.0), b_t=st.floats(-math.pi, math.pi), behind=st.floats(0.2, 1.5))
def test_a_neighbour_behind_the_target_or_on_another_bearing_does_not_flag(d_t, b_t, behind):
    u = np.array([math.cos(b_t), math.sin(b_t)])
    target = d_t * u
    beyond = (d_t + behind) * u  # on the bearing but farther: the target hides it, not the other way round
    abeam = 1.0 * np.array([math.cos(b_t + math.pi / 2), math.sin(b_t + math.pi / 2)])
    assert partly_occluded(target[None], np.array([beyond, abeam]), RHO, TARGET_R).tolist() == [False]
    assert partly_occluded(target[None], np.zeros((0, 2)), RHO, TARGET_R).tolist() == [False]


def test_the_margin_widens_the_neighbour_disc():
    target = np.array([[2.0, 0.0]])
    neighbour = np.array([[1.0, 0.3]])  # its disc clears the target's cone by ~0.06 m at 1 m
    assert partly_occluded(target, neighbour, RHO, TARGET_R, margin=0.0).tolist() == [False]
    assert partly_occluded(target, neighbour, RHO, TARGET_R, margin=0.1).tolist() == [True]


def _sweep(neighbours, target, seed=3):
    """The IR sweep (180 cells) of a robot at the arena's middle facing +x, neighbours and target in its frame."""
    me = np.array([4.0, 4.0])
    robots = np.vstack([me, me + np.asarray(neighbours, float).reshape(-1, 2)])
    scene = Scene(robots, np.zeros(len(robots)), RHO, 0.0, (me + np.asarray(target))[None], TARGET_R, (), (8.0, 8.0))
    return ir_sweep(scene, 180, 0.05, 2.5, 0.005, 0.0, np.random.default_rng(seed), viewers=[0])[0]


@pytest.mark.parametrize(("neighbour", "expected"), [((1.0, 0.1), True), ((1.0, 0.9), False)])
def test_observe_scan_flags_a_target_a_recognised_neighbour_stands_in_front_of(neighbour, expected):
    """The real observation function on a rendered sweep: the target 2 m ahead, a neighbour 1 m ahead,
    0.1 m (on the line of sight) or 0.9 m (clear of it) to the side; the camera's feature at the truth."""
    target = np.array([2.0, 0.0])
    features = np.zeros(1, convert.FEATURE_DTYPE)
    features["x"], features["y"], features["class_id"] = target[0], target[1], 2
    result, located = observe_scan(_sweep([neighbour], target), 0.05, 2.5, features, ObservationParams())
    assert len(result.robot_centres) == 1 and np.linalg.norm(result.robot_centres[0] - neighbour) < 0.05
    assert located.occluded.tolist() == [expected]


def test_the_flag_travels_in_observation_targets_and_an_unflagged_message_reads_clear():
    points, ids = np.array([[1.0, 0.5], [2.0, -0.3]]), np.array([0.0, 1.0])
    msg = convert.points_pose_array(points, convert.stamp_from_ns(0), "base_link", z=ids, occluded=[True, False])
    got = parse.flagged_points(msg)
    np.testing.assert_array_equal(got, [[1.0, 0.5, 0.0, 1.0], [2.0, -0.3, 1.0, 0.0]])
    np.testing.assert_array_equal(parse.points(msg), got[:, :3])  # the tracker's reading is unchanged
    plain = convert.points_pose_array(points, convert.stamp_from_ns(0), "base_link", z=ids)
    np.testing.assert_array_equal(parse.flagged_points(plain)[:, 3], [0.0, 0.0])
    q = msg.poses[0].orientation
    assert math.isclose(q.x**2 + q.y**2 + q.z**2 + q.w**2, 1.0)  # still a unit quaternion


# -- the estimator ---------------------------------------------------------------------------------


def _tracking(policy: str, seconds: float = 3.0) -> tuple[TargetTrackingEkf, np.ndarray, np.ndarray]:
    """A still robot tracking a target moving at 0.1 m/s across its view, clean measurements every tick;
    returns the filter, the target's position and velocity (base_link)."""
    ekf = TargetTrackingEkf(occluded_measurement=policy, reinit_after=2.0)
    position, velocity = np.array([1.5, -0.3]), np.array([0.0, 0.1])
    for _ in range(int(seconds / TICK)):
        ekf.predict(np.zeros(3), TICK)
        position = position + velocity * TICK
        ekf.update_target(*range_bearing(position), target_id=1)
    return ekf, position, velocity


def _outliers(ekf, position, velocity, ticks, occluded=True):
    """Measurements 0.6 m off to the side (a blob cut by a neighbour), each outside the gate."""
    fused = []
    for _ in range(ticks):
        ekf.predict(np.zeros(3), TICK)
        position = position + velocity * TICK
        fused.append(ekf.update_target(*range_bearing(position + [0.0, 0.6]), target_id=1, occluded=occluded))
    return position, fused


def test_gate_policy_reinitialises_on_flagged_gate_misses_as_before():
    ekf, position, velocity = _tracking("gate")
    assert ekf.target_in_robot_frame()[0][3] == pytest.approx(0.1, abs=0.03)
    _outliers(ekf, position, velocity, 5)
    assert ekf.reinit_causes["gate"] == 1
    np.testing.assert_array_equal(ekf.target_in_robot_frame()[0][2:], [0.0, 0.0])  # v_p_hat lost


def test_coast_policy_keeps_the_track_and_its_velocity_through_flagged_gate_misses():
    ekf, position, velocity = _tracking("coast")
    position, fused = _outliers(ekf, position, velocity, 10)
    assert not any(fused) and ekf.reinit_causes["gate"] == 0 and ekf.gate_misses == 0
    assert ekf.occluded_measurements == 10 and ekf.occluded_coasted == 10
    state = ekf.target_in_robot_frame()[0]
    np.testing.assert_allclose(state[:2], position, atol=0.05)  # coasted on the prediction
    assert state[3] == pytest.approx(0.1, abs=0.03)
    # unflagged, the same misses still re-initialise: the flag is what changes it
    _outliers(ekf, position, velocity, 5, occluded=False)
    assert ekf.reinit_causes["gate"] == 1


def test_coast_policy_fuses_a_flagged_measurement_inside_the_gate_and_still_loses_a_track_after_lost_after():
    ekf, position, velocity = _tracking("coast")
    ekf.predict(np.zeros(3), TICK)
    position = position + velocity * TICK
    assert ekf.update_target(*range_bearing(position), target_id=1, occluded=True)
    assert ekf.occluded_coasted == 0
    _outliers(ekf, position, velocity, int(2.5 / TICK))  # 2.5 s of flagged misses > reinit_after 2 s
    assert ekf.reinit_causes["lost"] == 1 and ekf.reinit_causes["gate"] == 0


def test_skip_and_inflate_policies():
    skip, position, velocity = _tracking("skip")
    before = skip.x
    assert not skip.update_target(*range_bearing(position + [0.0, 0.05]), target_id=1, occluded=True)
    np.testing.assert_array_equal(skip.x, before)
    plain, inflated = _tracking("gate")[0], _tracking("inflate")[0]
    z = range_bearing(position + [0.0, 0.05])  # inside the gate: both fuse it, the inflated one less
    prior = plain.x[3:5].copy()
    plain.update_target(*z, target_id=1, occluded=True)
    inflated.update_target(*z, target_id=1, occluded=True)
    moved_plain, moved_inflated = (np.linalg.norm(f.x[3:5] - prior) for f in (plain, inflated))
    assert 0.0 < moved_inflated < 0.5 * moved_plain
    with pytest.raises(ValueError, match="occluded_measurement"):
        TargetTrackingEkf(occluded_measurement="ignore")


def test_estimator_tick_hands_the_fourth_column_to_the_filters():
    ekf, position, velocity = _tracking("coast")
    tick = EstimatorTick()
    tick.step([ekf], 0, np.zeros(3), None)
    off = position + [0.0, 0.6]
    tick.step([ekf], int(TICK * 1e9), np.zeros(3), np.array([[*off, 1.0, 1.0]]))
    assert ekf.occluded_coasted == 1
    tick.step([ekf], int(2 * TICK * 1e9), np.zeros(3), np.array([[*off, 1.0]]))  # three columns: not flagged
    assert ekf.occluded_coasted == 1 and ekf.gate_misses == 1

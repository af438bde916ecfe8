"""The world model: omni dynamics from wheel torques, limits, contacts, determinism."""

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from swarm_tracking.core.omni import (
    OmniGeometry,
    body_wrench_from_torques,
    max_speed_all_directions,
    twist_from_wheel_speeds,
    wheel_speeds_from_twist,
)
from swarm_tracking.core.scenario import load_scenario
from swarm_tracking.core.world import World

GEOMETRY = OmniGeometry()


def make_world(**overrides) -> World:
    return World.from_scenario(load_scenario("default", overrides))


def explicit(poses, **overrides):
    """Robots at the given poses; the nominal model (mismatch off) unless overrides say otherwise."""
    scenario = load_scenario("default", {"robots.count": len(poses), "mismatch.enabled": False, **overrides})
    scenario = scenario.with_overrides({"robots.placement": "explicit", "robots.poses": [list(p) for p in poses]})
    return World.from_scenario(scenario)


@given(st.lists(st.floats(-2, 2), min_size=3, max_size=3))
def test_kinematics_round_trip(twist):
    wheels = wheel_speeds_from_twist(np.array(twist), GEOMETRY)
    np.testing.assert_allclose(twist_from_wheel_speeds(wheels, GEOMETRY), twist, atol=1e-9)


@given(st.lists(st.floats(-1, 1), min_size=3, max_size=3), st.lists(st.floats(-2, 2), min_size=3, max_size=3))
def test_wrench_is_the_dual_of_kinematics(torques, twist):
    # virtual work: power at the wheels equals power at the body
    wheels = wheel_speeds_from_twist(np.array(twist), GEOMETRY)
    wrench = body_wrench_from_torques(np.array(torques), GEOMETRY)
    assert np.dot(torques, wheels) == pytest.approx(np.dot(wrench, twist), abs=1e-9)


def test_top_speed_is_wheel_limit_times_radius():
    assert max_speed_all_directions(20.0, GEOMETRY) == pytest.approx(0.8, rel=1e-3)


def test_no_torque_no_motion_and_friction_slows():
    world = explicit([(2, 2, 0.3)])
    world.step(np.zeros((1, 3)), 1.0, 100)
    np.testing.assert_allclose(world.position, [[2, 2]])
    world.velocity[:] = [[0.3, 0.0]]
    world.step(np.zeros((1, 3)), 1.0, 100)
    assert 0 < world.velocity[0, 0] < 0.3


def test_torques_of_a_forward_twist_drive_forward():
    world = explicit([(2, 4, 0.0)])
    # wheel torques proportional to the IK of a forward twist push the body along +x
    direction = wheel_speeds_from_twist(np.array([1.0, 0.0, 0.0]), GEOMETRY)
    torques = 0.2 * direction / np.abs(direction).max()
    world.step(torques[None], 0.5, 50)
    assert world.position[0, 0] > 2.01
    assert abs(world.position[0, 1] - 4) < 1e-6 and abs(world.heading[0]) < 1e-6


def test_speed_and_torque_limits_hold():
    world = explicit([(1, 4, 0.0)])
    direction = wheel_speeds_from_twist(np.array([1.0, 0.0, 0.0]), GEOMETRY)
    for _ in range(40):
        world.step(100.0 * direction[None], 0.05, 10)  # far above max_torque
        assert np.abs(world.wheel_speeds()).max() <= 20.0 + 1e-9
        assert np.abs(world.applied_torque).max() <= 0.5 + 1e-9


def test_robots_never_interpenetrate_and_contacts_are_counted():
    world = explicit([(2, 4, 0.0), (3, 4, np.pi)])
    forward = wheel_speeds_from_twist(np.array([1.0, 0.0, 0.0]), GEOMETRY)
    torques = np.vstack([forward, forward]) * 0.5 / np.abs(forward).max()
    for _ in range(60):
        world.step(torques, 0.05, 10)
        gap = np.linalg.norm(world.position[0] - world.position[1]) - 2 * 0.185
        assert gap > -1e-6
    assert world.contacts.robot_robot.tolist() == [1, 1]  # one contact event each, not one per substep


def test_walls_and_targets_are_solid():
    world = explicit([(0.5, 4, np.pi)], **{"targets.count": 0})
    forward = wheel_speeds_from_twist(np.array([1.0, 0.0, 0.0]), GEOMETRY)
    for _ in range(60):
        world.step((0.5 * forward / np.abs(forward).max())[None], 0.05, 10)
        assert world.position[0, 0] >= 0.185 - 1e-9
    assert world.contacts.robot_wall[0] >= 1
    _, rw, _ = world.min_clearances()
    assert rw >= -1e-9


def test_robot_pushed_by_target():
    scenario = load_scenario("default", {"robots.count": 1, "targets.count": 1})
    moving = {"type": "line", "start": [2.0, 4.0], "velocity": [0.3, 0.0]}
    scenario = scenario.with_overrides(
        {
            "targets": [{**scenario.targets[0].to_dict(), "trajectory": moving}],
            "robots.placement": "explicit",
            "robots.poses": [[2.8, 4.0, 0.0]],
        }
    )
    world = World.from_scenario(scenario)
    for _ in range(60):
        world.step(np.zeros((1, 3)), 0.05, 10)
        *_, rt = world.min_clearances()
        assert rt >= -1e-6
    assert world.contacts.robot_target[0] == 1 and world.position[0, 0] > 2.8


def test_same_seed_same_world_and_sensors():
    a, b = make_world(), make_world()
    torques = np.random.default_rng(3).uniform(-0.3, 0.3, (7, 3))
    for _ in range(5):
        a.step(torques, 0.05, 10)
        b.step(torques, 0.05, 10)
    np.testing.assert_array_equal(a.position, b.position)
    fa, fb = a.sense(), b.sense()
    np.testing.assert_array_equal(fa.ir_ranges, fb.ir_ranges)
    np.testing.assert_array_equal(fa.images[3], fb.images[3])
    np.testing.assert_array_equal(fa.wheel_speeds, fb.wheel_speeds)


def test_sense_shapes():
    world = make_world()
    frame = world.sense()
    assert frame.ir_ranges.shape == (7, 180) and frame.ir_ranges.dtype == np.float32
    assert len(frame.images) == 7 and frame.images[0].shape == (120, 160, 3) and frame.images[0].dtype == np.uint8
    assert frame.wheel_speeds.shape == (7, 3)


def test_mismatch_is_seeded_per_robot_and_off_with_one_switch():
    """scenario ``mismatch`` (on by default): each robot and wheel has its own true radius,
    traction and encoder scale, the same for the same seed, others for another seed; off: none."""
    a, b, c = make_world(), make_world(), make_world(seed=2)
    assert a.mismatch is not None
    for key in ("wheel_radius", "traction", "encoder_scale"):
        assert a.mismatch[key].shape == (7, 3)
        np.testing.assert_array_equal(a.mismatch[key], b.mismatch[key])
        assert not np.allclose(a.mismatch[key], c.mismatch[key])
        assert len(np.unique(a.mismatch[key])) == 21  # every wheel its own
    relative = a.mismatch["wheel_radius"] / 0.04 - 1.0
    assert 0.005 < np.abs(relative).mean() < 0.06 and np.abs(relative).max() <= 0.09 + 1e-12  # a few percent
    assert np.all((a.mismatch["traction"] > 0.95) & (a.mismatch["traction"] <= 1.0))
    assert make_world(**{"mismatch.enabled": False}).mismatch is None


def test_with_the_mismatch_nominal_odometry_is_wrong_and_without_it_is_right():
    """What the NEKF has to learn: with the mismatch the nominal forward kinematics of the encoder
    readings misses the true body twist by a few percent; without it only the encoder noise remains."""
    torques = np.tile([[0.25, -0.3, 0.1]], (7, 1))
    errors = {}
    for enabled in (True, False):
        world = make_world(**{"mismatch.enabled": enabled, "encoders.speed_noise_std": 0.0})
        for _ in range(20):
            world.step(torques, 0.05, 10)
        frame = world.sense(render_camera=False)
        nominal = twist_from_wheel_speeds(frame.wheel_speeds, GEOMETRY)
        true = world.body_twist()
        errors[enabled] = np.linalg.norm(nominal[:, :2] - true[:, :2], axis=1) / np.linalg.norm(true[:, :2], axis=1)
    assert errors[False].max() < 1e-9
    assert errors[True].min() > 0.002 and errors[True].mean() > 0.01 and errors[True].max() < 0.2


def test_mismatch_changes_nothing_else_of_the_world():
    """The mismatch draws come from their own stream: placement and IR noise stay as they were."""
    on, off = make_world(), make_world(**{"mismatch.enabled": False})
    np.testing.assert_array_equal(on.position, off.position)
    np.testing.assert_array_equal(on.sense(render_camera=False).ir_ranges, off.sense(render_camera=False).ir_ranges)

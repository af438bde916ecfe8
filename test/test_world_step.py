"""World.step, the fast form (issue 9: cos and sin of the headings once a substep, the end of a
substep's wheel speeds reused by the next) against the plain formulation of core.world's dynamics
(every quantity recomputed from the state where it is used): the same state bit for bit, with and
without the wheel mismatch, with frozen and killed robots, in crowded arenas full of contacts."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from swarm_tracking.core.geometry import rotations, wrap_angle
from swarm_tracking.core.scenario import load_scenario
from swarm_tracking.core.world import World


def plain_step(world: World, torques: np.ndarray, dt: float, substeps: int) -> None:
    """docs/algorithms.md F as core.world's docstring states it, each term from the current state."""
    robot = world.scenario.robot
    torques = np.nan_to_num(np.asarray(torques, float).reshape(world.robot_count, 3))
    commanded = np.clip(torques, -robot.max_torque, robot.max_torque) * (1.0 - robot.wheel_slip)
    if world.mismatch is not None:
        commanded = commanded * world.mismatch["traction"]
    stopped = world._mask(world.fault_state.dead | world.fault_state.frozen)
    locked = world._mask(world.fault_state.frozen)
    if stopped is not None:
        commanded = np.where(stopped[:, None], 0.0, commanded)
    h = dt / substeps
    for _ in range(substeps):
        applied = commanded - robot.wheel_friction * world.wheel_speeds()
        wrench = world._wrench(applied)
        force_world = np.einsum("nij,nj->ni", rotations(world.heading), wrench[:, :2])
        world.velocity += h * force_world / robot.mass
        world.yaw_rate += h * wrench[:, 2] / robot.inertia
        if locked is not None:
            world.velocity[locked] = 0.0
            world.yaw_rate[locked] = 0.0
        busiest = np.abs(world.wheel_speeds()).max(axis=1)
        scale = np.where(busiest > robot.max_wheel_speed, robot.max_wheel_speed / np.maximum(busiest, 1e-12), 1.0)
        world.velocity *= scale[:, None]
        world.yaw_rate *= scale
        old = world.position.copy()
        world.position += h * world.velocity
        world.heading = wrap_angle(world.heading + h * world.yaw_rate)
        world.time += h
        world._resolve_contacts()
        world.distance_travelled += np.linalg.norm(world.position - old, axis=-1)
        world.wheel_positions += h * world.encoder_speeds()
        world.applied_torque = applied


STATE = ("position", "heading", "velocity", "yaw_rate", "wheel_positions", "applied_torque", "distance_travelled")


def assert_same_state(a: World, b: World) -> None:
    for name in STATE:
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name), err_msg=name)
    assert a.time == b.time
    for name in ("robot_robot", "robot_wall", "robot_target"):
        np.testing.assert_array_equal(getattr(a.contacts, name), getattr(b.contacts, name), err_msg=name)


def run_both(overrides: dict, ticks: int, torque_seed: int, torque_scale: float) -> tuple[World, World]:
    scenario = load_scenario("default", overrides)
    fast, plain = World.from_scenario(scenario), World.from_scenario(scenario)
    rng = np.random.default_rng(torque_seed)
    dt = 1.0 / scenario.tick_rate
    for tick in range(ticks):
        fast.begin_tick(tick)
        plain.begin_tick(tick)
        torques = rng.normal(0.0, torque_scale, (fast.robot_count, 3))
        fast.step(torques, dt, int(scenario.physics_substeps))
        plain_step(plain, torques, dt, int(scenario.physics_substeps))
        assert_same_state(fast, plain)
    return fast, plain


CROWDED = {"robots.placement_box": [0.5, 0.5, 3.0, 3.0]}  # the robots bump into each other and the walls


@pytest.mark.parametrize("mismatch", [True, False])
def test_step_equals_the_plain_dynamics_in_a_crowd(mismatch):
    overrides = {"robots.count": 9, "mismatch.enabled": mismatch, "seed": 3, **CROWDED}
    fast, _ = run_both(overrides, ticks=60, torque_seed=1, torque_scale=0.4)
    assert fast.contacts.total.sum() > 0  # the contact code ran, not only free flight


def test_step_equals_the_plain_dynamics_with_frozen_and_killed_robots():
    faults = [
        {"kind": "freeze", "robots": ["robot_0"], "start": 0.5},
        {"kind": "kill", "robots": ["robot_2"], "start": 1.0},
    ]
    run_both({"robots.count": 5, "seed": 7, "faults": faults}, ticks=40, torque_seed=2, torque_scale=0.3)


@settings(max_examples=15, deadline=None)
@given(
    count=st.integers(1, 12),
    seed=st.integers(0, 10_000),
    torque_scale=st.floats(0.0, 2.0),
    mismatch=st.booleans(),
)
def test_step_equals_the_plain_dynamics_on_random_swarms(count, seed, torque_scale, mismatch):
    overrides = {"robots.count": count, "seed": seed, "mismatch.enabled": mismatch, **CROWDED}
    run_both(overrides, ticks=8, torque_seed=seed, torque_scale=torque_scale)

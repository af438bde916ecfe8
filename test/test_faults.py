"""Fault injection in the core (issue 11 §1, docs/architecture.md "Faults"): the CLI form and the
scenario list parse into one representation, validation names the field, the world's effects
(kill, freeze, dropouts, noise, target_speed, add), the barrier's dead robots, and determinism."""

from __future__ import annotations

import numpy as np
import pytest
import yaml

from swarm_tracking.core.lockstep import LockstepBarrier
from swarm_tracking.core.scenario import Fault, ScenarioError, load_scenario, parse_fault
from swarm_tracking.core.scenario.faults import FaultSchedule, first_tick_at
from swarm_tracking.core.world import World
from swarm_tracking.launcher.cli import build_parser, with_cli_faults
from swarm_tracking.launcher.plan import Isolation, plan_children

DT_NS = 50_000_000


def scenario(faults, **overrides):
    base = {"robots.count": 4, "duration": 12.0, "faults": faults}
    base.update(overrides)
    return load_scenario("default", base)


# --------------------------------------------------------------------------- parsing


@pytest.mark.parametrize(
    "text, expected",
    [
        ("kill:robot_2,robot_7@40", {"kind": "kill", "robots": ["robot_2", "robot_7"], "start": 40.0}),
        ("freeze:robot_3@20", {"kind": "freeze", "robots": ["robot_3"], "start": 20.0}),
        (
            "ir_dropout:robot_4@20-35:0.5",
            {"kind": "ir_dropout", "robots": ["robot_4"], "start": 20.0, "end": 35.0, "value": 0.5},
        ),
        ("camera_dropout:robot_1@10-20", {"kind": "camera_dropout", "robots": ["robot_1"], "start": 10.0, "end": 20.0}),
        ("target_speed:0@30:0.9", {"kind": "target_speed", "robots": [0], "start": 30.0, "value": 0.9}),
        ("noise:3@1.5-2.5:4", {"kind": "noise", "robots": ["robot_3"], "start": 1.5, "end": 2.5, "value": 4.0}),
        ("add:robot_7@20", {"kind": "add", "robots": ["robot_7"], "start": 20.0}),
    ],
)
def test_the_cli_form_parses_into_the_scenario_mapping(text, expected):
    full = {"end": None, "value": None, **expected}
    assert parse_fault(text) == full


@pytest.mark.parametrize(
    "text, where",
    [
        ("kill@4", "format"),
        ("explode:robot_1@4", "kind"),
        ("kill:robot_1@soon", "start"),
        ("noise:robot_1@1-2:loud", "value"),
        ("kill:robot_1,@4", "robots"),
        ("kill:robot_1@nan", "start"),
    ],
)
def test_a_malformed_cli_fault_names_what_is_wrong(text, where):
    with pytest.raises(ScenarioError) as err:
        parse_fault(text)
    assert err.value.key == where and text in err.value.source
    assert "\n" not in str(err.value)


def test_file_and_cli_faults_are_one_list_in_the_resolved_scenario(tmp_path):
    path = tmp_path / "s.yaml"
    path.write_text(
        yaml.safe_dump({"duration": 30.0, "faults": [{"kind": "freeze", "robots": ["robot_1"], "start": 5}]})
    )
    sc = with_cli_faults(load_scenario(path, {"robots.count": 4}), ["kill:robot_2@10", "ir_dropout:0@2-4"])
    faults = sc.to_dict()["faults"]
    assert faults == [
        {"kind": "freeze", "robots": ["robot_1"], "start": 5.0, "end": None, "value": None},
        {"kind": "kill", "robots": ["robot_2"], "start": 10.0, "end": None, "value": None},
        {"kind": "ir_dropout", "robots": ["robot_0"], "start": 2.0, "end": 4.0, "value": 1.0},  # the default
    ]
    assert all(isinstance(f, Fault) for f in sc.faults)
    # the launcher's scenario.yaml reads back to the same faults
    again = tmp_path / "resolved.yaml"
    again.write_text(yaml.safe_dump(sc.to_dict(), sort_keys=False))
    assert load_scenario(again).faults == sc.faults
    assert load_scenario("default").to_dict()["faults"] == []


@pytest.mark.parametrize(
    "fault, key, words",
    [
        ({"kind": "kill", "robots": ["robot_1"], "start": -1}, "faults[1].start", "must be >= 0"),
        ({"kind": "kill", "robots": ["robot_1"], "start": 99}, "faults[1].start", "run's end"),
        ({"kind": "kill", "robots": ["robot_9"], "start": 1}, "faults[1].robots[0]", "no such robot"),
        ({"kind": "kill", "robots": ["bob"], "start": 1}, "faults[1].robots[0]", "robot name"),
        ({"kind": "kill", "robots": [], "start": 1}, "faults[1].robots", "non-empty"),
        ({"kind": "kill", "robots": ["robot_1"]}, "faults[1].start", "missing"),
        ({"kind": "kill", "robots": ["robot_1"], "start": 1, "value": 2}, "faults[1].value", "takes no value"),
        ({"kind": "kill", "robots": ["robot_1"], "start": 1, "end": 2}, "faults[1].end", "has no end"),
        ({"kind": "boom", "robots": ["robot_1"], "start": 1}, "faults[1].kind", "unknown fault kind"),
        ({"kind": "ir_dropout", "robots": ["robot_1"], "start": 1, "value": 1.5}, "faults[1].value", "[0, 1]"),
        ({"kind": "ir_dropout", "robots": ["robot_1"], "start": 3, "end": 2}, "faults[1].end", "after start"),
        ({"kind": "noise", "robots": ["robot_1"], "start": 1}, "faults[1].value", "missing"),
        ({"kind": "target_speed", "robots": [5], "start": 1, "value": 1}, "faults[1].robots[0]", "target index"),
        ({"kind": "add", "robots": ["robot_6"], "start": 1}, "faults[1].robots[0]", "robot_4"),
        ({"kind": "kill", "robots": ["robot_1"], "start": 1, "when": 3}, "faults[1].when", "unknown key"),
    ],
)
def test_validation_names_the_offending_field(fault, key, words):
    first = {"kind": "freeze", "robots": ["robot_0"], "start": 1.0}
    with pytest.raises(ScenarioError) as err:
        scenario([first, fault])
    assert err.value.key == key and words in err.value.problem
    assert "\n" not in str(err.value)


def test_a_cli_fault_error_names_the_option():
    sc = load_scenario("default", {"robots.count": 3, "duration": 10.0})
    with pytest.raises(ScenarioError) as err:
        with_cli_faults(sc, ["kill:robot_1@2", "kill:robot_5@3"])
    assert err.value.source == "--fault 'kill:robot_5@3'" and err.value.key == "robots[0]"


def test_a_target_speed_fault_may_exceed_the_robots_top_speed_a_target_may_not():
    sc = scenario([{"kind": "target_speed", "robots": [0], "start": 2.0, "value": 0.9}])
    assert sc.faults[0].value == 0.9 > sc.robot.max_speed
    with pytest.raises(ScenarioError, match="must be below the robots' speed"):
        load_scenario(
            "default",
            {
                "targets": [
                    {
                        "appearance": "red",
                        "radius": 0.15,
                        "trajectory": {"type": "line", "start": [6.0, 5.0], "velocity": [0.9, 0.0]},
                    }
                ]
            },
        )


def test_a_robot_added_by_a_fault_may_then_be_killed_not_before():
    add = {"kind": "add", "robots": ["robot_4"], "start": 3.0}
    scenario([add, {"kind": "kill", "robots": ["robot_4"], "start": 5.0}])
    with pytest.raises(ScenarioError, match="enters only at 3.0"):
        scenario([add, {"kind": "kill", "robots": ["robot_4"], "start": 2.0}])


def test_swarm_launch_takes_repeated_fault_options():
    options = build_parser().parse_args(["--fault", "kill:robot_1@2", "--fault", "freeze:robot_2@3"])
    assert options.fault == ["kill:robot_1@2", "freeze:robot_2@3"]


# --------------------------------------------------------------------------- schedule and plan


def test_a_fault_acts_from_the_first_tick_at_or_after_its_start():
    assert first_tick_at(5.0, DT_NS) == 100 and first_tick_at(5.01, DT_NS) == 101 and first_tick_at(0.0, DT_NS) == 0
    schedule = FaultSchedule(
        [Fault("ir_dropout", ("robot_1",), 1.0, 2.0, 0.5), Fault("kill", ("robot_0",), 1.02)], DT_NS, 3
    )
    assert schedule.starting(20) == [0] and schedule.starting(21) == [1]
    assert schedule.state(19).ir_dropout is None and schedule.state(20).ir_dropout == {1: 0.5}
    assert schedule.state(40).ir_dropout == {1: 0.5} and schedule.state(41).ir_dropout is None
    assert schedule.state(20).dead == frozenset() and schedule.state(21).dead == {0}


def test_the_plan_kills_own_processes_and_tells_a_group_process(tmp_path):
    sc = scenario([parse_fault("kill:robot_1@5"), parse_fault("add:robot_4@6")])
    files = (tmp_path / "s.yaml", tmp_path / "p.yaml", tmp_path / "summary.json")
    robots = [c for c in plan_children(sc, Isolation("robot"), *files) if c.role == "robot"]
    assert [(c.name, c.kill_at, c.start_at) for c in robots] == [
        ("robot_0", None, None),
        ("robot_1", 5.0, None),
        ("robot_2", None, None),
        ("robot_3", None, None),
        ("robot_4", None, 6.0),
    ]
    nodes = [c for c in plan_children(sc, Isolation("node"), *files) if c.role == "robot"]
    assert sum(c.kill_at == 5.0 for c in nodes) == 8 and sum(c.start_at == 6.0 for c in nodes) == 8
    group = [c for c in plan_children(sc, Isolation("group", 2), *files) if c.role == "robot"]
    assert group[0].kill_at is None and "--kill" in group[0].argv
    assert group[0].argv[group[0].argv.index("--kill") + 1] == "/robot_1@5"
    assert group[-1].namespaces == ["/robot_4"] and group[-1].start_at == 6.0
    recorder = plan_children(sc, Isolation("robot"), *files, record_dir=tmp_path / "bag")[0]
    # the recorder's readiness waits for the first robots only; it picks the added one's topics up later
    assert recorder.argv[recorder.argv.index("--robots") + 1] == "4"


# --------------------------------------------------------------------------- the barrier


def test_a_killed_robot_is_never_waited_for_again():
    barrier = LockstepBarrier(3, timeout=2.0)
    barrier.kill(1, DT_NS)
    barrier.open(DT_NS, live=[0, 1, 2], now=0.0)
    assert barrier.poll([DT_NS, -1, DT_NS], now=0.0).done
    assert barrier.dead == {1: DT_NS} and barrier.late_ticks == [0, 0, 0]


def test_an_unplanned_dead_robot_costs_one_timeout_and_is_reported_once():
    barrier = LockstepBarrier(2, timeout=1.0)
    barrier.open(DT_NS, live=[0, 1], now=0.0)
    assert barrier.poll([DT_NS, 0], now=0.5).pending == (1,)
    step = barrier.poll([DT_NS, 0], now=1.0)
    assert step.timed_out and step.died == (1,)
    deaths = []
    for k in range(2, 30):  # its publisher still there (the graph has not noticed): no more waiting
        barrier.open(k * DT_NS, live=[0, 1], now=float(k))
        step = barrier.poll([k * DT_NS, 0], now=float(k))
        assert step.done
        deaths += step.died
    assert deaths == [] and barrier.dead == {1: DT_NS} and barrier.late_ticks == [0, 1]


def test_a_vanished_publisher_is_still_waited_for_then_dead_after_one_timeout():
    barrier = LockstepBarrier(2, timeout=1.0)
    barrier.open(DT_NS, live=[0, 1], now=0.0)
    assert barrier.poll([DT_NS, DT_NS], now=0.0).done
    barrier.open(2 * DT_NS, live=[0], now=0.1)  # robot 1's publisher is gone from the graph
    assert barrier.poll([2 * DT_NS, DT_NS], now=0.1).pending == (1,)  # not skipped silently
    step = barrier.poll([2 * DT_NS, DT_NS], now=1.1)
    assert step.timed_out and step.died == (1,) and barrier.late_ticks == [0, 1]
    for k, now in ((3, 1.2), (4, 1.3)):  # dead: later ticks do not wait for it
        barrier.open(k * DT_NS, live=[0], now=now)
        step = barrier.poll([k * DT_NS, DT_NS], now=now)
        assert step.done and step.died == ()
    assert barrier.dead == {1: 2 * DT_NS}


def test_a_publisher_that_flickers_out_of_the_graph_and_answers_is_not_late():
    barrier = LockstepBarrier(2, timeout=1.0)
    barrier.open(DT_NS, live=[0, 1], now=0.0)
    assert barrier.poll([DT_NS, DT_NS], now=0.0).done
    barrier.open(2 * DT_NS, live=[0], now=0.1)
    assert barrier.poll([2 * DT_NS, DT_NS], now=0.2).pending == (1,)
    step = barrier.poll([2 * DT_NS, 2 * DT_NS], now=0.5)  # its command arrives: the tick is whole
    assert step.done and step.died == () and barrier.late_ticks == [0, 0] and barrier.dead == {}


def test_a_robot_heard_with_a_bad_command_is_late_not_dead():
    barrier = LockstepBarrier(1, timeout=0.5)
    barrier.open(DT_NS, live=[0], now=0.0)
    step = barrier.poll([0], now=0.5, heard_ns=[DT_NS])
    assert step.timed_out and step.died == () and barrier.dead == {} and barrier.late_ticks == [1]


def test_a_slow_robot_that_answers_the_missed_tick_is_waited_for_again():
    barrier = LockstepBarrier(1, timeout=0.5)
    barrier.open(DT_NS, live=[0], now=0.0)
    assert barrier.poll([0], now=0.5).died == (0,)
    barrier.open(2 * DT_NS, live=[0], now=1.0)
    step = barrier.poll([DT_NS], now=1.0)  # tick 1's answer came late
    assert step.revived == (0,) and step.pending == (0,)
    assert barrier.poll([2 * DT_NS], now=1.1).done and barrier.dead == {}


# --------------------------------------------------------------------------- the world


def run_world(sc, ticks, torque=0.2, render_every=0):
    world = World.from_scenario(sc)
    frames = []
    for k in range(ticks):
        world.begin_tick(k)
        frames.append(world.sense(render_camera=bool(render_every) and k % render_every == 0))
        world.step(np.full((world.robot_count, 3), torque) * np.array([1.0, -1.0, 0.0]), 0.05, 4)
    return world, frames


def test_no_faults_is_the_plain_world():
    plain = World.from_scenario(scenario([]))
    assert plain.faults is None and plain.begin_tick(0) == []


def test_a_killed_robot_gets_no_torque_and_stays_an_obstacle():
    sc = scenario([parse_fault("kill:robot_1@0.5")])
    world, _ = run_world(sc, 30)
    plain, _ = run_world(scenario([]), 30)
    assert world.robot_count == 4 and len(world.poses()) == 4
    # it coasts on: slower than the robot driven on, its wheels see only friction
    assert 0 < np.linalg.norm(world.velocity[1]) < np.linalg.norm(plain.velocity[1])
    assert np.allclose(
        world.applied_torque[1], -sc.robot.wheel_friction * world.wheel_speeds()[1], rtol=0.05, atol=1e-4
    )
    assert world.distance_travelled[1] < plain.distance_travelled[1]
    assert np.array_equal(world.poses()[[0, 2, 3]], plain.poses()[[0, 2, 3]])


def test_a_frozen_robot_stands_still_and_its_commands_are_ignored():
    sc = scenario([parse_fault("freeze:robot_2@1")])
    world = World.from_scenario(sc)
    for k in range(40):
        world.begin_tick(k)
        if k == 20:
            frozen_at = world.position[2].copy()
        world.step(np.full((4, 3), 0.3) * np.array([1.0, -1.0, 0.0]), 0.05, 4)
    assert np.allclose(world.position[2], frozen_at) and np.all(world.velocity[2] == 0)
    assert np.linalg.norm(world.position[0] - World.from_scenario(sc).position[0]) > 0.05
    assert np.linalg.norm(frozen_at - World.from_scenario(sc).position[2]) > 0.05  # it moved until frozen


def test_ir_dropout_drops_that_robots_cells_and_leaves_the_others_noise_alone():
    sc = scenario([parse_fault("ir_dropout:robot_1@0.5-1.0:1")])
    plain = World.from_scenario(scenario([]))
    world = World.from_scenario(sc)
    for k in range(30):
        a, b = plain.sense(render_camera=False), (world.begin_tick(k), world.sense(render_camera=False))[1]
        inside = 10 <= k <= 20
        assert np.array_equal(a.ir_ranges[[0, 2, 3]], b.ir_ranges[[0, 2, 3]])
        assert np.array_equal(a.wheel_speeds, b.wheel_speeds)
        if inside:
            assert not b.ir_ranges[1].any()
        else:
            assert np.array_equal(a.ir_ranges[1], b.ir_ranges[1])


def test_ir_dropout_with_a_probability_drops_about_that_fraction():
    sc = scenario([parse_fault("ir_dropout:robot_0@0:0.5")], **{"ir.dropout_prob": 0.0, "ir.range_noise_std": 0.0})
    world = World.from_scenario(sc)
    world.begin_tick(0)
    plain = World.from_scenario(scenario([], **{"ir.dropout_prob": 0.0, "ir.range_noise_std": 0.0}))
    valid = plain.sense(render_camera=False).ir_ranges[0] > 0
    dropped = []
    for _ in range(20):
        dropped.append((world.sense(render_camera=False).ir_ranges[0] == 0)[valid].mean())
    assert 0.4 < np.mean(dropped) < 0.6


def test_a_dropped_camera_frame_is_black_and_the_others_are_unchanged():
    sc = scenario([parse_fault("camera_dropout:robot_3@0.05-0.1")])
    plain, world = World.from_scenario(scenario([])), World.from_scenario(sc)
    for k in range(4):
        world.begin_tick(k)
        a, b = plain.sense(), world.sense()
        for i in range(3):
            assert np.array_equal(a.images[i], b.images[i])
        if k in (1, 2):
            assert b.images[3].shape == a.images[3].shape and not b.images[3].any()
        else:
            assert np.array_equal(a.images[3], b.images[3])


def test_a_noise_spike_scales_that_robots_noise_only():
    sc = scenario([parse_fault("noise:robot_0@0-1:10")])
    plain, world = World.from_scenario(scenario([])), World.from_scenario(sc)
    world.begin_tick(0)
    a, b = plain.sense(), world.sense()
    truth = World.from_scenario(scenario([])).encoder_speeds()
    assert np.allclose(b.wheel_speeds[0] - truth[0], 10 * (a.wheel_speeds[0] - truth[0]))
    assert np.array_equal(a.wheel_speeds[1:], b.wheel_speeds[1:])
    assert np.abs(b.images[0].astype(int) - a.images[0].astype(int)).mean() > 5
    for i in (1, 2, 3):
        assert np.array_equal(a.images[i], b.images[i])
        assert np.array_equal(a.ir_ranges[i], b.ir_ranges[i])


def test_target_speed_is_continuous_and_reaches_the_new_speed():
    sc = scenario([parse_fault("target_speed:1@4:0.9")])
    world, plain = World.from_scenario(sc), World.from_scenario(scenario([]))
    before = world.targets_at(3.999)[0]
    assert np.allclose(before, plain.targets_at(3.999)[0])
    at, after = world.targets_at(4.0)[0], world.targets_at(4.001)[0]
    assert np.linalg.norm(after[1] - at[1]) == pytest.approx(0.9e-3, rel=1e-3)
    assert np.linalg.norm(at[1] - before[1]) < 0.2e-3  # before: 0.1 m/s
    _, velocity = world.targets_at(6.0)
    assert np.linalg.norm(velocity[1]) == pytest.approx(0.9) and np.allclose(velocity[0], plain.targets_at(6.0)[1][0])
    # on the same circle
    centre = np.array(sc.targets[1].trajectory["center"])
    assert np.linalg.norm(world.targets_at(9.0)[0][1] - centre) == pytest.approx(1.2)


def test_an_added_robot_enters_at_its_tick_clear_of_the_others():
    sc = scenario([parse_fault("add:robot_4@1")])
    world = World.from_scenario(sc)
    for k in range(25):
        world.begin_tick(k)
        assert world.robot_count == (5 if k >= 20 else 4)
        assert world.pending_adds(k) == []
        world.sense(render_camera=False)
        world.step(np.zeros((world.robot_count, 3)), 0.05, 4)
    xy = world.position
    dist = np.linalg.norm(xy[:, None] - xy[None], axis=-1) + np.eye(5) * 9
    assert dist.min() >= 2 * sc.robot.radius and world.mismatch["traction"].shape == (5, 3)
    assert World.from_scenario(sc).pending_adds(20) == [4]


def test_a_fault_run_of_the_world_is_a_function_of_scenario_and_seed():
    faults = [
        parse_fault(t)
        for t in (
            "kill:robot_1@0.5",
            "freeze:robot_2@0.3",
            "ir_dropout:robot_0@0.1-0.8:0.5",
            "camera_dropout:robot_3@0.2:0.5",
            "noise:robot_0@0.4:3",
            "target_speed:0@0.2:0.9",
            "add:robot_4@0.6",
        )
    ]
    runs = [run_world(scenario(faults), 20, render_every=3) for _ in range(2)]
    other = run_world(scenario(faults, seed=2), 20, render_every=3)
    (w1, f1), (w2, f2) = runs
    assert np.array_equal(w1.poses(), w2.poses())
    assert all(np.array_equal(a.ir_ranges, b.ir_ranges) for a, b in zip(f1, f2))
    assert all(np.array_equal(x, y) for a, b in zip(f1, f2) for x, y in zip(a.images, b.images))
    assert not np.array_equal(w1.poses(), other[0].poses())


def test_a_group_process_takes_its_kill_schedule():
    import argparse

    from swarm_tracking.nodes.robot import parse_kill

    assert parse_kill("/robot_1@40") == ("/robot_1", 40.0)
    assert parse_kill("robot_3@2.5") == ("/robot_3", 2.5)
    for bad in ("/robot_1", "/robot_1@soon", "@4"):
        with pytest.raises(argparse.ArgumentTypeError):
            parse_kill(bad)

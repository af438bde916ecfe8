"""swarm_report's faults (issue 11 §1): recovery time and working robots by hand-derived values,
and the whole report on a bag (written with the mcap library, an independent writer) whose
/world/robots grows mid-run, with faults beside it in summary.json / scenario.yaml, and on a bag
without any."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from test_report import _writer_helpers, run_cli

from swarm_tracking.report import metrics as m
from swarm_tracking.report.cli import format_table, make_report
from swarm_tracking.report.load import load_run
from swarm_tracking.report.sections.faults import out_of_swarm, read_faults, robot_index

# ---------------------------------------------------------------------------------------------
# the pure measures


def test_recovery_time_is_back_below_and_staying_below_for_the_hold():
    t = np.arange(21) * 0.5  # 0 .. 10 s
    v = np.where(t < 3, 0.05, np.where(t < 5, 0.3, 0.08))
    v[t == 6.0] = 0.2  # a blip: the dip at 5 s does not last 2 s
    # t = 5: window [5, 7] holds the blip at 6; t = 6.5: [6.5, 8.5] all 0.08 -> 6.5 - 3
    assert m.recovery_time(t, v, start=3.0) == pytest.approx(3.5)
    # a fault lasting [3, 7.5]: the window must reach 7.5 + 2 = 9.5 <= 10 -> still 6.5
    assert m.recovery_time(t, v, start=3.0, end=7.5) == pytest.approx(3.5)
    # lasting [3, 9]: the window would end at 11, past the recording: not recovered
    assert m.recovery_time(t, v, start=3.0, end=9.0) is None
    # never disturbed: 0
    assert m.recovery_time(t, np.full(21, 0.05), start=3.0) == 0.0
    # NaN (no lattice defined) is not below: 7 s undefined -> from 7.5
    w = v.copy()
    w[t == 7.0] = np.nan
    assert m.recovery_time(t, w, start=3.0) == pytest.approx(4.5)
    # too close to the end to hold 2 s: not recovered
    assert m.recovery_time(t, np.full(21, 0.05), start=9.0) is None
    # a threshold other than 0.10: 0.08 is not below 0.08
    assert m.recovery_time(t, v, start=3.0, threshold=0.08) is None


def test_working_mask_drops_killed_frozen_and_not_yet_added_robots():
    t = np.arange(5.0)
    present = np.ones((5, 3), bool)
    present[:2, 2] = False  # robot 2 added at t = 2
    mask = m.working_mask(present, t, [(0, 1.0, None), (1, 2.0, 3.0), (7, 0.0, None)])
    assert mask.tolist() == [
        [True, True, False],
        [False, True, False],
        [False, False, True],
        [False, True, True],
        [False, True, True],
    ]


def test_a_robot_left_out_has_no_neighbours_and_is_nobodys():
    """A hexagonal patch without its centre: each ring robot's triangle is itself and its two ring
    neighbours (sides 1, 1, sqrt 3): error sqrt((sqrt 3 - 1)^2 / 3) = (sqrt 3 - 1) / sqrt 3."""
    a = np.arange(6) * np.pi / 3
    xy = np.vstack([[np.nan, np.nan], np.column_stack([np.cos(a), np.sin(a)])])
    errors, counts = m.lattice_errors(xy, d_u=1.0, d_max=1.8)
    assert counts.tolist() == [0] + [2] * 6
    assert np.isnan(errors[0])
    assert errors[1:] == pytest.approx([(math.sqrt(3) - 1) / math.sqrt(3)] * 6)  # 0.4226
    # with the centre there, every triangle is a lattice cell: 0
    full, _ = m.lattice_errors(np.vstack([[0.0, 0.0], xy[1:]]), d_u=1.0, d_max=1.8)
    assert full == pytest.approx([0.0] * 7, abs=1e-12)


def test_nearest_robot_and_centroid_leave_robots_not_in_the_world_out():
    robots = np.array([[[0.0, 0.0], [np.nan, np.nan], [3.0, 4.0]]])
    targets = np.array([[[0.0, 1.0]]])
    assert m.nearest_robot_distance(robots, targets)[0, 0] == pytest.approx(1.0)
    assert np.isnan(m.nearest_robot_distance(robots[:, 1:2], targets)[0, 0])
    dist, count = m.centroid_distances(robots, targets, np.array([[0, -1, 0]]))
    assert count[0, 0] == 2 and dist[0, 0] == pytest.approx(math.hypot(1.5, 1.0))  # centroid (1.5, 2)


def test_robot_names_and_kill_times():
    assert [robot_index(x) for x in ("robot_3", "/robot_12", 4, "5", "robotx", -1, True)] == [
        3,
        12,
        4,
        5,
        None,
        None,
        None,
    ]
    faults = [
        {
            "kind": "kill",
            "names": ["robot_1", "robot_2"],
            "robot_indices": [1, 2],
            "start": 2.0,
            "end": None,
            "applied_tick": 41,
        },
        {"kind": "freeze", "names": ["robot_3"], "robot_indices": [3], "start": 6.0, "end": 7.0, "applied_tick": None},
        {
            "kind": "ir_dropout",
            "names": ["robot_0"],
            "robot_indices": [0],
            "start": 1.0,
            "end": 2.0,
            "applied_tick": None,
        },
    ]
    # robot_1's death is in dead_robots; robot_2's is not: the applied tick (41 / 20 Hz)
    assert out_of_swarm(faults, {"robot_1": 2.2}, 20.0) == [(1, 2.2, None), (2, 2.05, None), (3, 6.0, 7.0)]


# ---------------------------------------------------------------------------------------------
# the report on a bag with faults

TICK = 0.05
S3 = math.sqrt(3) / 2


def rhombus_truth():
    """Four robots as two equilateral triangles of side d_u = 1 (A, B, C and B, C, D: every
    robot's error 0). robot_1 (B) is killed at 2 s and its body stays; the working A, C, D
    then form sides 1, 1, sqrt 3: error (sqrt 3 - 1) / sqrt 3 each, until D steps to the other
    side of A-C at 5 s (A, C, D equilateral: 0). robot_3 (D) is frozen over [6, 7] s (A and C
    alone: one link of 1 m, error 0); robot_4 is added at 8 s far away (isolated: left out)."""
    t = np.arange(201) * TICK
    A, B, C = (0.0, 0.0), (1.0, 0.0), (0.5, S3)
    robots = []
    for k in range(len(t)):
        D = (1.5, S3) if k < 100 else (-0.5, S3)
        rows = [A, B, C, D] + ([(5.0, 5.0)] if k >= 160 else [])
        robots.append(np.array([[x, y, 0.0] for x, y in rows]))
    targets = [np.array([[7.0, 7.0, 0.0]])] * len(t)
    return t, robots, targets


def write_bag(path: Path, t, robots, targets) -> None:
    from mcap.writer import Writer
    from rosbags.typesys import Stores, get_typestore

    ts = get_typestore(Stores.ROS2_JAZZY)
    h = _writer_helpers(ts)
    path.mkdir(parents=True, exist_ok=True)
    with open(path / "run_0.mcap", "wb") as f:
        w = Writer(f)
        w.start(profile="ros2", library="test")
        msgdef, _ = ts.generate_msgdef("geometry_msgs/msg/PoseArray", ros_version=2)
        schema = w.register_schema("geometry_msgs/msg/PoseArray", "ros2msg", msgdef.encode())
        chans = {name: w.register_channel(name, "cdr", schema) for name in ("/world/robots", "/world/targets")}
        for k, tk in enumerate(t):
            ns = int(round(tk * 1e9))
            for name, rows in (("/world/robots", robots[k]), ("/world/targets", targets[k])):
                msg = h["pose_array"](ns, rows)
                w.add_message(chans[name], ns, bytes(ts.serialize_cdr(msg, "geometry_msgs/msg/PoseArray")), ns)
        w.finish()


FAULTS = [
    {"kind": "kill", "robots": ["robot_1"], "start": 2.0, "end": None, "value": None},
    {"kind": "freeze", "robots": [3], "start": 6.0, "end": 7.0, "value": None},
    {"kind": "add", "robots": ["robot_4"], "start": 8.0, "end": None, "value": None},
]


@pytest.fixture(scope="module")
def fault_bag(tmp_path_factory):
    path = tmp_path_factory.mktemp("faults") / "run"
    write_bag(path, *rhombus_truth())
    (path / "scenario.yaml").write_text("name: synthetic\nrobots:\n  count: 4\n")
    summary = {
        "faults": [dict(f, applied_tick=int(round(f["start"] / TICK))) for f in FAULTS],
        "dead_robots": {"robot_1": 2.0},
    }
    (path / "summary.json").write_text(json.dumps(summary))
    return path


def test_the_loader_pads_robots_added_mid_run(fault_bag):
    run = load_run(fault_bag)
    assert run.robots.shape == (201, 5, 3)
    assert np.isnan(run.robots[:160, 4]).all() and run.robots[160:, 4, :2] == pytest.approx(
        np.tile([5.0, 5.0], (41, 1))
    )
    assert np.isfinite(run.robots[:, :4]).all()


def test_report_gives_each_faults_recovery_and_marks_the_figures(fault_bag, tmp_path):
    out = tmp_path / "report"
    table = format_table(make_report(fault_bag, out))
    report = json.loads((out / "report.json").read_text())
    faults = report["faults"]
    assert faults["source"] == "summary.json (world_sim)" and faults["threshold"] == 0.1 and faults["hold_s"] == 2.0
    kill, freeze, add = faults["events"]
    e = (math.sqrt(3) - 1) / math.sqrt(3)
    assert kill["kind"] == "kill" and kill["applied_s"] == pytest.approx(2.0)
    assert kill["recovery_s"] == pytest.approx(3.0, abs=1e-6)  # D in place at 5 s (tick 100)
    assert kill["recovered_at_s"] == pytest.approx(5.0, abs=1e-6)
    # every working robot has the same error here: the p95 (what recovery is judged on) is the mean
    assert kill["peak_p95_after"] == pytest.approx(e) and kill["peak_mean_after"] == pytest.approx(e)
    assert kill["recovery_mean_s"] == pytest.approx(3.0, abs=1e-6)
    assert kill["below_to_the_end_s"] == pytest.approx(3.0, abs=1e-6)  # and it stays below to the end
    assert kill["p95_before"] == pytest.approx(0.0, abs=1e-12) and kill["converged_before_s"] == 0.0
    assert kill["working_robots_before"] == 4 and kill["working_robots_after"] == 3
    assert kill["recovery_with_bodies_s"] == 0.0  # with B's body a neighbour, A, B, C stay a cell
    assert kill["contacts_with_its_robots"] == 0
    assert freeze["recovery_s"] == 0.0 and freeze["working_robots_after"] == 2  # A, C: one 1 m link each
    # robot_4 works from 8 s on, isolated (no lattice error: left out of the mean)
    assert add["recovery_s"] == 0.0 and add["working_robots_after"] == 4
    assert faults["working_robots_final"] == 4  # A, C, D (D thawed at 7 s) and robot_4
    assert report["summary"]["fault_recovery_s"] == [pytest.approx(3.0, abs=1e-6), 0.0, 0.0]
    # the table lists them
    assert "kill r1" in table and "freeze r3" in table and "add r4" in table
    assert "3.00" in table
    # the lattice of every body: robot_4 is isolated from when it came, and not counted before
    assert report["lattice"]["isolated_robot_ticks"] == 41
    assert "lattice_error.png" in report["plots"] and "trajectories.png" in report["plots"]


def test_faults_come_from_scenario_yaml_without_a_summary(tmp_path):
    path = tmp_path / "run"
    write_bag(path, *rhombus_truth())
    import yaml

    # what the launcher writes (Scenario.to_dict()): read as a plain mapping
    (path / "scenario.yaml").write_text(yaml.safe_dump({"name": "synthetic", "faults": FAULTS[:1] + [{"kind": "x"}]}))
    run = load_run(path)
    faults, dead, source, problems = read_faults(run)
    assert source == "scenario.yaml" and dead == {}
    assert [f["kind"] for f in faults] == ["kill"] and faults[0]["robot_indices"] == [1]
    assert problems == ["fault 1 (scenario.yaml): start is not a number: None; left out"]


@pytest.mark.proc  # the command line in a child process
def test_a_bag_without_faults_has_an_empty_faults_section(tmp_path):
    path = tmp_path / "run"
    write_bag(path, *rhombus_truth())
    proc = run_cli(path, "--no-plots", "--json-only")
    assert proc.returncode == 0, proc.stderr[-3000:]
    report = json.loads(proc.stdout)
    assert report["faults"]["events"] == [] and report["faults"]["source"].startswith("none")
    assert report["summary"]["fault_recovery_s"] == []

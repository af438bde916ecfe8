"""Issue 11 "Show it with" Kill and Freeze, reduced for CI, on the floor: config/faults_kill.yaml and
config/faults_freeze.yaml with 5 robots (bench/bench_faults.py --reduced), robot_2 killed (or frozen)
at 12 s of 30, judged by the report's faults section and world_sim's contact counters: the working
robots' lattice error is back below 0.10 (and stays below it for 2 s) within 30 simulated seconds of
the fault, and no robot touched another robot, a wall or a target.

What runs: ``bench_faults.py --reduced --floor``, each run stepped by bench/floor.py (the world and the
5 robots' eight nodes' core work in one process, the faults applied as world_sim applies them) and
judged by the same report code as a graph run (bench/floor_report.py writes world_sim's summary of it).
Why it stands for the graph: the floor's faults are world_sim's bit for bit, which test_faults_launch
shows on its own launcher runs (a kill, a freeze and an add: the same ground-truth digest), and the
floor's figures of these two runs are those measured on the graph (below). What only the graph can
show (the launcher's SIGKILL, the barrier giving up on no frozen robot, the report of a recorded bag
marking the faults) test_faults_launch asserts on those runs. Two graph runs of 30 s cost about
4 core-minutes; the floor's under 1.

The full demonstration (12 robots, 3 killed) is the benchmark itself.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

#: the reduced runs' fault time (bench_faults.REDUCED)
FAULT_AT = 12.0

# two 30 s runs of 5 robots on the floor: under a CPU minute, several wall minutes when loaded
pytestmark = [pytest.mark.timeout(1800)]


@pytest.fixture(scope="module")
def floor(tmp_path_factory):
    out = tmp_path_factory.mktemp("bench_faults_floor")
    proc = subprocess.run(
        [sys.executable, str(ROOT / "bench" / "bench_faults.py"), "--reduced", "--floor", "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=1500,
    )
    assert proc.returncode == 0, f"bench_faults exit {proc.returncode}\n{proc.stdout[-3000:]}\n{proc.stderr[-3000:]}"
    return json.loads(proc.stdout.strip().splitlines()[-1]), out


#: measured on the merged code (seed 1, 5 robots, fault at 12 s of 30), on the graph and the floor alike:
#: kill peak p95 0.42, freeze 0.37, neither back below 0.10 by 30 s, and one robot-target contact in each
#: run. The survivors cannot tell a dead or frozen body from a neighbour (no identifiers), so they keep it
#: in their lattice (judged with the bodies as neighbours the error stays below 0.10:
#: recovery_with_bodies_s 0), and with 4 working robots there is no lattice of their own to fall back on.
#: The full 12-robot demonstration (bench/bench_faults.py) recovers in 8.3 s (kill 3) and 0 s (freeze)
#: with no contact.
REDUCED_SHORTFALL = pytest.mark.xfail(
    strict=True,
    reason="5-robot reduced run: the survivors keep the faulted body in their lattice (issue 11 open)",
)


@pytest.mark.parametrize(
    "kind", [pytest.param("kill", marks=REDUCED_SHORTFALL), pytest.param("freeze", marks=REDUCED_SHORTFALL)]
)
def test_the_working_robots_recover_within_30_s_without_contact(floor, kind):
    figures, out = floor
    r = figures[kind]
    assert r["converged_s"] is not None, f"{kind}: the lattice had not converged before the fault: {r}"
    assert r["recovery_s"] is not None and r["recovery_s"] <= 30.0, f"{kind}: {r}"
    assert r["contacts"] == 0 and r["contacts_with_faulted"] == 0, f"{kind}: {r}"


def test_the_fault_took_effect_and_the_report_marks_it(floor):
    """The runs the figures above judge had their fault, where the report looks for it; nobody touched
    the faulted robot (measured: contacts_with_faulted 0 in both)."""
    figures, out = floor
    summary = json.loads((out / "kill" / "summary.json").read_text())
    assert summary["dead_robots"] == {"robot_2": pytest.approx(FAULT_AT)}
    assert [f["applied_tick"] for f in summary["faults"]] == [int(FAULT_AT * 20)]
    for kind in ("kill", "freeze"):
        assert figures[kind]["robots"] == 5 and figures[kind]["contacts_with_faulted"] == 0, figures[kind]
        assert figures[kind]["converged_s"] is not None and figures[kind]["converged_s"] < FAULT_AT, figures[kind]
    report = json.loads((out / "kill" / "report" / "report.json").read_text())
    (event,) = report["faults"]["events"]
    assert event["kind"] == "kill" and event["working_robots_after"] == 4 and event["applied_s"] == FAULT_AT
    frozen = json.loads((out / "freeze" / "summary.json").read_text())
    assert frozen["dead_robots"] == {} and frozen["faults"][0]["kind"] == "freeze"

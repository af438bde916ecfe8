"""Faults benchmark (issue 11 "Show it with": Kill and Freeze): recorded swarm_launch runs of
config/faults_kill.yaml (3 of 12 robots killed once the lattice has converged) and
config/faults_freeze.yaml (one of 12 frozen), judged by the report's faults section
(swarm_tracking.report.sections.faults) and world_sim's contact counters.

Per run:
- ``converged_s``: when the working robots' mean lattice error fell below 0.05 and stayed below
  it until the fault (the report's ``converged_before_s``);
- ``recovery_s``: seconds from the fault until the per-tick 95th percentile of the working robots'
  lattice errors (on their own lattice: dead or frozen bodies are not neighbours) is below 0.10 and
  stays below it for 2 s (None: not recovered); ``recovery_mean_s`` the same on the per-tick mean,
  ``recovery_with_bodies_s`` with every body in the world as a neighbour (what the robots' IR sees);
- ``below_to_the_end_s``: from the fault until that p95 stays below 0.10 to the end of the run;
- ``peak``: the largest per-tick p95 between the fault and the recovery;
- ``contacts``: world_sim's contact counters over the whole run (summary.json: robot-robot pairs,
  robot-wall, robot-target, every physics substep); ``contacts_with_faulted``: robot-robot
  contacts of the killed / frozen robots (world_sim's per-robot counter);
- ``wall_s`` and world_sim's real-time factor.

``--reduced`` runs the CI version (test/test_fault_recovery.py): 5 robots in a 2.2 m box, robot_2
killed (or frozen) at 12 s, 30 s in all. Targets (issue 11): recovery below 0.10 within 30 s, no contact.

``--floor`` steps each run on the floor instead of the graph (bench/floor_report.py: the same world and
the same eight nodes' core work in one process, bit for bit with the graph, faults included: the
reduced kill and freeze runs of seed 1 have the graph's ground-truth digest, and test/test_faults_launch.py
checks a kill, a freeze and an add) and judges it by the same report sections (test/test_fault_recovery.py);
no processes, no bag, no late ticks to count (0), wall_s is the floor's.

    .venv/bin/python bench/bench_faults.py [--only kill freeze] [--seed 1] [--reduced] [--floor] [--out DIR]
        [--keep] [--measure-only]

Prints a table, and as the very last line one JSON object:
``{"kill": {"recovery_s", "contacts", "converged_s", ...}, "freeze": {...}}``.
"""

from __future__ import annotations

import argparse
import json
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(Path(__file__).resolve().parent))
SCENARIOS = {"kill": ROOT / "config" / "faults_kill.yaml", "freeze": ROOT / "config" / "faults_freeze.yaml"}
#: the CI version: fewer robots, one fault, a shorter run (test/test_fault_recovery.py)
#: (a smaller placement box keeps the density of the 12-robot scenario: 5 robots in 2.2 m x 2.2 m; measured
#: with 6 robots, 40 s: ~180 s of CPU per run over all processes, too much for CI's ~3 min on two cores)
REDUCED = {
    kind: {
        "robots": 5,
        "duration": 30.0,
        "placement_box": [1.9, 1.9, 4.1, 4.1],
        "faults": [{"kind": kind, "robots": ["robot_2"], "start": 12.0}],
    }
    for kind in ("kill", "freeze")
}
#: issue 11: back below 0.10 within this many simulated seconds
RECOVERY_TARGET_S = 30.0


def swarm_launch() -> str:
    found = Path(sys.executable).parent / "swarm_launch"
    return str(found) if found.exists() else (shutil.which("swarm_launch") or "swarm_launch")


def scenario_file(kind: str, reduced: bool, out: Path) -> Path:
    """The scenario of ``kind``: config/faults_<kind>.yaml, or for ``reduced`` a copy of it with the
    CI version's robot count, duration and fault (written into ``out``)."""
    if not reduced:
        return SCENARIOS[kind]
    data = yaml.safe_load(SCENARIOS[kind].read_text())
    change = REDUCED[kind]
    data["name"] = f"{data['name']}_reduced"
    data["duration"] = change["duration"]
    data.setdefault("robots", {})["count"] = change["robots"]
    data["robots"]["placement_box"] = change["placement_box"]
    data["faults"] = change["faults"]
    path = out / f"faults_{kind}_reduced.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


def run_one(kind: str, out: Path, seed: int, reduced: bool, extra: list[str]) -> dict:
    """One recorded run of ``kind`` (kill | freeze), reported; returns its figures."""
    bag = out / kind
    if bag.exists():
        shutil.rmtree(bag)
    scenario = scenario_file(kind, reduced, out)
    # a generous barrier timeout: on a loaded machine a slow tick must stay slow, not late
    cmd = [swarm_launch(), "--scenario", str(scenario), "--seed", str(seed), "--record", str(bag), "--quiet"]
    cmd += ["--images", "none", "--set", "lockstep_timeout=60", *extra]
    started = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, start_new_session=True)
    wall = time.perf_counter() - started
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} exited {proc.returncode}:\n{proc.stdout[-2000:]}\n{proc.stderr[-2000:]}")
    return {**measure(bag), "wall_s": round(wall, 1)}


def floor_one(kind: str, out: Path, seed: int, reduced: bool) -> dict:
    """One run of ``kind`` on the floor (module docstring), judged as :func:`measure` judges a graph run."""
    from floor_report import floor_report

    from swarm_tracking.core.scenario import load_scenario

    run_dir = out / kind
    if run_dir.exists():
        shutil.rmtree(run_dir)
    scenario = load_scenario(str(scenario_file(kind, reduced, out)), {"seed": seed})
    started = time.perf_counter()
    report, summary = floor_report(scenario, scenario.tick_count, run_dir)
    return {**figures(report, summary), "wall_s": round(time.perf_counter() - started, 1)}


def measure(bag: Path) -> dict:
    """The figures of a finished run directory (its bag, summary.json, scenario.yaml)."""
    from swarm_tracking.report.cli import make_report

    report = make_report(bag, plots=True)
    return figures(report, json.loads((bag / "summary.json").read_text()))


def figures(report: dict, summary: dict) -> dict:
    """The figures of a run from its report and world_sim's summary (module docstring)."""
    events = report["faults"]["events"]
    if not events:
        raise RuntimeError(f"{report.get('bag')}: the report found no fault ({report['faults']['source']})")
    fault = events[0]
    robots = summary.get("robots") or []
    contacts = {"robot_robot": 0, "robot_wall": 0, "robot_target": 0}
    faulted = set(fault.get("names") or [])
    with_faulted = 0
    for r in robots:
        c = r.get("contacts") or {}
        contacts["robot_robot"] += int(c.get("robot", 0))
        contacts["robot_wall"] += int(c.get("wall", 0))
        contacts["robot_target"] += int(c.get("target", 0))
        if r.get("name") in faulted:
            with_faulted += int(c.get("robot", 0))
    contacts["robot_robot"] //= 2  # each robot of a pair counts it
    return {
        "fault": fault["label"],
        "fault_at_s": fault["start"],
        "robots": len(robots),
        "converged_s": fault["converged_before_s"],
        "recovery_s": fault["recovery_s"],
        "below_to_the_end_s": fault["below_to_the_end_s"],
        "recovery_mean_s": fault["recovery_mean_s"],
        "recovery_with_bodies_s": fault["recovery_with_bodies_s"],
        "peak": fault["peak_p95_after"],
        "p95_before": fault["p95_before"],
        "working_after": fault["working_robots_after"],
        "contacts": sum(contacts.values()),
        "contacts_by_kind": contacts,
        "contacts_with_faulted": with_faulted,
        "ticks": summary.get("ticks"),
        "late_ticks": sum(int(r.get("late_ticks") or 0) for r in robots),
        "dead_robots": summary.get("dead_robots"),
        "real_time_factor": summary.get("real_time_factor"),
        "report": str(Path(report["out"])) if "out" in report else None,
    }


def _f(v, fmt=".2f") -> str:
    return "-" if v is None else format(v, fmt)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--only", nargs="+", choices=sorted(SCENARIOS), default=["kill", "freeze"])
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--reduced", action="store_true", help="the CI version: 5 robots, one fault at 12 s, 30 s")
    p.add_argument("--floor", action="store_true", help="step the runs on the floor (bench/floor_report.py)")
    p.add_argument("--out", default=None, help="run directories (default: a temporary directory, removed)")
    p.add_argument("--keep", action="store_true", help="keep the temporary run directories")
    p.add_argument("--set", action="append", default=[], help="KEY=VALUE passed to swarm_launch --set")
    p.add_argument(
        "--measure-only", action="store_true", help="no runs: measure the finished run directories in --out again"
    )
    options = p.parse_args(argv)
    if options.measure_only and not options.out:
        p.error("--measure-only needs --out DIR (the run directories to measure)")
    out = Path(options.out) if options.out else Path(tempfile.mkdtemp(prefix="bench_faults_"))
    out.mkdir(parents=True, exist_ok=True)
    extra = [a for s in options.set for a in ("--set", s)]
    results = {}
    try:
        for kind in options.only:
            if options.measure_only:
                results[kind] = {**measure(out / kind), "wall_s": 0.0}
            elif options.floor:
                results[kind] = floor_one(kind, out, options.seed, options.reduced)
            else:
                results[kind] = run_one(kind, out, options.seed, options.reduced, extra)
    finally:
        if not options.out and not options.keep:
            shutil.rmtree(out, ignore_errors=True)
    print(
        f"{'run':<8} {'fault':<24} {'at s':>6} {'robots':>6} {'conv. s':>8} {'recov. s':>9} {'to end':>7} "
        f"{'mean rec':>9} {'bodies':>7} {'peak':>6} {'contacts':>9} {'w/ faulted':>10} {'late':>5} {'RTF':>5} "
        f"{'wall s':>7}"
    )
    for kind, r in results.items():
        print(
            f"{kind:<8} {r['fault']:<24} {r['fault_at_s']:6.1f} {r['robots']:6d} {_f(r['converged_s']):>8} "
            f"{_f(r['recovery_s']):>9} {_f(r['below_to_the_end_s']):>7} {_f(r['recovery_mean_s']):>9} "
            f"{_f(r['recovery_with_bodies_s']):>7} "
            f"{_f(r['peak'], '.3f'):>6} {r['contacts']:9d} {r['contacts_with_faulted']:10d} {r['late_ticks']:5d} "
            f"{_f(r['real_time_factor']):>5} {r['wall_s']:7.1f}"
        )
    print(
        f"recovery: working robots' lattice error p95 back below 0.10 for 2 s (target: within "
        f"{RECOVERY_TARGET_S:g} s); contacts: world_sim's counters (target 0)"
        + (f"; run directories in {out}" if options.out or options.keep else "")
    )
    keys = ("recovery_s", "contacts", "converged_s", "below_to_the_end_s", "recovery_mean_s")
    keys += ("recovery_with_bodies_s", "peak")
    keys += ("contacts_with_faulted", "robots", "late_ticks", "real_time_factor", "wall_s")
    print(json.dumps({kind: {k: r[k] for k in keys} for kind, r in results.items()}))
    return 0


if __name__ == "__main__":
    sys.exit(main())

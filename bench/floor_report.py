"""The report of a run stepped on the floor (bench/floor.py) instead of the graph: the same ground
truth, judged by the same code (swarm_tracking.report.compute), for tests and benchmarks that judge a
long run by its ground-truth metrics only (lattice, tracking, safety, faults).

bench/floor.py steps the same world and the same eight nodes' core work in one process, bit for bit
with the lockstep graph (test/test_floor_matches_graph.py: world_sim's ground-truth digest, also on
three_targets, a kill and a freeze). So its per-tick ground truth is what a recorded run's
/world/robots and /world/targets hold (every stamp from 0 to the end, x and y as float64), and the
report's lattice, tracking, safety and faults sections computed from it are the graph run's. What a
bag has and the floor has not (the robots' own topics: estimation, servo, compute, the recorder's
metadata) the report skips and says so, as for any bag without them.

:func:`floor_run` writes what world_sim and the launcher leave beside a bag (``summary.json`` in
world_sim's shape with the floor's contact counters, clearances, faults and dead robots;
``scenario.yaml``), so the report reads its faults and contacts where it reads a graph run's.

    python bench/floor_report.py [--scenario default] [--robots N] [--seed 1] [--ticks T] [--fault K:R@T]
        [--out DIR] [--plots]

prints the report's table (swarm_report's), then as its last line the report's ``summary`` as JSON.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml

sys.path.insert(0, str(Path(__file__).resolve().parent))

from floor import run_floor  # noqa: E402

from swarm_tracking.core.run_summary import MinClearance, robot_entry, target_entry  # noqa: E402
from swarm_tracking.core.scenario import Scenario  # noqa: E402
from swarm_tracking.interfaces import SCENARIO_FILE, SUMMARY_FILE, robot_namespace  # noqa: E402
from swarm_tracking.report import compute as comp  # noqa: E402
from swarm_tracking.report.load import Run  # noqa: E402

#: the report's ``scenario.source`` and ``bag`` say the run was the floor's
SOURCE = "bench/floor.py (the floor: no bag)"


def robot_name(index: int) -> str:
    """A robot's name in world_sim's summary: its namespace without the leading slash."""
    return robot_namespace(index).lstrip("/")


def floor_run(scenario: Scenario, ticks: int, out: Path) -> tuple[Run, dict]:
    """Step the floor ``ticks`` ticks; write ``out``/summary.json (world_sim's shape) and
    ``out``/scenario.yaml; return the ground truth as the report's :class:`Run` and the summary."""
    out.mkdir(parents=True, exist_ok=True)
    started = time.monotonic()
    r = run_floor(scenario, ticks, per_tick=True)
    world = r["world"]
    tick_ns = round(1e9 / float(scenario.tick_rate))
    clear = MinClearance()
    for row in r["min_clearances"]:
        clear.update(row)
    target_xy, _ = world.targets_at()
    n = world.robot_count
    summary = {
        "scenario": scenario.name,
        "source": SOURCE,
        "mode": "lockstep",
        "seed": scenario.seed,
        "ticks": ticks,
        "sim_time": ticks * tick_ns * 1e-9,
        "wall_time": time.monotonic() - started,
        "ground_truth_sha256": r["ground_truth_sha256"],
        "min_clearance": clear.as_dict(),
        "robots": [
            robot_entry(
                robot_name(i),
                world.poses()[i],
                world.distance_travelled[i],
                (world.contacts.robot_robot[i], world.contacts.robot_wall[i], world.contacts.robot_target[i]),
                ticks,  # the floor's chain answers every tick it runs
                0,  # and is never late
                {},
            )
            for i in range(n)
        ],
        "targets": [target_entry(t.appearance, xy) for t, xy in zip(scenario.targets, target_xy)],
        "faults": [
            {**fault.to_dict(), "applied_tick": tick} for fault, tick in zip(scenario.faults, r["fault_applied_tick"])
        ],
        "dead_robots": {robot_name(i): t_ns * 1e-9 for i, t_ns in sorted(r["dead_ns"].items())},
    }
    (out / SUMMARY_FILE).write_text(json.dumps(summary, indent=2) + "\n")
    (out / SCENARIO_FILE).write_text(yaml.safe_dump(scenario.to_dict(), sort_keys=False))
    truth_ns = tick_ns * np.arange(len(r["robots"]), dtype=np.int64)
    run = Run(
        path=out,
        files=[],
        topics={},
        truth_ns=truth_ns,
        robots=r["robots"],
        targets=r["targets"],
        robot={},
        diagnostics=[],
        clock=None,
        recorder_metadata=None,
        dropped={},
        truncated=False,
        notes=[f"ground truth stepped by {SOURCE}"],
    )
    return run, summary


def floor_report(scenario: Scenario, ticks: int, out: Path, plots: bool = False) -> tuple[dict, dict]:
    """The report (swarm_tracking.report.compute, as swarm_report computes it from a bag) of ``ticks``
    ticks of ``scenario`` on the floor, and world_sim's summary of them; the report also into
    ``out``/report/report.json, with ``plots`` the report's figures of ground truth beside it."""
    from swarm_tracking.report import rundir
    from swarm_tracking.report.cli import _jsonable

    run, summary = floor_run(scenario, ticks, out)
    report, derived = comp.compute(run, scenario, SOURCE)
    report["plots"] = []
    report_dir = rundir.default_out_dir(out)
    report_dir.mkdir(exist_ok=True)
    if plots:
        from swarm_tracking.report import plots as plotting

        sv = comp.scenario_values(scenario)
        report["plots"] = [p.name for p in plotting.all_plots(run, derived, report, sv, report_dir, 9)]
    rundir.write_report(report_dir, _jsonable(report))
    return report, summary


def main() -> None:
    from swarm_tracking.core.scenario import load_scenario
    from swarm_tracking.launcher.cli import with_cli_faults
    from swarm_tracking.report.cli import _jsonable, format_table

    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--scenario", default="default", help="scenario name or YAML path (default 'default')")
    parser.add_argument("--robots", type=int, default=None, help="robot count (default: the scenario's)")
    parser.add_argument("--seed", type=int, default=1, help="scenario seed (default 1)")
    parser.add_argument("--ticks", type=int, default=None, help="ticks to step (default: the scenario's duration)")
    parser.add_argument("--fault", action="append", default=[], metavar="KIND:ROBOTS@T", help="swarm_launch's --fault")
    parser.add_argument("--out", default=None, help="run directory (default: a temporary one)")
    parser.add_argument("--plots", action="store_true", help="draw the report's ground-truth figures")
    options = parser.parse_args()
    overrides = {"seed": options.seed} | ({} if options.robots is None else {"robots.count": options.robots})
    scenario = with_cli_faults(load_scenario(options.scenario, overrides), options.fault)
    ticks = options.ticks if options.ticks is not None else scenario.tick_count
    out = Path(options.out) if options.out else Path(tempfile.mkdtemp(prefix="floor_report_"))
    report, _ = floor_report(scenario, ticks, out, plots=options.plots)
    print(format_table(report))
    print(json.dumps(_jsonable(report["summary"])))


if __name__ == "__main__":
    main()

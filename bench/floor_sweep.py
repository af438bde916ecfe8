"""One setting across seeds and scenarios on the exact floor, side by side with the defaults (issue 10).

Runs bench/floor_tracking.py's judge (``floor_tracking.run``: bench/floor.py's chain, whose ground
truth is the launcher's bit for bit, judged with the report's metrics) for each run spec, once with
the node parameter overrides given and, with ``--baseline``, once without, in ``--jobs`` processes.
This is how docs/algorithms.md C.5's tables were made ("What lands is also run on scenarios
outside the repo, with other seeds, robot counts and target paths"): a setting that helps one
seed is seen against the others at once.

    python bench/floor_sweep.py [RUN ...] [--set node.param=value ...] [--baseline] [--jobs 2]

A RUN is ``SCENARIO:SEEDS[@TICKS][xROBOTS]``: ``default:1,2,3`` (60 s each), ``one_slow_target:2@600``
(test_swarm_e2e's slow-target run, 30 s), ``default:1x9`` (9 robots), ``three_targets:1,2,3``. Default
runs: ``default:1,2,3 one_slow_target:2@600``. A ``--set`` is floor_tracking's (``node.param=value``);
for swarm_launch the same setting is ``--set robot_parameters.node.param=value``.

Prints one row per run: the lattice's convergence time (or ``never`` and the final mean), each
target's nearest robot at p95 from 15 s after acquisition and the share of ticks it was kept within a
robot's sensing boundary, the contacts (robot-target / robot-wall / robot-robot), and at the last tick
the swarm's centroid to the first target, its nearest robot and the mean distance over the start's
(test_swarm_e2e's slow-target figures). Then, as its last line, one JSON object ``{"overrides": {..},
"runs": [{"run", "setting", "convergence_s", "final_mean", "mean_after_30", "p95", "kept",
"contacts", "final"}, ...]}``.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing
import re
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

_RUN = re.compile(r"^(?P<scenario>[^:]+):(?P<seeds>\d+(?:,\d+)*)(?:@(?P<ticks>\d+))?(?:x(?P<robots>\d+))?$")
DEFAULT_RUNS = ("default:1,2,3", "one_slow_target:2@600")


def parse_runs(specs: list[str]) -> list[dict]:
    """``SCENARIO:SEEDS[@TICKS][xROBOTS]`` strings -> one dict per seed; a malformed spec names itself."""
    runs = []
    for spec in specs:
        match = _RUN.match(spec)
        if match is None:
            raise SystemExit(
                f"run {spec!r}: expected SCENARIO:SEEDS[@TICKS][xROBOTS], e.g. default:1,2,3 or default:1x9"
            )
        for seed in match["seeds"].split(","):
            runs.append(
                {
                    "scenario": match["scenario"],
                    "seed": int(seed),
                    "ticks": int(match["ticks"] or 1200),
                    "robots": None if match["robots"] is None else int(match["robots"]),
                }
            )
    return runs


def label(run: dict) -> str:
    robots = "" if run["robots"] is None else f"x{run['robots']}"
    return f"{run['scenario']}:{run['seed']}@{run['ticks']}{robots}"


def one_run(job: tuple[dict, dict]) -> dict:
    """floor_tracking.run of one run spec with ``overrides``: the figures of a row."""
    import floor_tracking

    from swarm_tracking.core.scenario import load_scenario

    run, overrides = job
    scenario_overrides = {"seed": run["seed"]} | ({} if run["robots"] is None else {"robots.count": run["robots"]})
    scenario = load_scenario(run["scenario"], scenario_overrides)
    overrides = {node: dict(values) for node, values in overrides.items()}
    # the shadow EKF never reaches control: leaving it out changes no figure and halves the estimator's cost
    overrides.setdefault("nekf_estimator", {}).setdefault("shadow_ekf", False)
    r = floor_tracking.run(scenario, run["ticks"], overrides)
    return {
        "run": label(run),
        "convergence_s": r["convergence_s"],
        "final_mean": r["final_mean"],
        "mean_after_30": r["mean_after_30"],
        "p95": [t["p95"] for t in r["targets"]],
        "kept": [t["kept"] for t in r["targets"]],
        "contacts": [r["contacts_robot_target"], r["contacts_robot_wall"], r["contacts_robot_robot"]],
        "final": r["final"],
    }


def row(result: dict) -> str:
    c = result["convergence_s"]
    converged = f"never ({result['final_mean']:.3f})" if c is None else f"{c:.2f} s"
    p95 = " / ".join("-" if v is None else f"{v:.3f}" for v in result["p95"])
    kept = " / ".join("-" if v is None else f"{100 * v:.0f}" for v in result["kept"])
    f = result["final"]
    final = f"{f['centroid_m'][0]:.2f} / {f['nearest_m'][0]:.3f} / {f['mean_ratio'][0]:.3f}" if f["centroid_m"] else "-"
    contacts = "/".join(str(n) for n in result["contacts"])
    return f"{result['run']:28s} {result['setting']:8s} {converged:15s} {p95:23s} {kept:14s} {contacts:8s} {final}"


def main() -> None:
    import floor_tracking

    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("runs", nargs="*", default=list(DEFAULT_RUNS), metavar="RUN")
    parser.add_argument("--set", action="append", default=[], metavar="NODE.PARAM=VALUE", help="a node parameter")
    parser.add_argument("--baseline", action="store_true", help="also run each spec with the defaults")
    parser.add_argument("--jobs", type=int, default=2, help="processes (default 2)")
    options = parser.parse_args()
    overrides = floor_tracking.parse_overrides(options.set)
    runs = parse_runs(options.runs)
    settings = [("set" if overrides else "defaults", overrides)]
    if options.baseline and overrides:
        settings.append(("defaults", {}))
    jobs = [(run, values) for run in runs for _, values in settings]
    names = [name for _ in runs for name, _ in settings]
    # spawn: each worker imports torch afresh (a fork of a process with torch's threads can hang)
    with multiprocessing.get_context("spawn").Pool(max(1, options.jobs)) as pool:
        results = pool.map(one_run, jobs, chunksize=1)
    for name, result in zip(names, results):
        result["setting"] = name
    print(f"floor_sweep: overrides {overrides}")
    print(
        f"{'run':28s} {'setting':8s} {'converged':15s} {'p95 per target (m)':23s} {'kept (%)':14s} "
        f"{'contacts':8s} last tick: centroid / nearest / mean ratio (first target)"
    )
    for result in results:
        print(row(result))
    print(json.dumps({"overrides": overrides, "runs": results}))


if __name__ == "__main__":
    main()

"""NEKF against the plain EKF in the running swarm, from one run each (issue 10 §4, §5).

nekf_estimator runs the plain EKF beside the NEKF on the same inputs (parameter ``shadow_ekf``,
default on) and publishes it on ``odom_ekf`` / ``tracking/target_estimate_ekf``; the report's
estimation section measures both against ground truth (``plain_ekf_baseline``, ``nekf_over_ekf``).
So one default run gives the NEKF and the EKF with the mismatch on, and one ``mismatch.enabled=false``
run both without: the ratios need no paired ``swarm.filter=ekf`` runs (bench_tracking's ``ekf`` and
``ekf_nomis`` variants stay, as the closed-loop comparison: there the EKF also steers the robots).

bench/bench_tracking.py calls :func:`shadow_metrics` from ``measure`` and :func:`ratios` from
``summarize``. Run alone it runs only the two variants it needs (through bench_tracking) and prints
per run the NEKF and shadow-EKF RMSE, then one JSON line::

    .venv/bin/python bench/nekf_swarm.py [--seeds 1 2 3] [--duration 60] [--robots 7] [--engine floor|graph]
        [--out DIR] [--reuse]

``--engine floor`` (the default) runs bench_tracking's floor (bench/floor.py's chain, bit-exact with
the lockstep graph, the shadow EKF included); ``graph`` records swarm_launch runs.

Last line: ``{"nekf_swarm_ratio": {"mismatch": .., "none": ..}, "nekf_odom_ratio": {..}, ...}``; a
ratio is (NEKF RMSE pooled over seeds) / (shadow EKF RMSE pooled over the same seeds), the mean of the
per-run RMSE in each case.
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np

#: bench_tracking variant of each mismatch case: the default run, and the mismatch switched off
CASES = {"mismatch": "ff", "none": "nekf_nomis"}
#: the paired-run fallback (swarm.filter=ekf): used when a run holds no shadow EKF
PAIRED = {"mismatch": "ekf", "none": "ekf_nomis"}
KEYS = ("odom_position_rmse", "target_velocity_rmse")


def shadow_metrics(estimation: dict) -> dict:
    """The shadow EKF's figures of one run's report section ``estimation`` (None when absent)."""
    baseline = estimation.get("plain_ekf_baseline") or {}
    return {f"ekf_{key}": baseline.get(key) for key in KEYS}


def _mean(values) -> float | None:
    values = [v for v in values if v is not None and math.isfinite(v)]
    return float(np.mean(values)) if values else None


def ratios(results: dict) -> dict:
    """results[variant][seed] -> metrics (bench_tracking.measure with :func:`shadow_metrics`).

    ``nekf_swarm_ratio`` / ``nekf_odom_ratio``: NEKF over its shadow EKF, over the seeds whose run
    holds both; where no run of a case holds a shadow, over the paired ``swarm.filter=ekf`` runs of the
    same seeds. ``nekf_swarm_source`` says which per case; ``nekf_swarm_paired_ratio`` keeps the paired
    ratio whenever those runs exist."""
    out: dict = {"nekf_swarm_ratio": {}, "nekf_odom_ratio": {}, "nekf_swarm_source": {}, "nekf_swarm_paired_ratio": {}}
    for case, variant in CASES.items():
        runs = results.get(variant, {})
        paired = results.get(PAIRED[case], {})
        both = {s: r for s, r in runs.items() if r.get("ekf_target_velocity_rmse") is not None}
        for key, name in zip(KEYS, ("nekf_odom_ratio", "nekf_swarm_ratio"), strict=True):
            if both:
                num, den = _mean(r[key] for r in both.values()), _mean(r[f"ekf_{key}"] for r in both.values())
            else:
                seeds = [s for s in runs if s in paired]
                num, den = _mean(runs[s][key] for s in seeds), _mean(paired[s][key] for s in seeds)
            out[name][case] = None if num is None or den is None or den <= 0 else num / den
        seeds = [s for s in runs if s in paired]
        num = _mean(runs[s]["target_velocity_rmse"] for s in seeds)
        den = _mean(paired[s]["target_velocity_rmse"] for s in seeds)
        out["nekf_swarm_paired_ratio"][case] = None if num is None or den is None or den <= 0 else num / den
        out["nekf_swarm_source"][case] = (
            f"shadow EKF, seeds {sorted(both)}" if both else (f"paired runs, seeds {seeds}" if seeds else None)
        )
    return out


def _f(v, fmt=".4f") -> str:
    return "-" if v is None else format(v, fmt)


def add_engine_option(p) -> None:
    """``--engine floor|graph``, this bench's and bench_tracking's."""
    p.add_argument(
        "--engine",
        choices=["floor", "graph"],
        default="floor",
        help="floor: bench/floor.py's chain in this process (bit-exact with the lockstep graph; seconds per run); "
        "graph: recorded swarm_launch runs (minutes per run)",
    )


def main(argv=None) -> int:
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    import argparse

    import bench_tracking as bt

    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    p.add_argument("--duration", type=float, default=60.0, help="simulated seconds per run")
    p.add_argument("--robots", type=int, default=7)
    p.add_argument("--targets", type=int, default=2)
    p.add_argument("--settle", type=float, default=15.0)
    p.add_argument("--cases", nargs="+", default=list(CASES), choices=list(CASES))
    add_engine_option(p)
    p.add_argument("--out", type=Path, help="keep the bags here (default: a temporary directory)")
    p.add_argument("--reuse", action="store_true", help="measure a finished run found in --out instead of rerunning")
    options = p.parse_args(argv)
    import tempfile

    out = options.out or Path(tempfile.mkdtemp(prefix="nekf_swarm_"))
    out.mkdir(parents=True, exist_ok=True)
    results: dict = {CASES[c]: {} for c in options.cases}
    print(
        f"{'run':<24}{'odom NEKF':>10}{'odom EKF':>10}{'ratio':>7}{'tv NEKF':>9}{'tv EKF':>9}{'ratio':>7}{'wall s':>8}"
    )
    for seed in options.seeds:
        for case in options.cases:
            m = bt.run_one(out, seed, CASES[case], options)
            results[CASES[case]][seed] = m
            ro = None if not m.get("ekf_odom_position_rmse") else m["odom_position_rmse"] / m["ekf_odom_position_rmse"]
            rt = (
                None
                if not m.get("ekf_target_velocity_rmse")
                else m["target_velocity_rmse"] / m["ekf_target_velocity_rmse"]
            )
            print(
                f"{f'seed {seed} {case}':<24}{_f(m['odom_position_rmse']):>10}{_f(m['ekf_odom_position_rmse']):>10}"
                f"{_f(ro, '.3f'):>7}{_f(m['target_velocity_rmse']):>9}{_f(m['ekf_target_velocity_rmse']):>9}"
                f"{_f(rt, '.3f'):>7}{m['wall_s']:>8.0f}",
                flush=True,
            )
    summary = ratios(results)
    summary.update(seeds=options.seeds, duration_s=options.duration, robots=options.robots, bags=str(out))
    (out / "nekf_swarm.json").write_text(json.dumps({"summary": summary, "runs": results}, indent=1))
    print(json.dumps(summary))
    return 0


if __name__ == "__main__":
    sys.exit(main())

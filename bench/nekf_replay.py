"""Replay a recorded swarm run's estimator inputs through filters offline (issue 10 §4; docs/algorithms.md E).

Each robot's recorded ``wheels/state`` and ``observation/targets`` go, tick by tick, through
core.estimator_tick (what nekf_estimator does with them) into several filters at once, and each
filter's pose and target estimate is measured against the bag's ground truth with the report's
own functions (report.metrics.odom_errors, target_estimate_errors; the RMSE of report section
estimation). The inputs are the run's, so the filters compare as the shadow EKF does in the
node: the same inputs, the same trajectories (the robots were steered by the run's own filter).

Filters (``--filters``):

- ``ekf``     the plain EKF (the node's shadow);
- ``nekf``    the NEKF with config/robot.yaml's settings (what the run's nodes ran);
- ``oracle``  the plain EKF fed the wheel speeds the floor saw, from the run's true per-robot
  mismatch (scenario ``mismatch``: ``w r_true / (r_nominal (1 + k))``, exact, since the world's
  wheels roll without slipping on the floor): the best any learning of the wheel mismatch can do;
- ``nekf:key=value,...``  the NEKF with NekfConfig fields overridden (e.g. ``nekf:per_wheel=true``).

    .venv/bin/python bench/nekf_replay.py BAG [BAG ...] [--filters ekf nekf oracle] [--robots 0 1]

Prints per bag and filter the pooled odometry position RMSE and target-velocity RMSE with their
ratio to ``ekf``, the CPU ms per tick, and as the last line one JSON object
``{"filters": {name: {"odom_position_rmse", "target_velocity_rmse", "ms_per_tick"}}, "ratios": {...}}``
pooled over the bags (mean of per-bag RMSE).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import fields
from pathlib import Path

import numpy as np

from swarm_tracking.core.config_files import node_parameter_defaults
from swarm_tracking.core.estimator_tick import EstimatorTick, make_filter
from swarm_tracking.core.scenario import robot_mismatch
from swarm_tracking.report import metrics as m
from swarm_tracking.report.load import load_run
from swarm_tracking.report.rundir import scenario_for


def _value(text: str):
    low = text.lower()
    if low in ("true", "false"):
        return low == "true"
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return text


def parse_filter(spec: str) -> tuple[str, dict]:
    kind, _, rest = spec.partition(":")
    overrides = {}
    if rest:
        from swarm_tracking.core.nekf import NekfConfig

        known = {f.name for f in fields(NekfConfig)}
        for item in rest.split(","):
            key, _, text = item.partition("=")
            if key not in known:
                raise SystemExit(f"unknown NekfConfig field {key!r} in {spec!r} (known: {', '.join(sorted(known))})")
            overrides[key] = _value(text)
    if kind not in ("ekf", "nekf", "oracle"):
        raise SystemExit(f"unknown filter {spec!r}")
    return kind, overrides


def replay(bag: Path, specs: list[str], robots: list[int] | None = None) -> dict:
    run = load_run(bag)
    scenario, _ = scenario_for(bag, None)
    mismatch = robot_mismatch(scenario)
    params = {k: v for k, (v, _, _) in node_parameter_defaults("nekf_estimator").items()}
    truth_ns = run.truth_ns
    targets_v = m.velocity(run.truth_t, run.targets[..., :2])
    errs: dict = {s: {"pos": [], "tv": [], "cpu": 0.0, "ticks": 0} for s in specs}
    for i in robots if robots is not None else range(run.robot_count):
        topics = run.robot.get(i, {})
        wheels, seen = topics.get("wheels/state"), topics.get("observation/targets")
        if wheels is None or not len(wheels):
            continue
        seen_at = {int(s): seen["poses"][k] for k, s in enumerate(seen.stamp)} if seen is not None else {}
        scale = np.ones(3)
        if mismatch is not None:
            scale = mismatch["wheel_radius"][i] / params["wheel_radius"] / mismatch["encoder_scale"][i]
        for spec in specs:
            kind, overrides = parse_filter(spec)
            f = make_filter("ekf" if kind == "oracle" else kind, params, **overrides)
            tick = EstimatorTick()
            stamps, poses, est_pos, est_vel, valid = [], [], [], [], []
            cpu0 = time.process_time()
            for k, stamp in enumerate(wheels.stamp):
                speeds = np.asarray(wheels["velocity"][k], float)
                if kind == "oracle":
                    speeds = speeds * scale
                poses_k = seen_at.get(int(stamp))
                targets = None if poses_k is None else np.asarray(poses_k, float).reshape(-1, 4)[:, :3]
                tick.step([f], int(stamp), speeds, targets)
                stamps.append(int(stamp))
                poses.append(f.pose)
                valid.append(f.has_target)
                x, _ = f.target_in_robot_frame()
                est_pos.append(x[:2])
                est_vel.append(x[2:4])
            errs[spec]["cpu"] += time.process_time() - cpu0
            errs[spec]["ticks"] += len(stamps)
            stamps_a = np.asarray(stamps, np.int64)
            pe, _ = m.odom_errors(truth_ns, run.robots[:, i], stamps_a, np.asarray(poses))
            errs[spec]["pos"].append(pe)
            keep = np.asarray(valid)
            ia, ib = m.match_stamps(truth_ns, stamps_a)
            ok = keep[ib]
            ia, ib = ia[ok], ib[ok]
            if len(ia):
                _, ve, _ = m.target_estimate_errors(
                    run.robots[ia, i],
                    np.asarray(est_pos)[ib],
                    np.asarray(est_vel)[ib],
                    run.targets[ia, :, :2],
                    targets_v[ia],
                )
                errs[spec]["tv"].append(ve)
    out = {}
    for spec, e in errs.items():
        out[spec] = {
            "odom_position_rmse": m.rmse(np.concatenate(e["pos"])) if e["pos"] else None,
            "target_velocity_rmse": m.rmse(np.concatenate(e["tv"])) if e["tv"] else None,
            "ms_per_tick": 1e3 * e["cpu"] / max(e["ticks"], 1),
        }
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("bags", type=Path, nargs="+")
    p.add_argument("--filters", nargs="+", default=["ekf", "nekf", "oracle"])
    p.add_argument("--robots", type=int, nargs="+")
    o = p.parse_args(argv)
    if "ekf" not in o.filters:
        o.filters.insert(0, "ekf")
    per_bag = {}
    print(f"{'bag':<28}{'filter':<40}{'odom rmse':>10}{'ratio':>7}{'tv rmse':>9}{'ratio':>7}{'ms/tick':>8}")
    for bag in o.bags:
        res = per_bag[str(bag)] = replay(bag, o.filters, o.robots)
        base = res["ekf"]
        for spec, r in res.items():
            ro = r["odom_position_rmse"] / base["odom_position_rmse"] if base["odom_position_rmse"] else None
            rt = r["target_velocity_rmse"] / base["target_velocity_rmse"] if base["target_velocity_rmse"] else None
            print(
                f"{bag.name:<28}{spec:<40}{r['odom_position_rmse'] or float('nan'):>10.4f}{ro or float('nan'):>7.3f}"
                f"{r['target_velocity_rmse'] or float('nan'):>9.4f}{rt or float('nan'):>7.3f}{r['ms_per_tick']:>8.2f}",
                flush=True,
            )
    pooled: dict = {}
    for spec in o.filters:
        pooled[spec] = {
            key: float(np.mean([b[spec][key] for b in per_bag.values() if b[spec][key] is not None]))
            for key in ("odom_position_rmse", "target_velocity_rmse", "ms_per_tick")
        }
    ratios = {
        spec: {key: pooled[spec][key] / pooled["ekf"][key] for key in ("odom_position_rmse", "target_velocity_rmse")}
        for spec in o.filters
    }
    print(json.dumps({"filters": pooled, "ratios": ratios, "bags": [str(b) for b in o.bags]}))
    return 0


if __name__ == "__main__":
    sys.exit(main())

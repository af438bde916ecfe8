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
- ``nekf:key=value,...``  the NEKF with NekfConfig fields or nekf_estimator parameters overridden
  (e.g. ``nekf:per_wheel=true``, ``nekf:wheel_weight_std=0.03``, ``ekf:target_accel_std=0.1``).

    .venv/bin/python bench/nekf_replay.py BAG [BAG ...] [--filters ekf nekf oracle] [--robots 0 1]
    .venv/bin/python bench/nekf_replay.py --floor 1 2 3 [--set mismatch.enabled=false] [--capture DIR]

``--floor SEED ...`` runs the default scenario on the floor (bench_tracking.floor_run, bit-exact with
the lockstep graph; ``--set`` as swarm_launch's) and records what each robot's EstimatorTick was
handed; ``--capture DIR`` keeps those inputs (one pickle per run) and reuses them on the next call,
so trying a filter setting costs one replay (seconds of CPU), not a swarm run. The run's own NEKF and
shadow-EKF figures are printed first (a replay of ``ekf`` and ``nekf`` reproduces them).

Besides the report's two RMSE, per filter: the re-initialisations of the target block (on a switch of
class id / after ``lost_after`` or repeated gate misses, the first acquisition not counted), the
target-velocity RMSE without the ``--transient`` s (default 1) after each initialisation (the first included)
(``tv settl``, an extra figure: what the transients add, never ``nekf_swarm_ratio``) and the transients'
share of the squared error, the fraction of ticks the wheel block's evidence gate is open and the rms
error of the learnt wheel scale at 5 rad/s against the run's true per-wheel mismatch at the end.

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


def parse_filter(spec: str) -> tuple[str, dict, dict]:
    """``kind[:key=value,...]`` -> (kind, NekfConfig overrides, nekf_estimator parameter overrides):
    a key that names a node parameter (config/robot.yaml's nekf_estimator, e.g. ``target_accel_std``)
    sets it for this filter, any other must be a NekfConfig field."""
    kind, _, rest = spec.partition(":")
    overrides: dict = {}
    param_overrides: dict = {}
    if rest:
        from swarm_tracking.core.nekf import NekfConfig

        known = {f.name for f in fields(NekfConfig)}
        node_params = set(node_parameter_defaults("nekf_estimator"))
        for item in rest.split(","):
            key, _, text = item.partition("=")
            if key in node_params:
                param_overrides[key] = _value(text)
            elif key in known:
                overrides[key] = _value(text)
            else:
                raise SystemExit(
                    f"unknown NekfConfig field or parameter {key!r} in {spec!r} (known: {', '.join(sorted(known))})"
                )
    if kind not in ("ekf", "nekf", "oracle"):
        raise SystemExit(f"unknown filter {spec!r}")
    return kind, overrides, param_overrides


def bag_inputs(bag: Path) -> dict:
    """A recorded run's estimator inputs and ground truth, as :func:`replay_inputs` takes them."""
    run = load_run(bag)
    scenario, _ = scenario_for(bag, None)
    inputs: dict = {}
    for i in range(run.robot_count):
        topics = run.robot.get(i, {})
        wheels, seen = topics.get("wheels/state"), topics.get("observation/targets")
        if wheels is None or not len(wheels):
            continue
        # x, y, class id and the occlusion flag: what the estimator was handed (EstimatorTick.step)
        seen_at = (
            {int(s): (seen["poses"][k], seen["occluded"][k]) for k, s in enumerate(seen.stamp)}
            if seen is not None
            else {}
        )
        ticks = []
        for k, stamp in enumerate(wheels.stamp):
            seen_k = seen_at.get(int(stamp))
            targets = None
            if seen_k is not None:
                poses_k, occluded_k = (np.asarray(a, float) for a in seen_k)
                targets = np.column_stack([poses_k.reshape(-1, 4)[:, :3], occluded_k.reshape(-1)])
            ticks.append((int(stamp), np.asarray(wheels["velocity"][k], float), targets))
        inputs[i] = ticks
    return captured_inputs(run, scenario, inputs)


def captured_inputs(run, scenario, inputs: dict) -> dict:
    """What :func:`replay_inputs` takes: a run's ground truth, its robots' wheel mismatch and
    ``inputs`` {robot: [(stamp_ns, wheel speeds, targets), ...]}, from a bag or a floor run."""
    return {
        "truth_ns": run.truth_ns,
        "truth_t": run.truth_t,
        "robots": run.robots,
        "targets": run.targets,
        "mismatch": robot_mismatch(scenario),
        "inputs": inputs,
    }


def floor_inputs(seed: int, settings: list[str], duration: float, robots: int) -> dict:
    """Run the default scenario on the floor (bench_tracking.floor_run: bit-exact with the lockstep
    graph) with ``--set`` settings and record what every robot's EstimatorTick was handed, tick by
    tick, beside the ground truth: :func:`replay_inputs` then replays it without the swarm. Also
    returns the run's own figures (``run_figures``: the report's estimation section of the floor run,
    NEKF and shadow EKF) so a replay can be checked against them."""
    sys.path.insert(0, str(Path(__file__).resolve().parent))
    import bench_tracking as bt

    from swarm_tracking.core import estimator_tick
    from swarm_tracking.report.sections.estimation import estimation

    scenario = bt.launcher_scenario("default", seed, duration, robots, settings)
    recorded: dict = {}
    original = estimator_tick.EstimatorTick.step

    def step(self, filters, stamp_ns, wheel_speeds, targets):
        ws = None if wheel_speeds is None else np.array(wheel_speeds, float)
        tg = None if targets is None else np.array(targets, float)
        recorded.setdefault(id(self), []).append((int(stamp_ns), ws, tg))
        return original(self, filters, stamp_ns, wheel_speeds, targets)

    estimator_tick.EstimatorTick.step = step  # type: ignore[method-assign]
    try:
        run, _ = bt.floor_run(scenario, scenario.tick_count)
    finally:
        estimator_tick.EstimatorTick.step = original  # type: ignore[method-assign]
    est = estimation(run, [])
    shadow = est.get("plain_ekf_baseline") or {}
    return {
        **captured_inputs(run, scenario, dict(enumerate(recorded.values()))),  # robots in creation order
        "run_figures": {
            "nekf": {k: est.get(k) for k in ("odom_position_rmse", "target_velocity_rmse")},
            "ekf": {k: shadow.get(k) for k in ("odom_position_rmse", "target_velocity_rmse")},
        },
        "seed": seed,
        "settings": list(settings),
    }


def reinit_mask(stamps: np.ndarray, reinit_stamps: list[int], window_s: float) -> np.ndarray:
    """True at the stamps within ``window_s`` after a re-initialisation of the target block."""
    mask = np.zeros(len(stamps), bool)
    for r in reinit_stamps:
        mask |= (stamps >= r) & (stamps < r + int(window_s * 1e9))
    return mask


def replay_inputs(data: dict, specs: list[str], robots: list[int] | None = None, transient_s: float = 1.0) -> dict:
    """Each robot's recorded inputs through each filter; pooled RMSE against the ground truth.

    Besides the odometry and target-velocity RMSE (the report's), counts the re-initialisations of
    the target block (on a new class id; after ``lost_after`` or repeated gate misses) and gives the
    target-velocity RMSE without the ``transient_s`` after each (``tv_rmse_settled``, an extra
    figure: what the re-initialisation transients add) and their share of the squared error."""
    params = {k: v for k, (v, _, _) in node_parameter_defaults("nekf_estimator").items()}
    truth_ns, mismatch = data["truth_ns"], data["mismatch"]
    targets_v = m.velocity(data["truth_t"], data["targets"][..., :2])
    errs: dict = {
        s: {
            "pos": [],
            "tv": [],
            "tv_settled": [],
            "cpu": 0.0,
            "ticks": 0,
            "reinit_id": 0,
            "reinit_lost": 0,
            "gate": [],
            "scale_err": [],
        }
        for s in specs
    }
    for i, ticks in data["inputs"].items():
        if robots is not None and i not in robots:
            continue
        scale = np.ones(3)
        if mismatch is not None:
            scale = mismatch["wheel_radius"][i] / params["wheel_radius"] / mismatch["encoder_scale"][i]
        for spec in specs:
            kind, overrides, param_overrides = parse_filter(spec)
            f = make_filter("ekf" if kind == "oracle" else kind, {**params, **param_overrides}, **overrides)
            tick = EstimatorTick()
            stamps, poses, est_pos, est_vel, valid, reinits = [], [], [], [], [], []
            cpu0 = time.process_time()
            for stamp, speeds, targets in ticks:
                if kind == "oracle" and speeds is not None:
                    speeds = speeds * scale
                before = (f.target_id, f.has_target, f.initialisations)
                tick.step([f], stamp, speeds, targets)
                if f.initialisations != before[2]:
                    reinits.append(stamp)
                    if before[1]:  # not the first acquisition
                        new_id = before[0] is not None and f.target_id != before[0]
                        errs[spec]["reinit_id" if new_id else "reinit_lost"] += 1
                gate = getattr(f, "evidence_blocks", None)
                if gate is not None:
                    errs[spec]["gate"].append(float(gate[0] > 0.0))
                stamps.append(stamp)
                poses.append(f.pose)
                valid.append(f.has_target)
                x, _ = f.target_in_robot_frame()
                est_pos.append(x[:2])
                est_vel.append(x[2:4])
            errs[spec]["cpu"] += time.process_time() - cpu0
            if hasattr(f, "wheel_speed_correction"):  # the learnt scale at 5 rad/s against the truth's
                learnt = f.wheel_speed_correction(np.full(3, 5.0)) / 5.0
                errs[spec]["scale_err"].append(learnt - (scale - 1.0))
            errs[spec]["ticks"] += len(stamps)
            stamps_a = np.asarray(stamps, np.int64)
            pe, _ = m.odom_errors(truth_ns, data["robots"][:, i], stamps_a, np.asarray(poses))
            errs[spec]["pos"].append(pe)
            keep = np.asarray(valid)
            ia, ib = m.match_stamps(truth_ns, stamps_a)
            ok = keep[ib]
            ia, ib = ia[ok], ib[ok]
            if len(ia):
                _, ve, _ = m.target_estimate_errors(
                    data["robots"][ia, i],
                    np.asarray(est_pos)[ib],
                    np.asarray(est_vel)[ib],
                    data["targets"][ia, :, :2],
                    targets_v[ia],
                )
                errs[spec]["tv"].append(ve)
                transient = reinit_mask(stamps_a[ib], reinits, transient_s)
                errs[spec]["tv_settled"].append(ve[~transient])
    out = {}
    for spec, e in errs.items():
        tv = np.concatenate(e["tv"]) if e["tv"] else None
        settled = np.concatenate(e["tv_settled"]) if e["tv_settled"] else None
        sq_all = float(np.nansum(tv**2)) if tv is not None else None
        sq_settled = float(np.nansum(settled**2)) if settled is not None else None
        out[spec] = {
            "odom_position_rmse": m.rmse(np.concatenate(e["pos"])) if e["pos"] else None,
            "target_velocity_rmse": m.rmse(tv) if tv is not None else None,
            "tv_rmse_settled": m.rmse(settled) if settled is not None and len(settled) else None,
            "transient_share": None if not sq_all else 1.0 - sq_settled / sq_all,
            "reinit_on_id": e["reinit_id"],
            "reinit_lost": e["reinit_lost"],
            "ms_per_tick": 1e3 * e["cpu"] / max(e["ticks"], 1),
            "wheel_gate_open": float(np.mean(e["gate"])) if e["gate"] else None,
            "final_scale_error_rms": float(np.sqrt(np.mean(np.square(e["scale_err"])))) if e["scale_err"] else None,
        }
    return out


def load_sources(o) -> dict[str, dict]:
    """name -> inputs: the bags, and the floor runs of ``--floor`` (captured once into ``--capture``)."""
    import pickle

    sources: dict[str, dict] = {}
    for bag in o.bags:
        sources[Path(bag).name] = bag_inputs(Path(bag))
    for seed in o.floor or []:
        tag = "nomis" if "mismatch.enabled=false" in o.set else "mis"
        name = f"floor_s{seed}_{tag}_{o.robots_count}r_{o.duration:g}s"
        path = o.capture / f"{name}.pkl" if o.capture else None
        if path is not None and path.exists():
            with path.open("rb") as fh:
                data = pickle.load(fh)
            if data.get("settings") != list(o.set):
                raise SystemExit(f"{path} was captured with --set {data.get('settings')}, not {o.set}")
        else:
            data = floor_inputs(seed, o.set, o.duration, o.robots_count)
            if path is not None:
                path.parent.mkdir(parents=True, exist_ok=True)
                with path.open("wb") as fh:
                    pickle.dump(data, fh)
        sources[name] = data
    return sources


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("bags", type=Path, nargs="*")
    p.add_argument("--floor", type=int, nargs="+", metavar="SEED", help="capture floor runs of these seeds")
    p.add_argument("--set", action="append", default=[], help="scenario setting of the floor runs (key=value)")
    p.add_argument("--duration", type=float, default=60.0, help="floor runs: simulated seconds")
    p.add_argument("--robots-count", type=int, default=7, help="floor runs: robots")
    p.add_argument("--capture", type=Path, help="keep / reuse the floor runs' captured inputs here")
    p.add_argument("--filters", nargs="+", default=["ekf", "nekf", "oracle"])
    p.add_argument("--robots", type=int, nargs="+")
    p.add_argument("--transient", type=float, default=1.0, help="s after each re-initialisation left out of tv_settled")
    o = p.parse_args(argv)
    if "ekf" not in o.filters:
        o.filters.insert(0, "ekf")
    sources = load_sources(o)
    if not sources:
        p.error("give bags or --floor seeds")
    per_bag = {}
    print(
        f"{'run':<28}{'filter':<44}{'odom rmse':>10}{'ratio':>7}{'tv rmse':>9}{'ratio':>7}"
        f"{'tv settl':>9}{'share':>7}{'re-init id/lost':>16}{'ms/tick':>8}{'gate':>7}{'scale e':>8}"
    )
    for name, data in sources.items():
        rf = data.get("run_figures")
        if rf and all(rf[f][k] for f in ("nekf", "ekf") for k in ("odom_position_rmse", "target_velocity_rmse")):
            # the run's own figures (none without its shadow EKF), which the replay must reproduce
            print(
                f"{name:<28}{'(the run: nekf / ekf)':<44}{rf['nekf']['odom_position_rmse']:>10.4f}"
                f"{rf['nekf']['odom_position_rmse'] / rf['ekf']['odom_position_rmse']:>7.3f}"
                f"{rf['nekf']['target_velocity_rmse']:>9.4f}"
                f"{rf['nekf']['target_velocity_rmse'] / rf['ekf']['target_velocity_rmse']:>7.3f}",
                flush=True,
            )
        res = per_bag[name] = replay_inputs(data, o.filters, o.robots, o.transient)
        base = res["ekf"]
        for spec, r in res.items():
            ro = r["odom_position_rmse"] / base["odom_position_rmse"] if base["odom_position_rmse"] else None
            rt = r["target_velocity_rmse"] / base["target_velocity_rmse"] if base["target_velocity_rmse"] else None
            print(
                f"{name:<28}{spec:<44}{r['odom_position_rmse'] or float('nan'):>10.4f}{ro or float('nan'):>7.3f}"
                f"{r['target_velocity_rmse'] or float('nan'):>9.4f}{rt or float('nan'):>7.3f}"
                f"{r['tv_rmse_settled'] or float('nan'):>9.4f}{r['transient_share'] or float('nan'):>7.3f}"
                f"{r['reinit_on_id']:>8d}/{r['reinit_lost']:<7d}{r['ms_per_tick']:>8.2f}"
                f"{'' if r['wheel_gate_open'] is None else format(r['wheel_gate_open'], '7.3f')}"
                f"{'' if r['final_scale_error_rms'] is None else format(r['final_scale_error_rms'], '8.4f')}",
                flush=True,
            )
    keys = ("odom_position_rmse", "target_velocity_rmse", "tv_rmse_settled", "ms_per_tick")
    pooled: dict = {}
    for spec in o.filters:
        pooled[spec] = {
            key: float(np.mean([b[spec][key] for b in per_bag.values() if b[spec][key] is not None])) for key in keys
        }
    ratios = {spec: {key: pooled[spec][key] / pooled["ekf"][key] for key in keys[:3]} for spec in o.filters}
    print(json.dumps({"filters": pooled, "ratios": ratios, "runs": list(sources)}))
    return 0


if __name__ == "__main__":
    sys.exit(main())

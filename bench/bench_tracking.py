"""Tracking benchmark (issue 10; paper §4.2, §5 eq. 2, §6): paired swarm runs through swarm_launch.

Every variant runs the same seeds (same placement, same sensor noise, same per-robot mismatch):

- ``ff``       the default swarm: eq. 2's v_p_hat in every tracking robot's translation;
- ``no_ff``    the same without it (``swarm.target_feedforward=false``): translation from the lattice goal alone;
- ``ekf``      the default swarm with the plain EKF in every estimator (``swarm.filter=ekf``);
- ``paper_rv`` the paper's r_v rule alone, d_v = 2 d_u, no added pull (``swarm.attraction_gain=0``);
- ``nekf_nomis`` / ``ekf_nomis``  NEKF / EKF with the per-robot mismatch off (``mismatch.enabled=false``);
- ``lone_ff`` / ``lone_no_ff``  one robot following one target (``LONE_SCENARIO``, written into the run
  directory; ``--lone-speed``) with and without v_p_hat: eq. 2's feed-forward isolated from the lattice.

Why ``ff_tracking_ratio`` cannot reach 2 (measured, issue 10 §1): a tracking robot does not aim at its
target but at a point short of it; a lone robot rests where its goal, d_u short of the target plus the
pull (core.tracking.target_attraction), vanishes: D_hold = (d_u + gain stop) / (1 + gain) = 0.9 m
(:func:`hold_distance`; 0.914 m with the pull 0.75 m before 2026-12-24). The feed-forward removes the lag
v / k_eff (k_eff = k (1 + gain) = 4.4 /s with the gain 2.2, 0.023 m at the default targets' 0.1 m/s; 1.5 /s
and 0.07 m with the gain 1 before) that a proportional law adds to it, so the nearest-robot distance without /
with it is at most (D_hold + v / k_eff) / D_hold = 1.03 for these targets (1.08 before); and when a target moves
towards its robot the lagging robot is *nearer*, the ratio below 1. ``ff_hold_error_ratio`` is the
ratio of what the feed-forward acts on: the lone robot's mean |D - D_hold| without / with it.

Per run, from the recorded bag and ground truth (swarm_tracking.report): for each target, the time it
first came within the sensing boundary d_max of a robot ("acquired"); from ``--settle`` s after that,
the distance from the target to its nearest robot (mean, p95) and to the centroid of its group
(the robots nearest to it within d_max); the robot-target contacts world_sim counted; the lattice
convergence time; the odometry position RMSE and the target-velocity RMSE of the estimators.

Summary (last-line JSON):
- ``ff_tracking_ratio`` = nearest-robot distance (mean over the window, targets and seeds) without
  the feed-forward / with it; ``ff_centroid_ratio`` the same for the group centroid;
- ``nekf_swarm_ratio`` = {"mismatch": NEKF/EKF target-velocity RMSE with the mismatch on, "none": ... off}
  (null for a pair that was not run), ``nekf_odom_ratio`` the same for the odometry position RMSE.

Engines (``--engine``): ``floor`` (the default) steps bench/floor.py's chain in this process, the world
and every robot's eight nodes' core work, which reproduces the lockstep graph's ground truth bit for bit
(test/test_floor_matches_graph.py); :func:`floor_run` hands report.compute what a recorded run holds for
these metrics (ground truth, each robot's ``odom`` and ``tracking/target_estimate``, the shadow EKF's
``odom_ekf`` and ``tracking/target_estimate_ekf``) and world_sim's contact counters, so every figure is
the one a bag of the same run gives (world_sim publishes the final state too, so the floor's ground
truth has ticks + 1 stamps; not yet compared with a recorded run of this code). ``graph`` records
each run through swarm_launch: minutes of wall time for a 60 s, 7-robot run on a loaded 2-core machine,
where the floor takes about a minute of CPU. ``--variants`` picks the pairs to run.

    .venv/bin/python bench/bench_tracking.py [--seeds 1 2 3] [--duration 60] [--robots 7] [--engine floor|graph]
        [--variants ff no_ff ekf nekf_nomis ekf_nomis] [--settle 15] [--out DIR] [--set NODE.PARAM=VALUE]

Prints a table, and as the very last line one JSON object.
"""

from __future__ import annotations

import argparse
import json
import math
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from types import SimpleNamespace

import nekf_swarm
import numpy as np

from swarm_tracking.core.config_files import node_parameter_defaults
from swarm_tracking.core.scenario import load_scenario
from swarm_tracking.interfaces import ODOM, ODOM_EKF, TARGET_ESTIMATE, TARGET_ESTIMATE_EKF
from swarm_tracking.report import compute as comp
from swarm_tracking.report.load import load_run

VARIANTS: dict[str, list[str]] = {
    "ff": [],
    "no_ff": ["swarm.target_feedforward=false"],
    "ekf": ["swarm.filter=ekf"],
    "paper_rv": ["swarm.attraction_gain=0", "swarm.virtual_distance=2.0"],
    "nekf_nomis": ["mismatch.enabled=false"],
    "ekf_nomis": ["mismatch.enabled=false", "swarm.filter=ekf"],
    "lone_ff": [],
    "lone_no_ff": ["swarm.target_feedforward=false"],
}
#: the variants run on LONE_SCENARIO (1 robot, 1 target) instead of the default scenario
LONE_VARIANTS = ("lone_ff", "lone_no_ff")
#: default variants: the feed-forward pairs (the estimator pairs are asked for by name)
DEFAULT_VARIANTS = ["ff", "no_ff", "lone_ff", "lone_no_ff"]

#: one robot 1 m behind one target on a straight line (the speed is --lone-speed; 0.1 m/s = the default targets')
LONE_SCENARIO = """name: lone_follower
robots:
  count: 1
  placement: explicit
  poses: [[1.2, 1.2, 0.785]]
targets:
  - appearance: red
    radius: 0.15
    trajectory:
      type: line
      start: [1.9, 1.9]
      velocity: [{vx}, {vy}]
"""


#: the pull's fade-out distance every robot runs with (config/robot.yaml; the launcher does not derive it)
ATTRACTION_STOP = float(node_parameter_defaults("local_interaction")["attraction_stop"][0])


def hold_distance(d_u: float | None = None, gain: float | None = None, stop: float = ATTRACTION_STOP) -> float:
    """Where a lone robot rests from a static target (m): the distance D at which its goal, d_u short of the
    target (core.tracking.tracking_goal) plus the pull gain * clip(D - stop, 0, 1), vanishes. Bisection on the
    goal's component towards the target, which rises with D. d_u and gain default to the default scenario's."""
    from swarm_tracking.core.tracking import choose_neighbours, target_attraction, tracking_goal

    if d_u is None or gain is None:  # the default scenario's, read only when asked for
        swarm = load_scenario("default").swarm
        d_u = float(swarm.d_u) if d_u is None else d_u
        gain = float(swarm.attraction_gain) if gain is None else gain

    def towards(distance: float) -> float:
        target = np.array([distance, 0.0])
        decision = choose_neighbours(np.zeros((0, 2)), target[None], d_u=d_u)
        return float((tracking_goal(decision, d_u, target) + target_attraction(target, gain, stop))[0])

    lo, hi = 1e-3, 10.0
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if towards(mid) < 0.0 else (lo, mid)
    return 0.5 * (lo + hi)


def swarm_launch() -> str:
    found = Path(sys.executable).parent / "swarm_launch"
    return str(found) if found.exists() else (shutil.which("swarm_launch") or "swarm_launch")


def lone_scenario_file(out: Path, options) -> Path:
    """LONE_SCENARIO with the target at ``--lone-speed`` along the diagonal, written into ``out``."""
    speed = options.lone_speed / math.sqrt(2.0)  # along the diagonal, away from the robot
    scenario = out / "lone_follower.yaml"
    scenario.write_text(LONE_SCENARIO.format(vx=round(speed, 6), vy=round(speed, 6)))
    return scenario


def run_one(out: Path, seed: int, variant: str, options) -> dict:
    """One run of ``variant``; returns its metrics (see the module docstring): on the floor
    (``--engine floor``, :func:`run_floor_variant`) or a recorded swarm_launch run (``graph``)."""
    if getattr(options, "engine", "graph") == "floor":
        return run_floor_variant(out, seed, variant, options)
    bag = out / f"seed{seed}_{variant}"
    if options.reuse and (bag / "summary.json").exists():  # a finished run of the same settings
        return {**measure(bag, options.settle), "wall_s": 0.0, "cpu_s": cpu_seconds(bag)}
    if bag.exists():
        shutil.rmtree(bag)
    if variant in LONE_VARIANTS:
        scenario = lone_scenario_file(out, options)
        cmd = [swarm_launch(), "--scenario", str(scenario), "--robots", "1", "--targets", "1"]
    else:
        cmd = [swarm_launch(), "--robots", str(options.robots), "--targets", str(options.targets)]
    cmd += ["--duration", str(options.duration), "--seed", str(seed), "--record", str(bag), "--quiet"]
    cmd += ["--images", "none"]
    for setting in VARIANTS[variant]:
        cmd += ["--set", setting]
    started = time.perf_counter()
    proc = subprocess.run(cmd, capture_output=True, text=True, start_new_session=True)
    wall = time.perf_counter() - started
    if proc.returncode != 0:
        raise RuntimeError(f"{' '.join(cmd)} exited {proc.returncode}:\n{proc.stderr[-2000:]}")
    metrics = measure(bag, options.settle)
    metrics["wall_s"] = wall
    metrics["cpu_s"] = cpu_seconds(bag)  # what the run cost, load-independent
    return metrics


def cpu_seconds(bag: Path) -> float | None:
    """CPU seconds of every child of the run (the launcher's launch.json), or None."""
    try:
        launch = json.loads((bag / "launch.json").read_text())
    except (OSError, ValueError):
        return None
    children = launch.get("children") or []
    values = [c["cpu_seconds"] for c in children if isinstance(c, dict) and c.get("cpu_seconds") is not None]
    return float(sum(values)) if values else None


def measure(bag: Path, settle: float) -> dict:
    """The metrics of a recorded run (module docstring), through the report's own computation."""
    run = load_run(bag)
    scenario, source = comp.scenario_for(bag, None)
    return measure_run(run, scenario, source, settle)


def measure_run(run, scenario, source: str, settle: float, contacts: dict | None = None) -> dict:
    """The metrics of one run (a bag's, or the floor's :func:`floor_run`) by report.compute;
    ``contacts``: world_sim's counters when the run has no summary.json (the floor's world)."""
    report, derived = comp.compute(run, scenario, source)
    d_max = float(scenario.ir.d_max)
    t = derived.t
    nearest = derived.nearest_robot_distance
    centroid = derived.centroid_distance
    targets = []
    for j in range(0 if nearest is None else nearest.shape[1]):
        seen = np.nonzero(nearest[:, j] <= d_max)[0]
        entry: dict = {"acquired_s": None, "nearest_mean": None, "nearest_p95": None}
        entry.update(centroid_mean=None, centroid_p95=None, kept_fraction=None, hold_error_mean=None)
        if len(seen):
            acquired = float(t[seen[0]])
            window = t >= acquired + settle
            entry["acquired_s"] = acquired
            if window.any():
                near = nearest[window, j]
                cen = centroid[window, j]
                entry["nearest_mean"] = float(near.mean())
                entry["nearest_p95"] = float(np.percentile(near, 95))
                entry["kept_fraction"] = float((nearest[t >= acquired, j] <= d_max).mean())
                hold = hold_distance(float(scenario.swarm.d_u), float(scenario.swarm.attraction_gain), ATTRACTION_STOP)
                entry["hold_error_mean"] = float(np.abs(near - hold).mean())
                if np.isfinite(cen).any():
                    entry["centroid_mean"] = float(np.nanmean(cen))
                    entry["centroid_p95"] = float(np.nanpercentile(cen, 95))
        targets.append(entry)
    safety, estimation = report.get("safety", {}), report.get("estimation", {})
    world = safety.get("world_contacts") or contacts or {}
    lattice = report.get("lattice") or {}
    return {
        "targets": targets,
        # world_sim counts contacts every substep; the bag's ticks only see some
        "target_contacts": world.get("robot_target", safety.get("target_contacts")),
        "world_contacts": world,
        "min_target_clearance": (safety.get("min_clearance") or {}).get("robot_target"),
        "convergence_s": lattice.get("convergence_time"),
        "odom_position_rmse": estimation.get("odom_position_rmse"),
        "target_velocity_rmse": estimation.get("target_velocity_rmse"),
        **nekf_swarm.shadow_metrics(estimation),  # the estimator's shadow EKF of the same run
    }


def launcher_scenario(name: str, seed: int, duration: float, robots: int, settings) -> object:
    """The scenario ``swarm_launch --scenario name --seed --duration --robots --set ...`` runs: the
    launcher's own parsing of those options."""
    from swarm_tracking.launcher.cli import build_parser, scenario_overrides

    argv = ["--seed", str(seed), "--duration", str(float(duration)), "--robots", str(int(robots))]
    for setting in settings:
        argv += ["--set", setting]
    return load_scenario(name, scenario_overrides(build_parser().parse_args(argv)))


def variant_scenario(out: Path, seed: int, variant: str, options):
    """The scenario a graph run of ``variant`` runs: swarm_launch's own parsing of its options."""
    lone = variant in LONE_VARIANTS
    name = str(lone_scenario_file(out, options)) if lone else "default"
    scenario = launcher_scenario(name, seed, options.duration, 1 if lone else options.robots, VARIANTS[variant])
    targets = 1 if variant in LONE_VARIANTS else int(options.targets)
    if len(scenario.targets) != targets:
        raise SystemExit(f"--engine floor runs the scenario's {len(scenario.targets)} targets, not --targets {targets}")
    return scenario


#: the estimator outputs a floor run records per robot, as the graph's topics (report.load's names)
FLOOR_ESTIMATES = ((ODOM, TARGET_ESTIMATE, "filter"), (ODOM_EKF, TARGET_ESTIMATE_EKF, "shadow"))


def floor_run(scenario, ticks: int, overrides: dict | None = None):
    """Step bench/floor.py's chain (bit-exact with the lockstep graph, test_floor_matches_graph) for
    ``ticks`` ticks; returns a report.load.Run of what a recorded graph run of the same ticks holds for
    these metrics (ground truth at every stamp and the final state; each robot's ``odom`` and
    ``tracking/target_estimate``, and with the NEKF its shadow EKF's ``odom_ekf`` and
    ``tracking/target_estimate_ekf``, as nekf_estimator publishes them: yaw through the message's
    quaternion, no estimate as child "" with zeros), and world_sim's contact counters."""
    from floor import FloorRobot, ground_truth

    from swarm_tracking.core.geometry import yaw_from_quaternion, yaw_quaternion
    from swarm_tracking.core.world import World
    from swarm_tracking.report.load import Run, Series

    def through_quaternion(yaw: float) -> float:
        x, y, z, w = yaw_quaternion(float(yaw))
        return yaw_from_quaternion(SimpleNamespace(x=x, y=y, z=z, w=w))

    world = World.from_scenario(scenario)
    robots = [FloorRobot(scenario, world.camera, overrides) for _ in range(world.robot_count)]
    dt = 1.0 / float(scenario.tick_rate)
    tick_ns = round(1e9 * dt)
    d_min, d_max = (float(np.float32(limit)) for limit in (scenario.ir.d_min, scenario.ir.d_max))
    torques = np.zeros((world.robot_count, 3))
    truth_r, truth_g = [], []
    rows: dict = {(i, topic): [] for i in range(len(robots)) for pair in FLOOR_ESTIMATES for topic in pair[:2]}

    def truth() -> None:
        r, g = ground_truth(world)
        r = r.copy()
        r[:, 2] = [through_quaternion(v) for v in r[:, 2]]
        truth_r.append(r)
        truth_g.append(g.copy())

    for tick in range(ticks):
        truth()
        frame = world.sense()
        for i, robot in enumerate(robots):
            torques[i] = robot.tick(
                tick * tick_ns, frame.ir_ranges[i], frame.images[i], frame.wheel_speeds[i], d_min, d_max, dt
            )
            for odom_topic, estimate_topic, attr in FLOOR_ESTIMATES:
                f = getattr(robot, attr)
                if f is None:
                    continue
                pose = f.pose
                rows[(i, odom_topic)].append((pose[0], pose[1], through_quaternion(pose[2]), 0.0, 0.0, True))
                if f.has_target:
                    x = f.target_in_robot_frame()[0]
                    rows[(i, estimate_topic)].append((x[0], x[1], 0.0, x[2], x[3], True))
                else:
                    rows[(i, estimate_topic)].append((0.0, 0.0, 0.0, 0.0, 0.0, False))
        world.step(torques, dt, int(scenario.physics_substeps))
    truth()  # world_sim's final state
    stamps = tick_ns * np.arange(ticks, dtype=np.int64)
    per_robot: dict = {i: {} for i in range(len(robots))}
    for (i, topic), values in rows.items():
        if not values:
            continue
        a = np.array([v[:5] for v in values], float)
        twist = np.zeros((len(a), 3))
        twist[:, :2] = a[:, 3:5]
        series_values = {"pose": a[:, :3], "twist": twist, "valid": np.array([v[5] for v in values], bool)}
        per_robot[i][topic] = Series(stamp=stamps.copy(), log=stamps.copy(), values=series_values)
    run = Run(
        path=Path("/nonexistent/floor"),
        files=[],
        topics={},
        truth_ns=tick_ns * np.arange(ticks + 1, dtype=np.int64),
        robots=np.array(truth_r),
        targets=np.array(truth_g),
        robot=per_robot,
        diagnostics=[],
        clock=None,
        recorder_metadata=None,
        dropped={},
        truncated=False,
    )
    contacts = {
        "robot_robot": int(world.contacts.robot_robot.sum()) // 2,
        "robot_wall": int(world.contacts.robot_wall.sum()),
        "robot_target": int(world.contacts.robot_target.sum()),
        "source": "the floor's world (world_sim's counters)",
    }
    return run, contacts


def run_floor_variant(out: Path, seed: int, variant: str, options) -> dict:
    """:func:`run_one` on the floor: the variant's scenario stepped by :func:`floor_run`, measured as a bag is."""
    scenario = variant_scenario(out, seed, variant, options)
    ticks = scenario.tick_count
    started, cpu = time.perf_counter(), time.process_time()
    run, contacts = floor_run(scenario, ticks, getattr(options, "node_overrides", None))
    metrics = measure_run(run, scenario, f"floor: {scenario.name}", options.settle, contacts)
    metrics["wall_s"] = time.perf_counter() - started
    metrics["cpu_s"] = time.process_time() - cpu
    return metrics


def _mean(values) -> float | None:
    values = [v for v in values if v is not None and math.isfinite(v)]
    return float(np.mean(values)) if values else None


def _ratio(a, b) -> float | None:
    return None if a is None or b is None or b <= 0 else a / b


def summarize(results: dict) -> dict:
    """results[variant][seed] -> metrics. Ratios over the seeds every paired variant ran."""

    def over(variant: str, key: str, per_target: bool = False) -> float | None:
        runs = results.get(variant, {})
        if per_target:
            return _mean([tg[key] for m in runs.values() for tg in m["targets"]])
        return _mean([m[key] for m in runs.values()])

    summary: dict = {
        "ff_tracking_ratio": _ratio(over("no_ff", "nearest_mean", True), over("ff", "nearest_mean", True)),
        "ff_centroid_ratio": _ratio(over("no_ff", "centroid_mean", True), over("ff", "centroid_mean", True)),
        "ff_lone_tracking_ratio": _ratio(
            over("lone_no_ff", "nearest_mean", True), over("lone_ff", "nearest_mean", True)
        ),
        "ff_hold_error_ratio": _ratio(
            over("lone_no_ff", "hold_error_mean", True), over("lone_ff", "hold_error_mean", True)
        ),
        "hold_distance_m": hold_distance(),
        "nekf_swarm_ratio": {
            "mismatch": _ratio(over("ff", "target_velocity_rmse"), over("ekf", "target_velocity_rmse")),
            "none": _ratio(over("nekf_nomis", "target_velocity_rmse"), over("ekf_nomis", "target_velocity_rmse")),
        },
        "nekf_odom_ratio": {
            "mismatch": _ratio(over("ff", "odom_position_rmse"), over("ekf", "odom_position_rmse")),
            "none": _ratio(over("nekf_nomis", "odom_position_rmse"), over("ekf_nomis", "odom_position_rmse")),
        },
    }
    summary.update(nekf_swarm.ratios(results))  # NEKF / its shadow EKF (same run); paired runs as the fallback
    for variant in results:
        summary[variant] = {
            "nearest_mean_m": over(variant, "nearest_mean", True),
            "nearest_p95_max_m": max(
                (tg["nearest_p95"] for m in results[variant].values() for tg in m["targets"] if tg["nearest_p95"]),
                default=None,
            ),
            "centroid_mean_m": over(variant, "centroid_mean", True),
            "hold_error_mean_m": over(variant, "hold_error_mean", True),
            "target_contacts": sum(m["target_contacts"] or 0 for m in results[variant].values()),
            "convergence_s": over(variant, "convergence_s"),
            "odom_position_rmse": over(variant, "odom_position_rmse"),
            "target_velocity_rmse": over(variant, "target_velocity_rmse"),
        }
    return summary


def _f(v, fmt=".3f") -> str:
    return "-" if v is None else format(v, fmt)


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    p.add_argument("--duration", type=float, default=60.0, help="simulated seconds per run")
    p.add_argument("--robots", type=int, default=7)
    p.add_argument("--targets", type=int, default=2)
    p.add_argument("--settle", type=float, default=15.0, help="s after a target's acquisition before it is judged")
    p.add_argument("--variants", nargs="+", default=DEFAULT_VARIANTS, choices=list(VARIANTS))
    p.add_argument("--lone-speed", type=float, default=0.1, help="m/s of the target in the lone_* variants")
    p.add_argument("--lone-seeds", type=int, nargs="+", help="seeds of the lone_* variants (default: the first seed)")
    nekf_swarm.add_engine_option(p)
    p.add_argument("--out", type=Path, help="keep the bags here (default: a temporary directory)")
    p.add_argument("--reuse", action="store_true", help="measure a finished run found in --out instead of rerunning it")
    p.add_argument(
        "--set",
        action="append",
        default=[],
        metavar="NODE.PARAM=VALUE",
        help="--engine floor: override a robot node parameter in every variant (bench/floor_tracking.py's --set), "
        "e.g. nekf_estimator.occluded_measurement=coast",
    )
    options = p.parse_args(argv)
    if options.set:
        if options.engine != "floor":
            raise SystemExit("--set needs --engine floor (the graph's runs take scenario settings only)")
        from floor_tracking import parse_overrides

        options.node_overrides = parse_overrides(options.set)

    out = options.out or Path(tempfile.mkdtemp(prefix="bench_tracking_"))
    out.mkdir(parents=True, exist_ok=True)
    results: dict = {v: {} for v in options.variants}
    print(
        f"{'run':<22}{'nearest mean':>13}{'p95':>8}{'centroid':>10}{'contacts':>10}{'conv s':>8}"
        f"{'odom rmse':>11}{'tv rmse':>9}{'wall s':>8}"
    )
    lone_seeds = options.seeds[:1] if options.lone_seeds is None else options.lone_seeds
    for seed in options.seeds + [s for s in lone_seeds if s not in options.seeds]:
        for variant in options.variants:
            if seed not in (lone_seeds if variant in LONE_VARIANTS else options.seeds):
                continue  # the lone pair differs between seeds in its sensor noise only: --lone-seeds
            m = run_one(out, seed, variant, options)
            results[variant][seed] = m
            near = _mean([tg["nearest_mean"] for tg in m["targets"]])
            p95 = max((tg["nearest_p95"] for tg in m["targets"] if tg["nearest_p95"] is not None), default=None)
            cen = _mean([tg["centroid_mean"] for tg in m["targets"]])
            print(
                f"{f'seed {seed} {variant}':<22}{_f(near):>13}{_f(p95):>8}{_f(cen):>10}"
                f"{_f(m['target_contacts'], 'd'):>10}"
                f"{_f(m['convergence_s'], '.1f'):>8}{_f(m['odom_position_rmse']):>11}"
                f"{_f(m['target_velocity_rmse']):>9}{m['wall_s']:>8.0f}",
                flush=True,
            )
    summary = summarize(results)
    summary.update(
        seeds=options.seeds,
        duration_s=options.duration,
        robots=options.robots,
        targets=options.targets,
        settle_s=options.settle,
        node_overrides=options.set,
        bags=str(out),
    )
    (out / "bench_tracking.json").write_text(json.dumps({"summary": summary, "runs": results}, indent=1))
    print(json.dumps(summary))
    return 0


if __name__ == "__main__":
    sys.exit(main())

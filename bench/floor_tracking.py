"""The default scenario's tracking figures on bench/floor.py's chain (issue 10 rows 1 and 2), with
node parameters overridden, for side-by-side runs of a behaviour parameter without the graph.

Steps the floor (the world and every robot's eight nodes' core work in one process, bench/floor.py)
and reads ground truth each tick, then judges it with the report's own measures
(swarm_tracking.report.metrics): the lattice convergence time (the per-tick mean lattice error stays
below 0.05 to the end), each target's nearest robot from 15 s after it was acquired (first within
d_max of a robot) as mean / p95, robot-target contacts and the closest robot-target surface gap; and the
robots' estimators' re-initialisations of the target block by cause (core.ekf REINIT_CAUSES) with the target
measurements flagged partly occluded and those coasted (``estimator_counts``, whole run and after 20 s).

    python bench/floor_tracking.py [--scenario default] [--robots N] [--ticks 1200] [--seed 1]
        [--scenario-set key=value] [--set node.param=value]

e.g. ``--set target_tracker.mutual_s1=keep`` or ``--scenario-set swarm.attraction_gain=0``. Also the figures
test/test_swarm_e2e.py's slow-target run asserts at the last tick (the swarm's centroid to each target, its
nearest robot, the mean distance over the start's, the largest nearest-neighbour distance), e.g.
``--scenario one_slow_target --seed 2 --ticks 600``. With ``--fault`` (swarm_launch's syntax: kill, freeze,
add) it also gives what test/test_faults_launch.py asserts of a killed body, its largest move in one tick from
2 s after its death, and whether that step ever grew (a push) rather than shrank (coasting), e.g.
``--robots 4 --ticks 200 --fault freeze:robot_0@3 --fault kill:robot_2@4 --fault add:robot_4@5`` (0.0078 m
with the defaults, 0.0170 m with attraction_gain 1.0, as the launcher's CI run: the floor's take on the
faults agreed here, but this loop is not checked bit for bit; bench/floor_report.py steps faults through
floor.run_floor, which test/test_faults_launch.py checks against the graph's digest). Prints a table, then as
its last line ``{"seed": .., "ticks": .., "overrides": {..}, "scenario_overrides": [..], "convergence_s": ..,
"final_mean": .., "red_p95": .., "blue_p95": .., "contacts_robot_target": .., "min_gap_robot_target": .., ...,
"final": {..}}``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from floor import FloorRobot  # noqa: E402

from swarm_tracking.core.scenario import load_scenario  # noqa: E402
from swarm_tracking.core.world import World  # noqa: E402
from swarm_tracking.launcher.cli import with_cli_faults  # noqa: E402
from swarm_tracking.report import metrics as m  # noqa: E402
from swarm_tracking.report.sections.tracking import ACQUIRED_SETTLE  # noqa: E402


def _value(text: str):
    for cast in (int, float):
        try:
            return cast(text)
        except ValueError:
            pass
    return {"true": True, "false": False}.get(text.lower(), text)


def parse_overrides(items: list[str]) -> dict[str, dict]:
    """``node.param=value`` strings -> {node: {param: value}}; a malformed item names itself."""
    out: dict[str, dict] = {}
    for item in items:
        key, sep, value = item.partition("=")
        node, dot, name = key.partition(".")
        if not sep or not dot or not node or not name:
            raise SystemExit(f"--set {item!r}: expected node.param=value")
        out.setdefault(node, {})[name] = _value(value)
    return out


def final_figures(xy: np.ndarray, gxy: np.ndarray, start_xy: np.ndarray, start_gxy: np.ndarray) -> dict:
    """What test/test_swarm_e2e.py's slow-target run asserts, at the last tick: per target the swarm's
    centroid distance to it, its nearest robot, and the robots' mean distance to it over their mean at
    the start; and the largest nearest-neighbour distance (a robot that lost the lattice)."""
    final, targets = xy[-1], gxy[-1]
    out: dict = {"centroid_m": [], "nearest_m": [], "mean_ratio": []}
    for j in range(targets.shape[0]):
        distances = np.linalg.norm(final - targets[j], axis=1)
        out["centroid_m"].append(float(np.linalg.norm(final.mean(axis=0) - targets[j])))
        out["nearest_m"].append(float(distances.min()))
        out["mean_ratio"].append(float(distances.mean() / np.linalg.norm(start_xy - start_gxy[j], axis=1).mean()))
    pair = np.linalg.norm(final[:, None] - final[None], axis=-1) + np.diag(np.full(len(final), np.inf))
    out["max_nearest_neighbour_m"] = float(pair.min(axis=1).max()) if len(final) > 1 else None
    return out


def estimator_counts(robots) -> dict:
    """The robots' configured filters' re-initialisations of the target block by cause (core.ekf
    REINIT_CAUSES), and the measurements flagged partly occluded / of them coasted, summed over robots."""
    out = {cause: sum(r.filter.reinit_causes[cause] for r in robots) for cause in robots[0].filter.reinit_causes}
    out["occluded"] = sum(r.filter.occluded_measurements for r in robots)
    out["occluded_coasted"] = sum(r.filter.occluded_coasted for r in robots)
    return out


def run(scenario, ticks: int, overrides: dict[str, dict]) -> dict:
    """Step the floor ``ticks`` times and judge the ground truth (module docstring)."""
    world = World.from_scenario(scenario)
    try:  # the overrides reach the robots before their node configs are built (servo, filter, PID)
        robots = [FloorRobot(scenario, world.camera, overrides) for _ in range(world.robot_count)]
    except ValueError as exc:
        raise SystemExit(f"--set: {exc}") from None
    dt = 1.0 / float(scenario.tick_rate)
    ir = scenario.ir
    tick_ns = round(1e9 * dt)
    torques = np.zeros((world.robot_count, 3))
    start_xy, start_gxy = world.position.copy(), world.targets_at()[0].copy()
    start_n = world.robot_count
    xy, gxy, times, gaps = [], [], [], []
    counts_20 = estimator_counts(robots)
    dead_xy: list[np.ndarray] = []  # per tick, the killed robots' positions (nan before their death)
    for tick in range(ticks):
        if world.faults is not None:
            world.begin_tick(tick)
            while len(robots) < world.robot_count:  # an add fault: the new robot's nodes start now
                robots.append(FloorRobot(scenario, world.camera, overrides))
                torques = np.vstack([torques, np.zeros((1, 3))])
            dead = world.fault_state.dead
            dead_xy.append(np.array([world.position[r] if r in dead else [np.nan, np.nan] for r in range(start_n)]))
        frame = world.sense()
        for i, robot in enumerate(robots):
            torques[i] = robot.tick(
                tick * tick_ns, frame.ir_ranges[i], frame.images[i], frame.wheel_speeds[i], ir.d_min, ir.d_max, dt
            )
        world.step(torques, dt, int(scenario.physics_substeps))
        if tick + 1 == int(round(20.0 / dt)):  # the estimators' counts up to 20 s (docs/algorithms.md C.5)
            counts_20 = estimator_counts(robots)
        times.append(world.time)
        xy.append(world.poses()[:start_n, :2].copy())
        gxy.append(world.targets_at()[0].copy())
        gaps.append(world.min_clearances()[2])
    t, xy_a, gxy_a = np.array(times), np.array(xy), np.array(gxy)
    d_u, d_max = float(scenario.swarm.d_u), float(ir.d_max)
    errors, _ = m.lattice_errors(xy_a, d_u, d_max)
    mean, _ = m.per_tick_stats(errors)
    nearest = m.nearest_robot_distance(xy_a, gxy_a)
    cover = m.coverage(xy_a, gxy_a, d_max)
    per_target = []
    for j in range(gxy_a.shape[1]):
        seen = np.nonzero(nearest[:, j] <= d_max)[0]
        after = t >= t[seen[0]] + ACQUIRED_SETTLE if len(seen) else np.zeros(len(t), bool)
        kept = m.fraction(cover[t >= t[seen[0]], j]) if len(seen) else None  # within some robot's SB since acquired
        per_target.append(
            {"acquired_s": float(t[seen[0]]) if len(seen) else None, "kept": kept, **m.window_stats(nearest[after, j])}
        )
    # the longest episode above the threshold after 20 s, to tell a late blip from a lattice that never settled
    above = np.where(np.isfinite(mean), mean >= m.CONVERGENCE_THRESHOLD, True) & (t >= 20.0)
    dead_push = dead_growth = dead_last = None
    if dead_xy:  # test_faults_launch: a killed body's largest move between two ticks from 2 s after its death
        d = np.array(dead_xy)
        settled = np.isfinite(d[:, :, 0]) & (np.cumsum(np.isfinite(d[:, :, 0]), axis=0) > 2 * scenario.tick_rate)
        moves = np.abs(np.diff(d, axis=0)).max(axis=-1)
        moves = np.where(settled[1:] & settled[:-1], moves, np.nan)
        dead_push = float(np.nanmax(moves)) if np.isfinite(moves).any() else None
        # coasting (friction only) shrinks the step every tick; a step that grows was a push
        growth = np.diff(moves, axis=0)
        dead_growth = float(np.nanmax(growth)) if np.isfinite(growth).any() else None
        last = moves[-1][np.isfinite(moves[-1])]
        dead_last = float(last.max()) if len(last) else None
    counts_end = estimator_counts(robots)
    return {
        "estimator_counts": counts_end,
        "estimator_counts_after_20": {k: counts_end[k] - counts_20.get(k, 0) for k in counts_end},
        "dead_body_max_step_m": dead_push,
        "dead_body_step_growth_m": dead_growth,
        "dead_body_last_step_m": dead_last,
        "convergence_s": m.convergence_time(t, mean),
        "final_mean": float(mean[-1]),
        "mean_after_30": float(np.nanmean(mean[t >= 30.0])) if (t >= 30.0).any() else None,
        "ticks_above_after_20": int(above.sum()),
        "targets": per_target,
        "contacts_robot_target": int(world.contacts.robot_target.sum()),
        "contacts_robot_wall": int(world.contacts.robot_wall.sum()),
        "contacts_robot_robot": int(world.contacts.robot_robot.sum()),
        "min_gap_robot_target": float(np.min(gaps)),
        "travel_m": [float(v) for v in np.linalg.norm(np.diff(xy_a, axis=0), axis=-1).sum(axis=0)],
        "final": final_figures(xy_a, gxy_a, start_xy, start_gxy),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--scenario", default="default", help="scenario name or YAML path (default 'default')")
    parser.add_argument("--robots", type=int, default=None, help="robot count (default: the scenario's)")
    parser.add_argument("--ticks", type=int, default=1200, help="ticks to step (default 1200, 60 s simulated)")
    parser.add_argument("--seed", type=int, default=1, help="scenario seed (default 1)")
    parser.add_argument(
        "--scenario-set",
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="override a scenario key, e.g. swarm.attraction_gain=0 (the launcher derives the node parameters)",
    )
    parser.add_argument(
        "--fault",
        action="append",
        default=[],
        metavar="KIND:ROBOTS@T",
        help="swarm_launch's --fault (kill, freeze, add; the floor's take on it, not bit-exact with the launcher)",
    )
    parser.add_argument("--set", action="append", default=[], metavar="NODE.PARAM=VALUE", help="override a parameter")
    options = parser.parse_args()
    overrides = parse_overrides(options.set)
    scenario_overrides = {"seed": options.seed} | ({} if options.robots is None else {"robots.count": options.robots})
    for item in options.scenario_set:
        key, sep, value = item.partition("=")
        if not sep or not key:
            raise SystemExit(f"--scenario-set {item!r}: expected key=value")
        scenario_overrides[key] = _value(value)
    scenario = with_cli_faults(load_scenario(options.scenario, scenario_overrides), options.fault)
    r = run(scenario, options.ticks, overrides)
    fmt = lambda v: "-" if v is None else f"{v:.3f}"  # noqa: E731
    print(
        f"floor_tracking: {options.scenario}, {scenario.robots.count} robots, {options.ticks} ticks, "
        f"seed {options.seed}, scenario {options.scenario_set}, overrides {overrides}"
    )
    print(
        f"lattice converged at {fmt(r['convergence_s'])} s, final mean {r['final_mean']:.3f}, "
        f"mean after 30 s {fmt(r['mean_after_30'])}, ticks above 0.05 after 20 s {r['ticks_above_after_20']}"
    )
    for j, tg in enumerate(r["targets"]):
        print(
            f"target {j}: acquired {fmt(tg['acquired_s'])} s, kept {fmt(tg['kept'])}, "
            f"nearest robot from +15 s mean {fmt(tg['mean'])} "
            f"p95 {fmt(tg['p95'])} max {fmt(tg['max'])} m"
        )
    print(
        f"robot-target contacts {r['contacts_robot_target']}, min gap {r['min_gap_robot_target']:.3f} m; "
        f"robot-wall contacts {r['contacts_robot_wall']}, robot-robot contacts {r['contacts_robot_robot']}"
    )
    print(
        "target re-initialisations (whole run / after 20 s): "
        + ", ".join(f"{k} {v} / {r['estimator_counts_after_20'][k]}" for k, v in r["estimator_counts"].items())
    )
    f = r["final"]
    if r["dead_body_max_step_m"] is not None:
        print(
            f"a killed body's largest move in one tick, from 2 s after its death: {r['dead_body_max_step_m']:.4f} m "
            f"(largest growth of that step from one tick to the next, a push: {r['dead_body_step_growth_m']:.5f} m; "
            f"at the last tick {r['dead_body_last_step_m']:.4f} m)"
        )
    print(
        "at the end: centroid to target "
        + ", ".join(f"{v:.3f}" for v in f["centroid_m"])
        + " m, nearest robot "
        + ", ".join(f"{v:.3f}" for v in f["nearest_m"])
        + " m, mean distance / start "
        + ", ".join(f"{v:.3f}" for v in f["mean_ratio"])
        + f", largest nearest-neighbour distance {fmt(f['max_nearest_neighbour_m'])} m"
    )
    print(
        json.dumps(
            {
                "seed": options.seed,
                "ticks": options.ticks,
                "overrides": overrides,
                "scenario_overrides": options.scenario_set,
                "convergence_s": r["convergence_s"],
                "final_mean": r["final_mean"],
                "red_p95": r["targets"][0]["p95"] if r["targets"] else None,
                "blue_p95": r["targets"][1]["p95"] if len(r["targets"]) > 1 else None,
                "contacts_robot_target": r["contacts_robot_target"],
                "min_gap_robot_target": r["min_gap_robot_target"],
                "contacts_robot_wall": r["contacts_robot_wall"],
                "contacts_robot_robot": r["contacts_robot_robot"],
                "kept": [tg["kept"] for tg in r["targets"]],
                "p95": [tg["p95"] for tg in r["targets"]],
                "mean_after_30": r["mean_after_30"],
                "estimator_counts": r["estimator_counts"],
                "estimator_counts_after_20": r["estimator_counts_after_20"],
                "final": f,
                "dead_body_max_step_m": r["dead_body_max_step_m"],
                "dead_body_step_growth_m": r["dead_body_step_growth_m"],
                "dead_body_last_step_m": r["dead_body_last_step_m"],
            }
        )
    )


if __name__ == "__main__":
    main()

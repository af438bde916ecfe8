"""Scale benchmark (issue 9 §2): the swarm from 3 to 100 robots, in lockstep, recorded, against its floor.

For each robot count N (default 3, 7, 15, 30, 50, 100):

- **floor**: the same world and the same eight nodes' core work for N robots, stepped in one
  Python process without ROS (bench/floor.py: no messages, no DDS, no executors), in CPU ms per
  tick (world + every chain) and per robot (one chain);
- **graph**: a recorded lockstep run through swarm_launch (bench_speed.run: CPU from /proc, from
  the first tick on), with ``--isolation node`` at N = 3, ``robot`` up to 15 and ``group:K``
  above (K = ``--group``, default 6): RTF, CPU ms per tick of each robot's chain, of world_sim
  and of the recorder, peak RSS per process of each role, late robot-ticks;
- **overhead** = graph / floor: the CPU per tick of the graph's robots and world_sim over the
  floor's (the recorder is not counted: the floor has none).

Above 7 robots the arena and the placement box grow with sqrt(N/7), so the density stays that of
the default scenario (8 m arena, box [1, 1, 4, 4]); the targets keep their trajectories.

    python bench/bench_scale.py [--robots 7,30] [--duration 20] [--floor-ticks 60] [--group 6] [--seed 1]
                                [--lockstep-timeout 30]

``--duration`` (simulated s) defaults to 20 s up to 30 robots and 10 s above. On a shared
machine prefer the CPU figures to RTF and wall time (``uptime`` is printed with the table).
Last line: one JSON object {"rtf": {"7": ..}, "robot_cpu_ms": {..}, "world_ms": {..},
"recorder_ms": {..}, "floor_ms": {..}, "overhead": {..}, "late_ticks": {..}, ...}; floor_ms is
the floor's CPU ms per tick per robot chain, floor_tick_ms the floor's whole tick.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

import bench_speed  # noqa: E402  (sets the DDS environment and the import path of the package)
from floor import run_floor  # noqa: E402

from swarm_tracking.core.scenario import load_scenario  # noqa: E402

SIZES = (3, 7, 15, 30, 50, 100)
DEFAULT_ROBOTS = 7
ARENA_SIDE = 8.0  # config/default.yaml arena.width = height
PLACEMENT_BOX = (1.0, 1.0, 4.0, 4.0)  # config/default.yaml robots.placement_box


def scaled_overrides(robots: int) -> dict:
    """Scenario overrides for N robots: count, and above 7 the arena and placement box times sqrt(N/7)."""
    overrides: dict = {"robots.count": robots}
    if robots > DEFAULT_ROBOTS:
        scale = math.sqrt(robots / DEFAULT_ROBOTS)
        side = round(ARENA_SIDE * scale, 3)
        overrides["arena.width"] = overrides["arena.height"] = side
        overrides["robots.placement_box"] = [round(v * scale, 3) for v in PLACEMENT_BOX]
    return overrides


def launcher_args(overrides: dict) -> list[str]:
    args = []
    for key, value in overrides.items():
        if key not in ("robots.count", "seed"):  # --robots and --seed say those
            args += ["--set", f"{key}={json.dumps(value)}"]
    return args


def isolation_for(robots: int, group: int) -> str:
    if robots <= 3:
        return "node"
    return "robot" if robots <= 15 else f"group:{group}"


def measure(robots: int, options) -> dict:
    overrides = scaled_overrides(robots)
    if options.lockstep_timeout is not None:
        overrides["lockstep_timeout"] = options.lockstep_timeout
    if options.seed is not None:
        overrides["seed"] = options.seed
    scenario = load_scenario("default", overrides)
    floor = run_floor(scenario, options.floor_ticks)
    duration = options.duration if options.duration is not None else (20.0 if robots <= 30 else 10.0)
    isolation = isolation_for(robots, options.group)
    tmp = Path(tempfile.mkdtemp(prefix=f"bench_scale_{robots}_"))
    try:
        graph = bench_speed.run(robots, duration, isolation, options.seed, tmp, launcher_args(overrides))
    except SystemExit as failed:  # the launcher failed: keep its run directory (logs) and say so
        print(f"bench_scale: {robots} robots: {failed}; run kept in {tmp}", file=sys.stderr, flush=True)
        raise
    shutil.rmtree(tmp, ignore_errors=True)
    graph_tick = robots * graph["robot_cpu_ms_per_tick"] + graph["world_cpu_ms_per_tick"]
    return {
        "robots": robots,
        "isolation": isolation,
        "arena_m": scenario.arena.width,
        "duration_s": duration,
        "floor": floor,
        "graph": graph,
        "overhead": graph_tick / floor["tick_ms"],
        "overhead_robot": graph["robot_cpu_ms_per_tick"] / floor["robot_ms"],
    }


def print_table(results: list[dict]) -> None:
    columns = [
        ("N", lambda r: f"{r['robots']}"),
        ("layout", lambda r: r["isolation"]),
        ("arena m", lambda r: f"{r['arena_m']:.1f}"),
        ("sim s", lambda r: f"{r['duration_s']:.0f}"),
        ("procs", lambda r: f"{r['graph']['processes']}"),
        ("RTF", lambda r: f"{r['graph']['rtf']:.3f}"),
        ("wall s", lambda r: f"{r['graph']['wall_s']:.0f}"),
        ("robot ms", lambda r: f"{r['graph']['robot_cpu_ms_per_tick']:.1f}"),
        ("world ms", lambda r: f"{r['graph']['world_cpu_ms_per_tick']:.1f}"),
        ("rec ms", lambda r: f"{r['graph']['recorder_cpu_ms_per_tick']:.1f}"),
        ("floor robot ms", lambda r: f"{r['floor']['robot_ms']:.1f}"),
        ("floor tick ms", lambda r: f"{r['floor']['tick_ms']:.0f}"),
        ("overhead", lambda r: f"{r['overhead']:.2f}"),
        ("late", lambda r: f"{r['graph']['late_ticks']}"),
        ("RSS MB robot/world/rec", lambda r: "/".join(f"{r['graph'][k]:.0f}" for k in RSS_KEYS)),
    ]
    rows = [[head for head, _ in columns]] + [[cell(r) for _, cell in columns] for r in results]
    widths = [max(len(row[i]) for row in rows) for i in range(len(columns))]
    for row in rows:
        print("  ".join(cell.rjust(width) for cell, width in zip(row, widths)))
    print(
        "robot/world/rec ms: CPU ms per tick of one robot's chain (all its processes), world_sim, the recorder; "
        "floor: the same core work without ROS; overhead = graph (robots + world) / floor tick"
    )
    for r in results:
        nodes = ", ".join(f"{k} {v:.2f}" for k, v in r["floor"]["node_ms"].items())
        print(f"floor N={r['robots']}: world {r['floor']['world_ms']:.1f} ms/tick; per robot: {nodes}")


RSS_KEYS = ("peak_rss_mb_robot", "peak_rss_mb_world", "peak_rss_mb_recorder")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument(
        "--robots",
        default=",".join(map(str, SIZES)),
        help="comma-separated robot counts (default 3,7,15,30,50,100)",
    )
    parser.add_argument("--duration", type=float, default=None, help="simulated seconds of every graph run")
    parser.add_argument("--floor-ticks", type=int, default=60, help="ticks of the floor (default 60)")
    parser.add_argument("--group", type=int, default=6, help="robots per process above 15 robots (default 6)")
    parser.add_argument("--seed", type=int, default=None, help="the scenario's seed unless given")
    parser.add_argument(
        "--lockstep-timeout",
        type=float,
        default=None,
        help="wall seconds a tick waits for the robots (default: the scenario's 2 s); on a machine so loaded "
        "that a healthy process needs longer per tick, a larger value keeps its ticks slow instead of late",
    )
    options = parser.parse_args()
    try:
        sizes = [int(v) for v in options.robots.split(",") if v.strip()]
    except ValueError:
        parser.error(f"--robots {options.robots!r}: expected comma-separated integers, e.g. 7,30")
    if not sizes or min(sizes) < 1:
        parser.error("--robots: every count must be >= 1")
    results = []
    for robots in sizes:
        print(f"bench_scale: {robots} robots ...", file=sys.stderr, flush=True)
        results.append(measure(robots, options))
    load = os.getloadavg()
    print(f"machine: {os.cpu_count()} cores, load average {load[0]:.1f} {load[1]:.1f} {load[2]:.1f} at the end")
    print_table(results)

    def per_size(value) -> dict:
        return {str(r["robots"]): round(value(r), 3) for r in results}

    out = {
        "rtf": per_size(lambda r: r["graph"]["rtf"]),
        "robot_cpu_ms": per_size(lambda r: r["graph"]["robot_cpu_ms_per_tick"]),
        "world_ms": per_size(lambda r: r["graph"]["world_cpu_ms_per_tick"]),
        "recorder_ms": per_size(lambda r: r["graph"]["recorder_cpu_ms_per_tick"]),
        "floor_ms": per_size(lambda r: r["floor"]["robot_ms"]),
        "floor_tick_ms": per_size(lambda r: r["floor"]["tick_ms"]),
        "overhead": per_size(lambda r: r["overhead"]),
        "late_ticks": {str(r["robots"]): r["graph"]["late_ticks"] for r in results},
        "peak_rss_mb": {str(r["robots"]): {k[12:]: r["graph"][k] for k in RSS_KEYS} for r in results},
        "isolation": {str(r["robots"]): r["isolation"] for r in results},
        "wall_s": per_size(lambda r: r["graph"]["wall_s"]),
        "load_average": round(load[0], 2),
        "ground_truth_sha256": {str(r["robots"]): r["graph"]["ground_truth_sha256"] for r in results},
    }
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())

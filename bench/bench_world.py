"""World benchmark (issue 2): the cost of one world tick with sensors, and realtime pacing.

1. Core only (no ROS): ``World.step`` (physics, ``physics_substeps`` substeps with contacts) plus
   ``World.sense`` (IR sweep of every robot, camera images rendered with OpenCV, encoders) per
   tick, for N = 7, 30 and 100 robots. The arena grows with N so that the robots fit at the
   scenario's minimum separation (side 8 m at N = 7, about 1.2 m per robot per side beyond);
   each robot gets a constant torque so that the contact code works too. The camera is the most
   expensive part, so the table also gives the tick without it.
2. ROS: ``world_sim`` as a real process in realtime mode (no robot processes attached: the
   robots stand still), /clock received in this process; pacing error = |wall arrival time of
   each /clock message - the wall time it is due| (first message as the origin), for one robot at
   real_time_factor 1 and 2 (the pacing itself), and the real-time factor reached with 7 robots
   asked for 1 (a tick that costs more than its budget makes the world fall behind instead).

    python bench/bench_world.py [--ticks 100] [--pacing-seconds 5]

Last line: one JSON object, {"world_step_ms": {"7": .., "30": .., "100": ..}, "world_step_no_camera_ms": {..},
"world_step_cpu_ms": {..} (the same ticks in CPU ms of this thread), "world_step_no_camera_cpu_ms": {..},
"pacing_error_ms": {"rtf_1": {"mean": .., "p95": .., "max": ..}, "rtf_2": {..}}, ...}.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import random
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")  # DDS stays on this host
os.environ.setdefault("ROS_DOMAIN_ID", str(random.SystemRandom().randint(1, 101)))

from swarm_tracking.core.scenario import Scenario, load_scenario  # noqa: E402
from swarm_tracking.core.world import World  # noqa: E402

COUNTS = (7, 30, 100)


def scenario_for(count: int) -> Scenario:
    side = max(8.0, 1.2 * math.sqrt(count) + 3.0)
    return load_scenario(
        "default",
        {
            "robots.count": count,
            "arena.width": side,
            "arena.height": side,
            "robots.placement_box": [1.0, 1.0, side - 1.0, side - 1.0],
        },
    )


def tick_cost_ms(count: int, ticks: int, camera: bool) -> tuple[float, float]:
    """Wall and CPU (this thread) ms of one tick, sense + step: on a shared machine the CPU
    figure is the one to compare (a preempted tick costs wall time, not CPU)."""
    scenario = scenario_for(count)
    world = World.from_scenario(scenario)
    dt = 1.0 / scenario.tick_rate
    substeps = int(scenario.physics_substeps)
    torques = np.tile([0.05, -0.02, 0.03], (count, 1))
    world.sense(render_camera=camera)  # warm-up: caches, first OpenCV calls
    started, cpu = time.perf_counter(), time.thread_time()
    for _ in range(ticks):
        world.sense(render_camera=camera)
        world.step(torques, dt, substeps)
    return (time.perf_counter() - started) / ticks * 1e3, (time.thread_time() - cpu) / ticks * 1e3


def pacing_errors_ms(real_time_factor: float, seconds: float, robots: int = 1) -> dict:
    import rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rosgraph_msgs.msg import Clock

    rclpy.init()
    node = rclpy.create_node("bench_world_pacing")
    arrivals: list[tuple[float, float]] = []  # (wall s, sim s)
    qos = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)
    node.create_subscription(
        Clock, "/clock", lambda m: arrivals.append((time.monotonic(), m.clock.sec + m.clock.nanosec * 1e-9)), qos
    )
    world_sim = Path(sys.executable).parent / "world_sim"
    proc = subprocess.Popen(
        [
            str(world_sim),
            "--ros-args",
            "-p",
            "mode:=realtime",
            "-p",
            f"real_time_factor:={real_time_factor}",
            "-p",
            f"duration:={seconds * real_time_factor}",
            "-p",
            f"robots.count:={robots}",
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        while proc.poll() is None:
            rclpy.spin_once(node, timeout_sec=0.01)
        for _ in range(20):
            rclpy.spin_once(node, timeout_sec=0.01)
    finally:
        if proc.poll() is None:
            proc.kill()
        node.destroy_node()
        rclpy.shutdown()
    if len(arrivals) < 10:
        raise RuntimeError(f"only {len(arrivals)} /clock messages received: {proc.stderr.read()[-2000:]}")
    # discovery may miss the first ticks: the origin is the first message received
    wall = np.array([a[0] for a in arrivals])
    sim = np.array([a[1] for a in arrivals])
    due = wall[0] + (sim - sim[0]) / real_time_factor
    error = np.abs(wall - due)[1:-1] * 1e3  # the last /clock is the final state, published after the run
    reached = (sim[-2] - sim[0]) / (wall[-2] - wall[0])
    return {
        "mean": round(float(error.mean()), 3),
        "p95": round(float(np.percentile(error, 95)), 3),
        "max": round(float(error.max()), 3),
        "messages": len(arrivals),
        "real_time_factor_reached": round(float(reached), 3),
    }


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--ticks", type=int, default=100, help="ticks timed per robot count")
    parser.add_argument(
        "--pacing-seconds", type=float, default=5.0, help="wall seconds of each realtime run (0: no pacing runs)"
    )
    args = parser.parse_args(argv)

    with_camera = {n: tick_cost_ms(n, args.ticks, camera=True) for n in COUNTS}
    without = {n: tick_cost_ms(n, args.ticks, camera=False) for n in COUNTS}
    step = {str(n): round(with_camera[n][0], 3) for n in COUNTS}
    no_camera = {str(n): round(without[n][0], 3) for n in COUNTS}
    step_cpu = {str(n): round(with_camera[n][1], 3) for n in COUNTS}
    no_camera_cpu = {str(n): round(without[n][1], 3) for n in COUNTS}
    tick_budget_ms = 1e3 / load_scenario("default").tick_rate
    print(f"world tick with sensors (core, {args.ticks} ticks each; budget at 20 Hz: {tick_budget_ms:.0f} ms)")
    print(
        f"{'robots':>7} {'tick ms':>9} {'CPU ms':>8} {'no camera ms':>13} {'CPU ms':>8} {'per robot CPU ms':>17} "
        f"{'x 20 Hz budget':>15}"
    )
    for n in COUNTS:
        k = str(n)
        print(
            f"{n:>7} {step[k]:>9.2f} {step_cpu[k]:>8.2f} {no_camera[k]:>13.2f} {no_camera_cpu[k]:>8.2f} "
            f"{step_cpu[k] / n:>17.3f} {step[k] / tick_budget_ms:>15.2f}"
        )

    pacing: dict = {}
    seven = None
    if args.pacing_seconds > 0:
        pacing = {f"rtf_{rtf:g}": pacing_errors_ms(rtf, args.pacing_seconds) for rtf in (1.0, 2.0)}
        seven = pacing_errors_ms(1.0, args.pacing_seconds, robots=7)
        print("\nrealtime pacing of world_sim (no robot processes): |wall arrival - due| of /clock")
        heads = [("robots", 7), ("rtf", 5), ("mean ms", 9), ("p95 ms", 8), ("max ms", 8), ("messages", 9)]
        heads.append(("rtf reached", 12))
        print(" ".join(f"{head:>{width}}" for head, width in heads))
        for (robots, key), p in [((1, k), v) for k, v in pacing.items()] + [((7, "rtf_1"), seven)]:
            print(
                f"{robots:>7} {key[4:]:>5} {p['mean']:>9.2f} {p['p95']:>8.2f} {p['max']:>8.2f} {p['messages']:>9d} "
                f"{p['real_time_factor_reached']:>12.3f}"
            )

    print(
        json.dumps(
            {
                "world_step_ms": step,
                "world_step_no_camera_ms": no_camera,
                "world_step_cpu_ms": step_cpu,
                "world_step_no_camera_cpu_ms": no_camera_cpu,
                "per_robot_ms": {k: round(v / int(k), 4) for k, v in step.items()},
                "step_over_tick_budget": {k: round(v / tick_budget_ms, 3) for k, v in step.items()},
                "pacing_error_ms": pacing,
                "pacing_7_robots_rtf_1": seven,
            }
        )
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Speed benchmark (issue 9): the default scenario in lockstep, recorded, through swarm_launch.

Runs ``swarm_launch --record`` on the default scenario (7 robots unless ``--robots``), and
measures, over the ticking part of the run only (from the first /clock message, received by a
node of this process, to the end; the startup's imports and discovery are not counted, nor the
ticks before that message, which its reader can miss while it matches):

- RTF: simulated seconds over wall seconds (world_sim's summary);
- CPU ms per tick of each robot's chain: the CPU of every robot process (all threads, /proc)
  over ticks and robots, so the figure holds for any ``--isolation``;
- the recorder's and world_sim's CPU ms per tick;
- late robot-ticks (world_sim's summary) and the ground-truth digest (lockstep must not change).

    python bench/bench_speed.py [--robots 7] [--duration 20] [--isolation robot] [--seed 1] [--executors]

``--executors`` first measures the CPU per message of rclpy's SingleThreadedExecutor and of our
LeanExecutor in one process (8 nodes in a ring, each forwarding to the next), and of the
LeanExecutor with in-process delivery (``lean+intra``: ros.intra's publishers and subscriptions).

Timings on a shared machine are noisy: compare runs made side by side (A/B), not absolute figures.
Last line: one JSON object {"rtf_7": .., "robot_cpu_ms_per_tick": .., "recorder_cpu_ms_per_tick": ..,
"world_cpu_ms_per_tick": .., "late_ticks": .., "ticks": .., "wall_s": .., "ground_truth_sha256": ..}
(``rtf_<N>`` with N the robot count).
"""

from __future__ import annotations

import argparse
import json
import os
import random
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")  # DDS stays on this host
os.environ.setdefault("ROS_DOMAIN_ID", str(random.SystemRandom().randint(1, 101)))

from swarm_tracking import localhost_discovery_default  # noqa: E402
from swarm_tracking.launcher.children import process_resources  # noqa: E402

localhost_discovery_default()  # the project's DDS defaults (its Fast DDS profile) for this process too


def launcher() -> str:
    path = Path(sys.executable).parent / "swarm_launch"
    if not path.exists():
        raise SystemExit(f"{path} missing: run scripts/setup first")
    return str(path)


def run(
    robots: int,
    duration: float,
    isolation: str,
    seed: int | None,
    out: Path,
    extra: list[str] | None = None,
    startup_timeout: float = 600.0,
) -> dict:
    """One recorded lockstep run through swarm_launch (``extra``: more launcher arguments, e.g.
    ``--set KEY=VALUE``); the figures of the module docstring, per role and per process."""
    import rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rosgraph_msgs.msg import Clock

    from swarm_tracking.ros.runtime import make_executor

    bag = out / "bag"
    argv = [launcher(), "--robots", str(robots), "--duration", str(duration), "--isolation", isolation]
    argv += ["--record", str(bag), "--quiet"] + (["--seed", str(seed)] if seed is not None else [])
    argv += ["--startup-timeout", str(startup_timeout), *(extra or [])]  # a loaded machine connects slowly
    rclpy.init()
    node = rclpy.create_node("bench_speed")
    # the simulated time of the first /clock this process received: its reader can match world_sim's
    # writer after the run has begun (a fast start-up: 1.8 s, 36 ticks, seen), and the CPU sampled
    # then leaves those ticks out, so they are not counted either
    first_tick: list[float] = []
    node.create_subscription(
        Clock,
        "/clock",
        lambda msg: first_tick.append(msg.clock.sec + msg.clock.nanosec * 1e-9) if not first_tick else None,
        QoSProfile(depth=10, reliability=ReliabilityPolicy.RELIABLE),
    )
    executor = make_executor()
    executor.add_node(node)
    log = open(out / "launch.log", "w")
    proc = subprocess.Popen(argv, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
    at_first_tick: dict[int, float] = {}
    try:
        while proc.poll() is None:
            executor.spin_once(timeout_sec=0.05)
            if first_tick and not at_first_tick:
                record = json.loads((bag / "launch.json").read_text())
                for child in record["children"]:
                    at_first_tick[child["pid"]] = process_resources(child["pid"]).get("cpu_seconds", 0.0)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, 9)
        proc.wait()
        log.close()
        node.destroy_node()
        rclpy.shutdown()
    if proc.returncode != 0:
        raise SystemExit(f"swarm_launch exited {proc.returncode}; see {out / 'launch.log'}")
    record = json.loads((bag / "launch.json").read_text())
    summary = json.loads((bag / "summary.json").read_text())
    # the ticks the CPU samples span: from the tick of the first /clock seen to the end
    all_ticks = summary["ticks"]
    ticks = all_ticks
    if first_tick and all_ticks:
        ticks -= int(round(first_tick[0] / (summary["sim_time"] / all_ticks)))

    def run_cpu(role: str) -> float:
        children = [c for c in record["children"] if c["role"] == role]
        return sum(c.get("cpu_seconds", 0.0) - at_first_tick.get(c["pid"], 0.0) for c in children)

    def peak_rss(role: str) -> float:
        return max((c.get("max_rss_mb", 0.0) for c in record["children"] if c["role"] == role), default=0.0)

    world = next((c for c in record["children"] if c["role"] == "world"), {})
    # world_sim's CPU: launch.json's (sampled by the launcher while it runs) from the first tick on,
    # else the summary's own figure (world_sim's process time over its ticking part)
    world_cpu = run_cpu("world") if "cpu_seconds" in world else summary.get("cpu_seconds", float("nan"))
    world_ticks = ticks if "cpu_seconds" in world else all_ticks

    return {
        "robots": robots,
        "isolation": isolation,
        "ticks": all_ticks,
        "ticks_measured": ticks,
        "wall_s": summary["wall_time"],
        "rtf": summary["real_time_factor"],
        "robot_cpu_ms_per_tick": 1e3 * run_cpu("robot") / ticks / robots,
        "recorder_cpu_ms_per_tick": 1e3 * run_cpu("recorder") / ticks,
        "world_cpu_ms_per_tick": 1e3 * world_cpu / world_ticks,
        "late_ticks": sum(r["late_ticks"] for r in summary["robots"]),
        "commands": sum(r["commands"] for r in summary["robots"]),
        "peak_rss_mb": max((c.get("max_rss_mb", 0.0) for c in record["children"]), default=0.0),
        "peak_rss_mb_robot": peak_rss("robot"),
        "peak_rss_mb_world": peak_rss("world"),
        "peak_rss_mb_recorder": peak_rss("recorder"),
        "processes": len(record["children"]),
        "ground_truth_sha256": summary.get("ground_truth_sha256"),
    }


def executor_cost(kind: str, nodes: int = 8, messages: int = 3000) -> float:
    """CPU us per message delivered inside one process: ``nodes`` nodes in a ring, each
    forwarding what it receives to the next (like a robot's chain), one executor spinning."""
    import rclpy
    from std_msgs.msg import Header

    from swarm_tracking.ros import intra
    from swarm_tracking.ros.qos import RELIABLE
    from swarm_tracking.ros.runtime import make_executor

    in_process = kind == "lean+intra"
    os.environ["SWARM_EXECUTOR"] = kind.split("+")[0]
    rclpy.init()
    try:
        executor = make_executor()
        ring = [rclpy.create_node(f"ring_{i}", enable_rosout=False) for i in range(nodes)]
        publish = intra.create_publisher if in_process else lambda n, *a: n.create_publisher(*a)
        subscribe = intra.create_subscription if in_process else lambda n, *a: n.create_subscription(*a)
        pubs = [publish(n, Header, f"/bench_ring/n{i}", RELIABLE) for i, n in enumerate(ring)]
        count = [0]

        def forward(i):
            def on_message(msg):
                count[0] += 1
                if count[0] < messages:
                    pubs[(i + 1) % nodes].publish(msg)

            return on_message

        for i, n in enumerate(ring):
            subscribe(n, Header, f"/bench_ring/n{(i - 1) % nodes}", forward(i), RELIABLE)
            executor.add_node(n)
        deadline = time.monotonic() + 10.0
        while any(p.get_subscription_count() == 0 for p in pubs) and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        cpu = time.process_time()
        pubs[0].publish(Header())
        while count[0] < messages and time.monotonic() < deadline + 60.0:
            executor.spin_once(timeout_sec=0.1)
        per_message = 1e6 * (time.process_time() - cpu) / max(count[0], 1)
        for n in ring:  # gone before the next kind's ring: its publishers would look like outside ones
            n.destroy_node()
        return per_message
    finally:
        os.environ.pop("SWARM_EXECUTOR", None)
        rclpy.shutdown()


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--robots", type=int, default=7)
    parser.add_argument("--duration", type=float, default=20.0, help="simulated seconds (default 20)")
    parser.add_argument("--isolation", default="robot", help="node | robot | group:K (default robot)")
    parser.add_argument("--seed", type=int, default=None, help="the scenario's seed unless given")
    parser.add_argument("--keep", type=Path, default=None, help="keep the run (bag, logs) in this new directory")
    parser.add_argument(
        "--executors", action="store_true", help="also the CPU per message of each executor (8-node ring, one process)"
    )
    options = parser.parse_args()
    per_message = {}
    if options.executors:
        for kind in ("single", "lean", "lean+intra"):
            per_message[kind] = executor_cost(kind)
            print(f"executor {kind}: {per_message[kind]:.0f} us of CPU per message (8-node ring, one process)")
    if options.keep is not None:
        options.keep.mkdir(parents=True)
        result = run(options.robots, options.duration, options.isolation, options.seed, options.keep)
    else:
        with tempfile.TemporaryDirectory(prefix="bench_speed_") as tmp:
            result = run(options.robots, options.duration, options.isolation, options.seed, Path(tmp))
    rows = [
        ("robots / isolation", f"{result['robots']} / {result['isolation']}"),
        ("ticks", f"{result['ticks']}"),
        ("wall s (ticking)", f"{result['wall_s']:.1f}"),
        ("RTF", f"{result['rtf']:.3f}"),
        ("robot chain CPU ms / tick / robot", f"{result['robot_cpu_ms_per_tick']:.1f}"),
        ("recorder CPU ms / tick", f"{result['recorder_cpu_ms_per_tick']:.1f}"),
        ("world_sim CPU ms / tick", f"{result['world_cpu_ms_per_tick']:.1f}"),
        ("late robot-ticks", f"{result['late_ticks']}"),
        ("peak RSS MB (largest process)", f"{result['peak_rss_mb']:.0f}"),
        ("ground truth sha256", f"{result['ground_truth_sha256']}"),
    ]
    width = max(len(k) for k, _ in rows)
    for key, value in rows:
        print(f"{key:<{width}}  {value}")
    out = {f"rtf_{result['robots']}": round(result["rtf"], 4)}
    out.update({k: (round(v, 3) if isinstance(v, float) else v) for k, v in result.items() if k != "rtf"})
    if per_message:
        out["executor_us_per_message"] = {k: round(v, 1) for k, v in per_message.items()}
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())

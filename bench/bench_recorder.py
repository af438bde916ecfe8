"""Recorder benchmark (issue 9): the CPU the recorder's own Python spends per tick, without DDS.

swarm_record's writer thread writes each wake's messages into the bag (``bag/sink.py``,
``bag/writer.py``). This replays the messages of a tick of an N-robot lockstep run through it,
``--ticks`` times, in two ways, back to back ``--repeat`` times (CPU time of this thread):

- **plain**: ``BagWriter.write`` of each message (``mcap.Writer.add_message``);
- **batch**: ``BagWriter.write_batch`` of each wake's messages (the recorder's path since issue 9).

The two bags are checked to be the same, byte for byte. The messages are those of a recorded bag
(``--bag DIR_OR_MCAP``, e.g. a ``bench_scale.py`` run kept with its bag) in file order, cut into
wakes of ``--wake`` messages, or by default a synthetic tick of ``--robots`` robots: every topic of
the topic table with the size it has in a 30-robot run (bench_scale), one /clock, and one image
in ten (``--images every:10``, the default), each message a valid stamp and pseudo-random bytes.
zstd chunks of 1 MB as the recorder writes them (``--zstd-level``, default the bags' 1: bag/_zstd.py);
``--compression none`` shows the Python alone.

    python bench/bench_recorder.py [--robots 30] [--ticks 200] [--repeat 3] [--bag PATH]

Last line: one JSON object {"plain_ms_per_tick": .., "batch_ms_per_tick": .., "messages_per_tick": ..,
"plain_us_per_message": .., "batch_us_per_message": .., "same_bytes": true, ...} (minimum over the repeats).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import shutil
import struct
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import mcap.writer  # noqa: E402

import swarm_tracking.bag  # noqa: E402,F401  (zstd for mcap)
from swarm_tracking.bag import _zstd  # noqa: E402
from swarm_tracking.bag.writer import BagWriter  # noqa: E402

#: per robot and tick: (topic below /robot_i/, type, CDR bytes), as measured in a 30-robot bag
ROBOT_TOPICS = (
    ("camera/camera_info", "sensor_msgs/msg/CameraInfo", 384),
    ("camera/features", "sensor_msgs/msg/PointCloud2", 407),
    ("cmd_vel", "geometry_msgs/msg/TwistStamped", 84),
    ("interaction/goal", "geometry_msgs/msg/PointStamped", 60),
    ("ir/scan", "sensor_msgs/msg/LaserScan", 1510),
    ("ir/sweep", "sensor_msgs/msg/LaserScan", 790),
    ("observation/neighbors", "geometry_msgs/msg/PoseArray", 534),
    ("observation/targets", "geometry_msgs/msg/PoseArray", 102),
    ("odom", "nav_msgs/msg/Odometry", 740),
    ("odom_ekf", "nav_msgs/msg/Odometry", 740),
    ("servo/status", "diagnostic_msgs/msg/DiagnosticArray", 606),
    ("tf", "tf2_msgs/msg/TFMessage", 116),
    ("tracking/neighbors", "geometry_msgs/msg/PoseArray", 155),
    ("tracking/target", "geometry_msgs/msg/PointStamped", 60),
    ("tracking/target_estimate", "nav_msgs/msg/Odometry", 736),
    ("tracking/target_estimate_ekf", "nav_msgs/msg/Odometry", 736),
    ("wheels/command", "sensor_msgs/msg/JointState", 124),
    ("wheels/state", "sensor_msgs/msg/JointState", 156),
    ("observation/neighbors", "geometry_msgs/msg/PoseArray", 534),  # published twice a tick
)
IMAGE = ("camera/image_raw", "sensor_msgs/msg/Image", 57676)
WORLD_TOPICS = (
    ("/clock", "rosgraph_msgs/msg/Clock", 12),
    ("/world/robots", "geometry_msgs/msg/PoseArray", 1708),
    ("/world/targets", "geometry_msgs/msg/PoseArray", 140),
    ("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray", 127),
)
TICK_NS = 50_000_000


def _cdr(size: int, stamp_ns: int, rng: np.random.Generator) -> bytes:
    """``size`` bytes: a little-endian CDR header, a stamp, then bytes that compress about as a
    run's do (mostly small values)."""
    body = (rng.integers(0, 4, size=max(0, size - 12), dtype=np.uint8) * 17).tobytes()
    return b"\x00\x01\x00\x00" + struct.pack("<iI", *divmod(stamp_ns, 1_000_000_000)) + body


def synthetic(robots: int, ticks: int, image_every: int, seed: int = 1):
    """(topics [(name, type)], wakes [[(topic index, log time, data, publish time, sequence)]]): one wake a tick."""
    rng = np.random.default_rng(seed)
    topics = [(name, kind) for name, kind, _ in WORLD_TOPICS]
    sizes = [size for _, _, size in WORLD_TOPICS]
    for i in range(robots):
        for name, kind, size in (*ROBOT_TOPICS, IMAGE):
            if (f"/robot_{i}/{name}", kind) not in topics:
                topics.append((f"/robot_{i}/{name}", kind))
                sizes.append(size)
    image_topics = {k for k, (name, _) in enumerate(topics) if name.endswith("image_raw")}
    twice = {k for k, (name, _) in enumerate(topics) if name.endswith("observation/neighbors")}
    wakes = []
    for tick in range(ticks):
        stamp = tick * TICK_NS
        wake = []
        for k, size in enumerate(sizes):
            if k in image_topics and (image_every == 0 or tick % image_every):
                continue
            for _ in range(2 if k in twice else 1):
                wake.append((k, stamp, _cdr(size, stamp, rng), stamp, tick))
        wakes.append(wake)
    return topics, wakes


def from_bag(path: Path, wake: int):
    """The messages of a recorded bag in file order, cut into wakes of ``wake`` messages."""
    from mcap.reader import make_reader

    mcap = path if path.suffix == ".mcap" else next(Path(path).glob("*.mcap"))
    with open(mcap, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        ids = sorted(summary.channels)
        index = {cid: k for k, cid in enumerate(ids)}
        topics = [(summary.channels[c].topic, summary.schemas[summary.channels[c].schema_id].name) for c in ids]
        messages = [
            (index[m.channel_id], m.log_time, m.data, m.publish_time, m.sequence)
            for _, _, m in reader.iter_messages(log_time_order=False)
        ]
    ticks = max(1, _clock_count(topics, messages))
    return topics, [messages[i : i + wake] for i in range(0, len(messages), wake)], ticks


def _clock_count(topics, messages) -> int:
    clock = {k for k, (name, _) in enumerate(topics) if name == "/clock"}
    return sum(1 for m in messages if m[0] in clock)


def write(directory: Path, topics, wakes, batch: bool, compression: str) -> tuple[float, str]:
    """CPU s of this thread to write every wake, and the sha256 of the .mcap."""
    writer = BagWriter(directory, compression=compression, flush_period=None)
    ids = [writer.add_topic(name, kind, [], msgdef="", type_description_hash="RIHS01_bench") for name, kind in topics]
    wakes = [[(ids[k], t, d, p, s) for k, t, d, p, s in wake] for wake in wakes]
    started = time.thread_time()
    if batch:
        for wake in wakes:
            writer.write_batch(wake)
    else:
        for wake in wakes:
            for message in wake:
                writer.write(*message)
    writer.flush()  # the last chunk compressed in the figure
    cpu = time.thread_time() - started
    writer.close()
    return cpu, hashlib.sha256(writer.mcap_path.read_bytes()).hexdigest()


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--robots", type=int, default=30, help="robots of the synthetic tick (default 30)")
    parser.add_argument("--ticks", type=int, default=200, help="ticks of the synthetic run (default 200)")
    parser.add_argument("--image-every", type=int, default=10, help="one image in K kept (default 10; 0: none)")
    parser.add_argument("--bag", type=Path, help="replay this recorded bag's messages instead")
    parser.add_argument("--wake", type=int, default=600, help="messages a wake with --bag (default 600)")
    parser.add_argument("--repeat", type=int, default=3, help="interleaved plain/batch pairs (default 3)")
    parser.add_argument("--compression", default="zstd", choices=("zstd", "none"))
    parser.add_argument(
        "--zstd-level", type=int, default=_zstd.WRITE_LEVEL, help=f"zstd level (default {_zstd.WRITE_LEVEL}: the bags')"
    )
    options = parser.parse_args()
    mcap.writer.zstandard.level = options.zstd_level
    if options.bag is not None:
        topics, wakes, ticks = from_bag(options.bag, options.wake)
        source = str(options.bag)
    else:
        topics, wakes = synthetic(options.robots, options.ticks, options.image_every)
        ticks, source = options.ticks, f"synthetic, {options.robots} robots"
    messages = sum(len(w) for w in wakes)
    tmp = Path(tempfile.mkdtemp(prefix="bench_recorder_"))
    cpu: dict[str, list[float]] = {"plain": [], "batch": []}
    digests: dict[str, set] = {"plain": set(), "batch": set()}
    try:
        for r in range(options.repeat):
            for how in ("plain", "batch"):
                seconds, digest = write(tmp / f"{how}{r}" / "bag", topics, wakes, how == "batch", options.compression)
                cpu[how].append(seconds)
                digests[how].add(digest)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    same = len(digests["plain"] | digests["batch"]) == 1
    best = {how: min(v) for how, v in cpu.items()}
    rate = messages / ticks
    level = f" level {options.zstd_level}" if options.compression == "zstd" else ""
    print(f"{source}: {len(topics)} topics, {ticks} ticks, {rate:.0f} messages a tick, {options.compression}{level}")
    print(f"{'path':>6}  {'ms per tick (min)':>17}  {'max':>6}  {'us per message':>14}")
    for how in ("plain", "batch"):
        print(
            f"{how:>6}  {1e3 * best[how] / ticks:17.2f}  {1e3 * max(cpu[how]) / ticks:6.2f}  "
            f"{1e6 * best[how] / messages:14.2f}"
        )
    print(f"the same bag bytes: {same}")
    out = {
        "source": source,
        "compression": options.compression,
        "zstd_level": options.zstd_level,
        "messages_per_tick": round(messages / ticks, 1),
        "plain_ms_per_tick": round(1e3 * best["plain"] / ticks, 3),
        "batch_ms_per_tick": round(1e3 * best["batch"] / ticks, 3),
        "plain_us_per_message": round(1e6 * best["plain"] / messages, 3),
        "batch_us_per_message": round(1e6 * best["batch"] / messages, 3),
        "same_bytes": same,
    }
    print(json.dumps(out))
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main())

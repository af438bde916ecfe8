"""swarm_record: record a run into a rosbag2-compatible MCAP bag (docs/architecture.md §5).

    swarm_record --output DIR [--robots N] [--topics T ...] [--exclude REGEX] [--images MODE]
                 [--ready-topic /recorder/ready] [--ros-args ...]

Subscriptions are raw (``raw=True``): the CDR bytes go to disk undecoded, through a queue to a
writer thread (the compression of a chunk never blocks the callbacks). All topics by default:
the docs/architecture.md §2 table for N robots, plus any other topic that appears later (the graph is polled
every ``--poll-period`` s). A topic is subscribed as soon as it has a publisher, with a QoS
compatible with what is offered (reliable when every publisher is reliable, transient local when
every one is) and a deep queue (``--queue-depth``), so that a lockstep run loses nothing.

Readiness: once every required topic of the table has a publisher and each of them is matched
by our subscription, the recorder waits ``--ready-delay`` s more, publishes one std_msgs/Empty on
``--ready-topic`` (reliable, transient local, depth 1) and prints ``recorder: ready``.

Log time (our choice; docs/algorithms.md is silent): the header stamp, read from the raw CDR, for
messages whose type starts with a std_msgs/Header, and the clock value for /clock; for a type
without a header (cmd_vel), the simulated time at which it was published: the /clock value
current at its DDS source timestamp (:class:`PublishTimeMap`; exact in lockstep, where the sim
time at receipt is not under load). When a header stamp is more than ``STAMP_TOLERANCE_NS``
ahead of the last /clock (a foreign wall-clock stamp), or no source timestamp is known, the
simulated time at receipt (the last /clock value received). The publish time of a stamped
message is the simulated time at receipt, of an unstamped one its log time; the MCAP sequence
is the per-topic count of messages received (thinned images leave gaps in it).

Images: ``--images all`` keeps every frame, ``none`` drops every sensor_msgs/Image topic,
``every:K`` (default ``every:10``) keeps one frame in K per image topic, the first included.
What was left out is written into the bag (metadata record ``swarm_tracking`` and metadata.yaml's
``custom_data``), with per-topic counts of received and written messages.

SIGINT / SIGTERM: drain (take messages until none came for ``--drain-quiet`` s, at most
``--drain-max`` s), stop subscribing, write what is queued, finalise (summary, metadata.yaml),
exit 0.
SIGKILL: every chunk closed before (at least one per ``--flush-period`` wall seconds) stays
readable; ``python -m swarm_tracking.bag.reader recover DIR`` finalises the file.
"""

from __future__ import annotations

import argparse
import bisect
import queue
import re
import signal
import sys
import threading
import time
from collections import Counter
from dataclasses import dataclass
from pathlib import Path

import rclpy
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from rclpy.utilities import remove_ros_args

from swarm_tracking.bag.topics import (
    IMAGE_TYPE,
    cdr_stamp_ns,
    expected_topics,
    message_class,
    normalise_topic,
    typestore,
)
from swarm_tracking.bag.writer import BagWriter, existing_bag_files, qos_dict

STAMP_TOLERANCE_NS = 1_000_000_000
DEFAULT_IMAGES = "every:10"


# ---------------------------------------------------------------------- pure parts
@dataclass(frozen=True)
class ImagePolicy:
    """Which frames of an image topic to keep: ``all``, ``none`` or ``every:K``."""

    every: int  # 1 = all, 0 = none, K = one in K

    @classmethod
    def parse(cls, text: str) -> ImagePolicy:
        text = text.strip().lower()
        if text == "all":
            return cls(1)
        if text == "none":
            return cls(0)
        match = re.fullmatch(r"every:(\d+)", text)
        if match and int(match.group(1)) >= 1:
            return cls(int(match.group(1)))
        raise ValueError(f"--images must be all, none or every:K with K >= 1, got {text!r}")

    def keep(self, index: int) -> bool:
        """Keep the ``index``-th (0-based) frame of a topic?"""
        return self.every == 1 or (self.every > 1 and index % self.every == 0)

    def __str__(self) -> str:
        return {1: "all", 0: "none"}.get(self.every, f"every:{self.every}")


class TopicSelection:
    """Which topics to record: an explicit list, or everything; minus ``exclude`` (a regex
    searched in the name), hidden topics (a path component starting with ``_``) and our own
    ready topic."""

    def __init__(self, topics: list[str] | None, exclude: str | None, own: tuple[str, ...] = ()):
        self.explicit = [normalise_topic(t) for t in topics] if topics else None
        self.exclude = re.compile(exclude) if exclude else None
        self.own = set(own)

    def __call__(self, topic: str) -> bool:
        if topic in self.own or any(part.startswith("_") for part in topic.split("/")):
            return False
        if self.exclude is not None and self.exclude.search(topic):
            return False
        return self.explicit is None or topic in self.explicit


def header_stamped(typename: str) -> bool:
    """The type's first field is a std_msgs/Header."""
    try:
        fields = typestore().fielddefs[typename][1]
    except KeyError:
        return False
    return bool(fields) and fields[0][1][1] == "std_msgs/msg/Header"


def log_time_ns(data: bytes, stamped: bool, clock_ns: int) -> int:
    """The log time of a message received at simulated time ``clock_ns`` (module docstring)."""
    if stamped:
        stamp = cdr_stamp_ns(data)
        if stamp is not None and stamp <= clock_ns + STAMP_TOLERANCE_NS:
            return stamp
    return clock_ns


class PublishTimeMap:
    """The simulated time at which an unstamped message (cmd_vel: geometry_msgs/Twist) was
    published, from its DDS source timestamp (the publisher's wall clock at write time).

    Our choice (docs/algorithms.md is silent): the /clock value current at that wall time, i.e. that
    of the last /clock whose own source timestamp is not later. In lockstep this is exact: tick
    k's cmd_vel is written after world_sim wrote /clock t_k (its inputs are tick k's sensors)
    and before /clock t_k+1 (which waits for the wheels/command that follows it), whatever order
    the recorder's executor takes the messages in. The sim time at receipt is not: under load the
    recorder may take /clock t_k+1 before tick k's cmd_vel. Assumes one host clock (publishers on
    other hosts: as good as their clock sync).

    A message published after the last /clock seen waits here (:attr:`pending`) until a /clock
    written after it arrives, or :meth:`release_all`."""

    MAX_PENDING = 100_000

    def __init__(self):
        self.walls: list[int] = []
        self.sims: list[int] = []
        self.pending: list[tuple[int, object]] = []

    def sim_at(self, wall_ns: int) -> int:
        i = bisect.bisect_right(self.walls, wall_ns) - 1
        return self.sims[i] if i >= 0 else 0

    def add_clock(self, wall_ns: int, sim_ns: int) -> list[tuple[object, int]]:
        """A /clock written at ``wall_ns``; returns the pending items it decides, with their time."""
        if self.walls and wall_ns <= self.walls[-1]:
            return []  # not after the last one: it decides nothing new
        self.walls.append(wall_ns)
        self.sims.append(sim_ns)
        done = [(item, self.sim_at(s)) for s, item in self.pending if s < wall_ns]
        if done:
            self.pending = [(s, item) for s, item in self.pending if s >= wall_ns]
        return done

    def lookup(self, wall_ns: int, item, fallback: int) -> int | None:
        """The sim time at ``wall_ns``, or None when it is not known yet (``item`` then waits).
        ``fallback`` before any /clock with a source timestamp was seen."""
        if not self.walls:
            return fallback
        if wall_ns < self.walls[-1]:
            return self.sim_at(wall_ns)
        if len(self.pending) >= self.MAX_PENDING:  # /clock stopped: do not hold messages forever
            return self.sims[-1]
        self.pending.append((wall_ns, item))
        return None

    def release_all(self) -> list[tuple[object, int]]:
        done = [(item, self.sim_at(s)) for s, item in self.pending]
        self.pending = []
        return done


# ---------------------------------------------------------------------- the writer thread
def _source_timestamp(info) -> int:
    """The DDS source timestamp (ns, the publisher's wall clock) of a received message; 0 if unknown."""
    try:
        return int(info["source_timestamp"]) if info is not None else 0
    except (KeyError, TypeError, ValueError):
        return 0


class BagSink(threading.Thread):
    """Writes queued messages into the bag, off the executor's thread."""

    STOP = object()

    def __init__(self, writer: BagWriter):
        super().__init__(name="bag-writer", daemon=True)
        self.writer = writer
        self.queue: queue.SimpleQueue = queue.SimpleQueue()
        self.error: BaseException | None = None

    def run(self) -> None:
        while True:
            item = self.queue.get()
            if item is self.STOP:
                return
            if self.error is not None:
                continue
            try:
                if callable(item):
                    item()
                else:
                    self.writer.write(*item)
            except BaseException as err:  # noqa: BLE001 - reported by the recorder, never a silent death
                self.error = err


# ---------------------------------------------------------------------- the node
class Recorder:
    def __init__(self, node, executor, options):
        self.node, self.executor = node, executor
        self.options = options
        self.images = ImagePolicy.parse(options.images)
        self.ready_topic = normalise_topic(options.ready_topic) if options.ready_topic else ""
        self.select = TopicSelection(
            options.topics, options.exclude, own=(self.ready_topic,) if self.ready_topic else ()
        )
        table = expected_topics(options.robots)
        if self.select.explicit is None:
            self.expected = {name: spec for name, spec in table.items() if self.select(name)}
            self.required = {name for name, spec in self.expected.items() if spec.required}
        else:
            self.expected = {name: table.get(name) for name in self.select.explicit if self.select(name)}
            self.required = set(self.expected)
        self.writer = BagWriter(options.output, flush_period=options.flush_period)
        self.sink = BagSink(self.writer)
        self.sink.start()
        self.subscriptions: dict[str, object] = {}
        self.types: dict[str, str] = {}
        self.received: Counter = Counter()
        self.written: Counter = Counter()
        self.unreadable_stamps: Counter = Counter()
        self.skipped_topics: dict[str, str] = {}
        self.clock_ns = 0
        self.publish_times = PublishTimeMap()
        self.clock_only = None
        self.ready = False
        self.ready_at: float | None = None
        self.start_wall = time.monotonic()
        self.cpu_start = time.process_time()
        self.cpu_ready = None
        self.clock_at_ready = None
        ready_qos = QoSProfile(
            depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
        )
        from std_msgs.msg import Empty

        self._empty = Empty
        self.ready_pub = node.create_publisher(Empty, self.ready_topic, ready_qos) if self.ready_topic else None

    # ------------------------------------------------------------ subscribing
    def poll_graph(self) -> None:
        for topic, types in self.node.get_topic_names_and_types():
            if topic == "/clock" and not self.select(topic) and self.clock_only is None:
                self._subscribe_clock_only()
            if topic in self.subscriptions or topic in self.skipped_topics or not self.select(topic):
                continue
            self.subscribe(topic, types)

    def _subscribe_clock_only(self) -> None:
        """/clock not recorded: still followed, for the log times."""
        from rosgraph_msgs.msg import Clock

        def on_clock(data: bytes, info) -> None:
            stamp = cdr_stamp_ns(data)
            if stamp is not None:
                self._on_clock_value(stamp, info)

        qos = QoSProfile(depth=self.options.queue_depth, reliability=ReliabilityPolicy.BEST_EFFORT)
        self.clock_only = self.node.create_subscription(Clock, "/clock", on_clock, qos, raw=True)

    def subscribe(self, topic: str, graph_types: list[str]) -> None:
        infos = self.node.get_publishers_info_by_topic(topic)
        if not infos:
            return  # only subscribers so far: wait for a publisher to learn the offered QoS
        spec = self.expected.get(topic)
        typename = graph_types[0] if graph_types else (spec.type if spec else "")
        if spec is not None and spec.type != typename:
            self.node.get_logger().warning(
                f"{topic}: the graph says {typename}, the topic table {spec.type}; recording {typename}"
            )
        try:
            cls = message_class(typename)
            channel = self.writer_add_topic(topic, typename, [qos_dict(i.qos_profile) for i in infos])
        except Exception as err:  # noqa: BLE001 - an unknown type is skipped, never a crash
            self.skipped_topics[topic] = f"{typename}: {err}"
            self.node.get_logger().warning(f"not recording {topic} ({typename}): {err}")
            return
        reliable = all(i.qos_profile.reliability == ReliabilityPolicy.RELIABLE for i in infos)
        transient = all(i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for i in infos)
        qos = QoSProfile(
            history=HistoryPolicy.KEEP_LAST,
            depth=self.options.queue_depth,
            reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
            durability=DurabilityPolicy.TRANSIENT_LOCAL if transient else DurabilityPolicy.VOLATILE,
        )
        callback = self._callback(topic, typename, channel)
        self.subscriptions[topic] = self.node.create_subscription(cls, topic, callback, qos, raw=True)
        self.types[topic] = typename

    def writer_add_topic(self, topic: str, typename: str, qos: list[dict]) -> int:
        # schemas and channels are registered from this thread before any message of theirs is
        # queued; the writer thread only writes messages, so the order in the file is right
        done = threading.Event()
        result = {}

        def add():
            try:
                result["id"] = self.writer.add_topic(topic, typename, qos)
            except BaseException as err:  # noqa: BLE001
                result["error"] = err
            finally:
                done.set()

        self.sink.queue.put(add)
        done.wait()
        if "error" in result:
            raise result["error"]
        return result["id"]

    def _on_clock_value(self, stamp: int, info) -> None:
        self.clock_ns = stamp
        wall = _source_timestamp(info)
        if wall:
            for (channel, data, index), sim in self.publish_times.add_clock(wall, stamp):
                self.sink.queue.put((channel, sim, data, sim, index))

    def _callback(self, topic: str, typename: str, channel: int):
        is_clock = topic == "/clock" and typename == "rosgraph_msgs/msg/Clock"
        stamped = header_stamped(typename)
        is_image = typename == IMAGE_TYPE
        put = self.sink.queue.put
        received, written = self.received, self.written
        policy = self.images

        times = self.publish_times

        def on_message(data: bytes, info) -> None:
            index = received[topic]
            received[topic] = index + 1
            if is_clock:
                stamp = cdr_stamp_ns(data)
                if stamp is None:
                    self.unreadable_stamps[topic] += 1
                else:
                    self._on_clock_value(stamp, info)
                put((channel, self.clock_ns, data, self.clock_ns, index))
                written[topic] += 1
                return
            if is_image and not policy.keep(index):
                return
            written[topic] += 1
            if stamped:
                if len(data) < 12:
                    self.unreadable_stamps[topic] += 1
                put((channel, log_time_ns(data, stamped, self.clock_ns), data, self.clock_ns, index))
                return
            wall = _source_timestamp(info)
            sim = times.lookup(wall, (channel, data, index), self.clock_ns) if wall else self.clock_ns
            if sim is not None:  # else it waits in `times` for the /clock that decides it
                put((channel, sim, data, sim, index))

        return on_message

    # ------------------------------------------------------------ readiness
    def missing(self) -> list[str]:
        out = []
        for topic in sorted(self.required):
            sub = self.subscriptions.get(topic)
            if sub is None or sub.get_publisher_count() < max(1, self.node.count_publishers(topic)):
                out.append(topic)
        return out

    def check_ready(self) -> None:
        if self.ready:
            return
        now = time.monotonic()
        if self.ready_at is None:
            if not self.missing():
                self.ready_at = now + self.options.ready_delay
            elif self.options.ready_timeout > 0 and now - self.start_wall > self.options.ready_timeout:
                missing = self.missing()
                self.node.get_logger().warning(
                    f"{len(missing)} expected topics still missing after {self.options.ready_timeout} s "
                    f"(e.g. {', '.join(missing[:5])}); saying ready anyway"
                )
                self.ready_at = now
        if self.ready_at is not None and now >= self.ready_at:
            self.ready = True
            self.cpu_ready = time.process_time()
            self.clock_at_ready = self.received.get("/clock", 0)
            if self.ready_pub is not None:
                self.ready_pub.publish(self._empty())
            print("recorder: ready", flush=True)

    # ------------------------------------------------------------ the loop
    def run(self, stop: threading.Event) -> None:
        next_poll = 0.0
        while not stop.is_set() and rclpy.ok(context=self.node.context):
            self.executor.spin_once(timeout_sec=0.05)
            now = time.monotonic()
            if now >= next_poll:
                self.poll_graph()
                next_poll = now + (self.options.poll_period if self.ready else min(0.2, self.options.poll_period))
            if not self.ready:
                self.check_ready()
            if self.sink.error is not None:
                raise RuntimeError(f"bag writer failed: {self.sink.error!r}")

    def drain(self) -> None:
        """After SIGINT: take what DDS has delivered or still delivers (the world's last tick
        may be in flight when the launcher stops us) until nothing arrived for ``--drain-quiet``
        s, at most ``--drain-max`` s. A loaded machine can hold a message in a queue for long
        after its publisher wrote it; stopping at once would lose the end of the run."""
        quiet, end = self.options.drain_quiet, time.monotonic() + self.options.drain_max
        seen, quiet_until = -1, 0.0
        while (now := time.monotonic()) < end and rclpy.ok(context=self.node.context):
            total = sum(self.received.values())
            if total != seen:
                seen, quiet_until = total, now + quiet
            elif now >= quiet_until:
                return
            self.executor.spin_once(timeout_sec=0.02)

    def finish(self) -> dict:
        for sub in self.subscriptions.values():
            self.node.destroy_subscription(sub)
        self.subscriptions.clear()
        for (channel, data, index), sim in self.publish_times.release_all():
            self.sink.queue.put((channel, sim, data, sim, index))
        self.sink.queue.put(BagSink.STOP)
        self.sink.join()
        cpu = time.process_time() - self.cpu_start
        ticks = self.received.get("/clock", 0)
        cpu_run = time.process_time() - self.cpu_ready if self.cpu_ready is not None else None
        ticks_run = ticks - (self.clock_at_ready or 0)
        left_out = {t: self.received[t] - self.written[t] for t in self.received if self.received[t] != self.written[t]}
        report = {
            "recorder": "swarm_record",
            "images": str(self.images),
            "image_topics": sorted(t for t, ty in self.types.items() if ty == IMAGE_TYPE),
            "left_out": left_out,
            "left_out_total": sum(left_out.values()),
            "received": dict(sorted(self.received.items())),
            "skipped_topics": self.skipped_topics,
            "unreadable_stamps": dict(self.unreadable_stamps),
            "log_time": "header stamp (or /clock value) when the type starts with std_msgs/Header, else the "
            "/clock value "
            "current at the message's DDS source timestamp",
            "cpu_seconds": round(cpu, 3),
            "cpu_per_tick_ms": round(1e3 * cpu_run / ticks_run, 4) if cpu_run is not None and ticks_run > 0 else None,
            "ticks": ticks,
            "wall_seconds": round(time.monotonic() - self.start_wall, 3),
        }
        self.writer.add_metadata("swarm_tracking", report)
        self.writer.set_custom_data("swarm_tracking", report)
        info = self.writer.close()
        if self.sink.error is not None:
            raise RuntimeError(f"bag writer failed: {self.sink.error!r}")
        report["messages"] = info["message_count"]
        report["bytes"] = self.writer.mcap_path.stat().st_size
        return report


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="swarm_record", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument(
        "--output", "-o", required=True, help="bag directory (created if missing; may hold other files, but no bag yet)"
    )
    parser.add_argument(
        "--robots", type=int, default=0, help="robots in the run: the expected topic table (default 0: world topics)"
    )
    parser.add_argument("--topics", nargs="+", metavar="T", help="record only these topics (default: all)")
    parser.add_argument("--exclude", metavar="REGEX", help="do not record topics whose name matches (re.search)")
    parser.add_argument("--images", default=DEFAULT_IMAGES, help=f"all | none | every:K (default {DEFAULT_IMAGES})")
    parser.add_argument(
        "--ready-topic", default="/recorder/ready", help="std_msgs/Empty published once ready ('' = none)"
    )
    parser.add_argument(
        "--ready-delay", type=float, default=0.5, help="s to wait after every expected topic is matched"
    )
    parser.add_argument(
        "--ready-timeout", type=float, default=60.0, help="say ready anyway after this many s (0 = never)"
    )
    parser.add_argument("--poll-period", type=float, default=1.0, help="s between graph polls for new topics")
    parser.add_argument("--queue-depth", type=int, default=1000, help="depth of each subscription's queue")
    parser.add_argument(
        "--drain-quiet",
        type=float,
        default=0.5,
        help="on SIGINT: keep taking messages until none arrived for this many s (default 0.5)",
    )
    parser.add_argument("--drain-max", type=float, default=5.0, help="on SIGINT: drain at most this many s (default 5)")
    parser.add_argument("--flush-period", type=float, default=1.0, help="close a chunk at least every this many wall s")
    return parser


def main(argv=None) -> int:
    argv = sys.argv if argv is None else argv
    options = build_parser().parse_args(remove_ros_args(argv)[1:])
    try:
        ImagePolicy.parse(options.images)
        if options.exclude:
            re.compile(options.exclude)
    except (ValueError, re.error) as err:
        print(f"swarm_record: {err}", file=sys.stderr)
        return 2
    output = Path(options.output)
    if output.exists() and (not output.is_dir() or existing_bag_files(output)):
        print(
            f"swarm_record: {output} is not a directory or already holds a bag "
            f"({', '.join(existing_bag_files(output))})",
            file=sys.stderr,
        )
        return 2
    stop = threading.Event()
    rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    from rclpy.node import Node

    from swarm_tracking.nodes import make_executor

    node = Node("swarm_record", parameter_overrides=[Parameter("use_sim_time", Parameter.Type.BOOL, True)])
    executor = make_executor()
    executor.add_node(node)
    recorder = None
    status = 0
    try:
        recorder = Recorder(node, executor, options)
        recorder.run(stop)
        recorder.drain()
    except Exception as err:  # noqa: BLE001 - finalise what we have, then report
        print(f"swarm_record: {err}", file=sys.stderr)
        status = 1
    finally:
        if recorder is not None:
            report = recorder.finish()
            print(
                f"swarm_record: {report['messages']} messages on {len(report['received'])} topics, "
                f"{report['bytes'] / 1e6:.2f} MB in {output}; images {report['images']}, "
                f"{report['left_out_total']} left out; cpu {report['cpu_seconds']} s"
                + (f" ({report['cpu_per_tick_ms']} ms per tick)" if report["cpu_per_tick_ms"] else ""),
                flush=True,
            )
        node.destroy_node()
        executor.shutdown()
        if rclpy.ok():
            rclpy.shutdown()
    return status


if __name__ == "__main__":
    sys.exit(main())

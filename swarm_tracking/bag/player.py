"""swarm_replay: publish a bag's messages back on their topics under its /clock (docs/architecture.md §5).

    swarm_replay DIR [--rate F] [--topics T ...] [--exclude REGEX] [--remap FROM:=TO ...]
                 [--lockstep NS] [--wait-subscribers] [--ros-args ...]

Messages go out as recorded: raw CDR bytes, never decoded, in log-time order (ties keep the
order the recorder received them in), on publishers with the QoS the bag says was offered.
Time: messages are grouped by log time; before a group at time t the player publishes a
rosgraph_msgs/Clock(t) on /clock (the bag's own /clock channel is not republished: the generated
one equals it for world_sim's runs and exists for bags without one). ``--rate F`` replays at F x
recorded speed; F = 0 as fast as possible.

Before the first message the player waits ``--delay`` s for discovery, and with
``--wait-subscribers`` first until every replayed topic (and /clock) has a subscriber.

``--lockstep /robot_k``: after each group that has a message in that namespace, wait (up to
``--lockstep-timeout`` s) for ``/robot_k/wheels/command`` stamped with the group's time before
going on — world_sim's lockstep barrier (docs/architecture.md §4), so that a fresh ``robot`` process gets
every tick exactly. Before the first message the player waits (``--start-timeout``) until that
robot's command publisher exists and every replayed topic in its namespace is matched.

Before it exits the player waits (``--ack-timeout``) until every reliable subscriber has
acknowledged what it published, so a subscriber slower than a fast replay loses nothing.

Prints a summary line and, as the last line, one JSON object (messages, ticks, late ticks, wall
time, replay rate). Exit status: 0 done; 2 bad arguments or no bag; 3 lockstep robot (or, with
--wait-subscribers, a subscriber) not there within --start-timeout; 4 lockstep ticks timed out
(the player went on after each, as world_sim does, and says how many on stderr).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import signal
import sys
import time
from collections import Counter
from itertools import groupby

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions

from swarm_tracking.bag.qos import replay_policy
from swarm_tracking.bag.reader import BagError, BagMessage, BagReader
from swarm_tracking.bag.topics import cdr_stamp_ns, message_class, normalise_topic
from swarm_tracking.ros.qos import RELIABLE
from swarm_tracking.ros.runtime import ProcessRuntime


def split_ros_args(argv: list[str]) -> tuple[list[str], list[str]]:
    """(our arguments, rclpy's arguments). Only ``--ros-args ... [--]`` blocks go to rclpy:
    ``rclpy.utilities.remove_ros_args`` would also take our ``--remap FROM:=TO`` values for
    legacy ROS remap rules, strip them and apply them to the player's own node."""
    ours, ros, inside = [], list(argv[:1]), False
    for arg in argv[1:]:
        if arg == "--ros-args":
            inside = True
            ros.append(arg)
        elif inside and arg == "--":
            inside = False
        elif inside:
            ros.append(arg)
        else:
            ours.append(arg)
    return ours, ros


def parse_remaps(items: list[str] | None) -> dict[str, str]:
    out = {}
    for item in items or []:
        if ":=" not in item:
            raise ValueError(f"--remap wants FROM:=TO, got {item!r}")
        src, dst = item.split(":=", 1)
        out[normalise_topic(src)] = normalise_topic(dst)
    return out


REPLAY_DEPTH = 1000


def qos_from_offered(offered) -> QoSProfile:
    """A QoS to publish with from a bag's ``offered_qos_profiles`` (v8 integers or v9 strings,
    a YAML string or a list): reliable if the recorded publishers were, transient local if they
    were, keep last with their deepest depth, but at least :data:`REPLAY_DEPTH` (depth is not
    matched between publisher and subscriber; a deep history keeps a fast replay from overwriting
    samples a reliable subscriber has not acknowledged yet). Reliable, volatile when the bag says
    nothing."""
    reliable, transient, depth = replay_policy(offered)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=max(depth, REPLAY_DEPTH),
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if transient else DurabilityPolicy.VOLATILE,
    )


def uninstalled_types(types: dict[str, str]) -> dict[str, str]:
    """topic -> type, for the topics whose message type cannot be imported here."""
    missing = {}
    for topic, typename in types.items():
        try:
            message_class(typename)
        except (ImportError, AttributeError, ValueError):
            missing[topic] = typename
    return missing


def missing_types_line(missing: dict[str, str]) -> str:
    """One line naming the types not installed, their topics and the packages to install."""
    distro = os.environ.get("ROS_DISTRO", "jazzy")
    types = sorted(set(missing.values()))
    packages = sorted({t.split("/")[0] for t in types if "/" in t})
    apt = " ".join(f"ros-{distro}-{p.replace('_', '-')}" for p in packages)
    return (
        f"{len(missing)} topic(s) of {len(types)} type(s) not installed: {', '.join(types)} "
        f"(topics {', '.join(sorted(missing))}); install the package(s) {', '.join(packages)} "
        f"(apt install {apt}) and source it"
    )


def select_messages(reader: BagReader, topics: list[str] | None, exclude: str | None) -> list[BagMessage]:
    """The bag's messages to replay, in log-time order (stable: ties keep file order)."""
    wanted = {normalise_topic(t) for t in topics} if topics else None
    pattern = re.compile(exclude) if exclude else None
    out = [
        m
        for m in reader.messages()
        if m.topic != "/clock" and (wanted is None or m.topic in wanted) and not (pattern and pattern.search(m.topic))
    ]
    out.sort(key=lambda m: m.log_time)
    return out


class Player:
    def __init__(self, node, executor, reader: BagReader, messages: list[BagMessage], options):
        self.node, self.executor, self.options = node, executor, options
        self.messages = messages
        self.remap = parse_remaps(options.remap)
        self.publishers = {}
        used = {m.topic for m in messages}
        for topic, info in reader.topics.items():
            if topic not in used:
                continue
            out_topic = self.remap.get(topic, topic)
            qos = qos_from_offered(info.offered_qos_profiles)
            self.publishers[topic] = node.create_publisher(message_class(info.type), out_topic, qos)
        from rosgraph_msgs.msg import Clock

        self.clock_cls = Clock
        self.clock_pub = node.create_publisher(Clock, "/clock", RELIABLE) if options.clock else None
        self.lockstep = normalise_topic(options.lockstep) if options.lockstep else None
        self.command_stamps: set[int] = set()
        self.late_ticks = 0
        self.published: Counter = Counter()
        if self.lockstep:
            from sensor_msgs.msg import JointState

            self.command_topic = f"{self.lockstep}/wheels/command"
            self.node.create_subscription(JointState, self.command_topic, self._on_command, RELIABLE, raw=True)

    def _on_command(self, data: bytes) -> None:
        stamp = cdr_stamp_ns(data)
        if stamp is not None:
            self.command_stamps.add(stamp)

    def spin_for(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while (remaining := end - time.monotonic()) > 0:
            self.executor.spin_once(timeout_sec=min(remaining, 0.05))

    def wait_for_peers(self, stop) -> bool:
        """Lockstep: the robot's command publisher exists and our publishers in its namespace
        are matched. Otherwise: a moment for discovery (``--delay``)."""
        if not self.lockstep:
            if self.options.wait_subscribers:
                pubs = list(self.publishers.values()) + ([self.clock_pub] if self.clock_pub is not None else [])
                deadline = time.monotonic() + self.options.start_timeout
                while not all(p.get_subscription_count() > 0 for p in pubs):
                    if time.monotonic() >= deadline or stop():
                        return False
                    self.executor.spin_once(timeout_sec=0.05)
            self.spin_for(self.options.delay)
            return True
        ours = [pub for topic, pub in self.publishers.items() if topic.startswith(self.lockstep + "/")]
        deadline = time.monotonic() + self.options.start_timeout
        while time.monotonic() < deadline and not stop():
            if self.node.count_publishers(self.command_topic) > 0 and all(p.get_subscription_count() > 0 for p in ours):
                self.spin_for(0.2)
                return True
            self.executor.spin_once(timeout_sec=0.05)
        return False

    def run(self, stop) -> dict:
        rate = self.options.rate
        t0 = self.messages[0].log_time if self.messages else 0
        wall0 = time.monotonic()
        ticks = 0
        last_clock = None
        for log_time, group in groupby(self.messages, key=lambda m: m.log_time):
            if stop():
                break
            group = list(group)
            if rate > 0:
                target = wall0 + (log_time - t0) * 1e-9 / rate
                while (remaining := target - time.monotonic()) > 0 and not stop():
                    self.executor.spin_once(timeout_sec=min(remaining, 0.05))
            if self.clock_pub is not None and log_time != last_clock:
                sec, nsec = divmod(log_time, 1_000_000_000)
                clock = self.clock_cls()
                clock.clock.sec, clock.clock.nanosec = int(sec), int(nsec)
                self.clock_pub.publish(clock)
                last_clock = log_time
            for msg in group:
                self.publishers[msg.topic].publish(msg.data)
                self.published[msg.topic] += 1
            ticks += 1
            if self.lockstep and any(m.topic.startswith(self.lockstep + "/") for m in group):
                self._await_command(log_time, stop)
            else:
                self.executor.spin_once(timeout_sec=0.0)
        wall = time.monotonic() - wall0
        sim = (self.messages[-1].log_time - t0) * 1e-9 if self.messages else 0.0
        return {
            "messages": sum(self.published.values()),
            "topics": len(self.published),
            "ticks": ticks,
            "late_ticks": self.late_ticks,
            "wall_time": round(wall, 3),
            "sim_time": round(sim, 3),
            "real_time_factor": round(sim / wall, 3) if wall > 0 else None,
            "messages_per_second": round(sum(self.published.values()) / wall, 1) if wall > 0 else None,
        }

    def wait_for_acks(self, timeout: float) -> bool:
        """Before the publishers go away: wait (at most ``timeout`` s in all) until every reliable
        subscriber acknowledged what was published. A subscriber slower than a fast replay
        (``--rate 0``) would otherwise lose the samples DDS still had to resend it."""
        from rclpy.duration import Duration

        deadline = time.monotonic() + timeout
        done = True
        for pub in [*self.publishers.values(), *([self.clock_pub] if self.clock_pub is not None else [])]:
            left = max(0.0, deadline - time.monotonic())
            done = pub.wait_for_all_acked(Duration(nanoseconds=int(left * 1e9))) and done
        return done

    def _await_command(self, stamp: int, stop) -> None:
        deadline = time.monotonic() + self.options.lockstep_timeout
        while stamp not in self.command_stamps:
            remaining = deadline - time.monotonic()
            if remaining <= 0 or stop():
                self.late_ticks += 1
                self.node.get_logger().warning(
                    f"no {self.command_topic} stamped {stamp * 1e-9:.3f} s within "
                    f"{self.options.lockstep_timeout} s; going on",
                    throttle_duration_sec=5.0,
                )
                return
            self.executor.spin_once(timeout_sec=min(remaining, 0.05))
        self.command_stamps = {s for s in self.command_stamps if s > stamp}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="swarm_replay", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("bag", help="bag directory (or .mcap file)")
    parser.add_argument("--rate", type=float, default=1.0, help="x recorded speed (0 = as fast as possible; default 1)")
    parser.add_argument("--topics", nargs="+", metavar="T", help="replay only these topics (default: all)")
    parser.add_argument("--exclude", metavar="REGEX", help="do not replay topics whose name matches (re.search)")
    parser.add_argument("--remap", nargs="+", metavar="FROM:=TO", help="publish topic FROM as TO")
    parser.add_argument("--lockstep", metavar="NS", help="wait for NS/wheels/command of each tick (a robot namespace)")
    parser.add_argument(
        "--lockstep-timeout", type=float, default=5.0, help="s to wait for a tick's command (default 5)"
    )
    parser.add_argument(
        "--start-timeout", type=float, default=60.0, help="lockstep: s to wait for the robot to connect"
    )
    parser.add_argument(
        "--delay", type=float, default=1.0, help="without lockstep: s for discovery before the first message"
    )
    parser.add_argument(
        "--wait-subscribers",
        action="store_true",
        help="without lockstep: before the first message wait (--start-timeout) until every replayed "
        "topic and /clock has a subscriber",
    )
    parser.add_argument("--no-clock", dest="clock", action="store_false", help="do not publish /clock")
    parser.add_argument(
        "--ack-timeout",
        type=float,
        default=10.0,
        help="at the end, wait at most this many s for reliable subscribers to acknowledge (default 10)",
    )
    parser.add_argument(
        "--strict", action="store_true", help="a topic whose message type is not installed is an error (exit 2)"
    )
    return parser


def main(argv=None) -> int:
    argv = sys.argv if argv is None else argv
    ours, ros_argv = split_ros_args(list(argv))
    options = build_parser().parse_args(ours)
    if options.rate < 0:
        print("swarm_replay: --rate must be >= 0", file=sys.stderr)
        return 2
    try:
        parse_remaps(options.remap)
        reader = BagReader(options.bag)
        messages = select_messages(reader, options.topics, options.exclude)
    except (ValueError, re.error, BagError) as err:
        print(f"swarm_replay: {err}", file=sys.stderr)
        return 2
    missing = uninstalled_types({m.topic: m.type for m in messages})
    if missing:
        if options.strict:
            print(f"swarm_replay: error: {missing_types_line(missing)}", file=sys.stderr)
            return 2
        print(f"swarm_replay: warning: skipping {missing_types_line(missing)}", file=sys.stderr)
        messages = [m for m in messages if m.topic not in missing]
    if reader.truncated:
        names = ", ".join(p.name for p in reader.truncated_files)
        print(
            f"swarm_replay: {names} not finalised (swarm_bag recover makes it whole); replaying the "
            f"{len(messages)} messages of its complete chunks",
            file=sys.stderr,
        )
    stopping = []
    # the DDS defaults (architecture.md §8), init, the executor and teardown
    runtime = ProcessRuntime(args=ros_argv, signal_handler_options=SignalHandlerOptions.NO)
    signal.signal(signal.SIGINT, lambda *_: stopping.append(True))
    signal.signal(signal.SIGTERM, lambda *_: stopping.append(True))
    from rclpy.node import Node

    node = runtime.add(Node("swarm_replay"))
    executor = runtime.executor
    status = 0
    try:
        player = Player(node, executor, reader, messages, options)
        if not player.wait_for_peers(lambda: bool(stopping)):
            who = options.lockstep or "the subscribers of the replayed topics"
            print(f"swarm_replay: {who} did not connect within {options.start_timeout} s", file=sys.stderr)
            status = 3
        else:
            result = player.run(lambda: bool(stopping))
            player.spin_for(0.2)  # let the last messages go out before the publishers go away
            if not player.wait_for_acks(options.ack_timeout):
                print(
                    f"swarm_replay: not every reliable subscriber acknowledged the replayed messages within "
                    f"{options.ack_timeout} s; the slowest may have missed the end",
                    file=sys.stderr,
                )
            print(
                f"swarm_replay: {result['messages']} messages on {result['topics']} topics, {result['ticks']} ticks "
                f"({result['sim_time']} s) in {result['wall_time']} s wall (x{result['real_time_factor']}), "
                f"{result['late_ticks']} late",
                flush=True,
            )
            print(json.dumps(result), flush=True)
            if result["late_ticks"]:
                print(
                    f"swarm_replay: {result['late_ticks']} of {result['ticks']} ticks timed out: no "
                    f"{player.command_topic} "
                    f"within {options.lockstep_timeout} s (the re-run is not a faithful replay)",
                    file=sys.stderr,
                )
                status = 4
    finally:
        runtime.close()
    return status


if __name__ == "__main__":
    sys.exit(main())

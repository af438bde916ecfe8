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
``--ready-topic`` (reliable, transient local, depth 1) and prints ``recorder: ready``. From then
until the first /clock it also sends its connection report on /diagnostics every 0.25 s (ros.links:
the topics it has subscribed), so that swarm_launch can wait until every writer has matched it too
(launcher.connection): a writer that has not writes its first messages past a ready recorder.

Log time (swarm_tracking/bag/log_time.py): the message's own stamp read from the raw CDR (its
header; /clock its value; MarkerArray and TFMessage their first element's header), else, or when
the stamp is more than 1 s ahead of the last /clock (a foreign wall-clock stamp), the simulated
time at receipt (the last /clock value received). The publish time is the simulated time at
receipt; the MCAP sequence is the per-topic count of messages received (thinned images leave
gaps in it).

Images: ``--images all`` keeps every frame, ``none`` drops every sensor_msgs/Image topic,
``every:K`` (default ``every:10``) keeps one frame in K per image topic, the first included.
What was left out is written into the bag (metadata record ``swarm_tracking`` and metadata.yaml's
``custom_data``), with per-topic counts of received and written messages.

SIGINT / SIGTERM: drain (take messages until none came for ``--drain-quiet`` s, at most
``--drain-max`` s), stop subscribing, write what is queued, finalise (summary, metadata.yaml),
exit 0.
SIGKILL: every chunk closed before (at least one per ``--flush-period`` wall seconds) stays
readable; ``swarm_bag recover DIR`` finalises the bag (swarm_launch does it at the end of a run).
"""

from __future__ import annotations

import argparse
import re
import signal
import sys
import threading
from pathlib import Path

from rclpy.parameter import Parameter
from rclpy.signals import SignalHandlerOptions
from rclpy.utilities import remove_ros_args

from swarm_tracking.bag.recorder import Recorder
from swarm_tracking.bag.selection import DEFAULT_IMAGES, ImagePolicy
from swarm_tracking.bag.writer import existing_bag_files
from swarm_tracking.interfaces import RECORDER_NODE
from swarm_tracking.ros.runtime import ProcessRuntime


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
    parser.add_argument(
        "--poll-period-max",
        type=float,
        default=1.0,
        help="once ready, each poll that finds nothing new doubles the period up to this many s; "
        "one that finds a topic resets it to --poll-period (default 1 = --poll-period: fixed; more "
        "saves CPU in a large graph, but a robot added mid-run is then recorded up to this late)",
    )
    parser.add_argument("--queue-depth", type=int, default=1000, help="depth of each subscription's queue")
    parser.add_argument(
        "--drain-quiet",
        type=float,
        default=0.5,
        help="on SIGINT: keep taking messages until none arrived for this many s (default 0.5)",
    )
    parser.add_argument("--drain-max", type=float, default=5.0, help="on SIGINT: drain at most this many s (default 5)")
    parser.add_argument("--flush-period", type=float, default=1.0, help="close a chunk at least every this many wall s")
    parser.add_argument(
        "--batch-period",
        type=float,
        default=0.2,
        help="when caught up, sleep this many s before the next wait, to take messages in batches "
        "(one wait costs a pass over every subscription, ~0.15-0.2 ms of CPU at 148 (7 robots), "
        "~1-2 ms at 750 (30 robots): at most 1/period waits a wall second; 0 = off; default 0.2, "
        "was 0.05: the queues are 1000 deep, a lockstep run does not wait for the recorder)",
    )
    parser.add_argument(
        "--batch-ticks",
        type=float,
        default=1.0,
        help="when caught up, sleep at least this many ticks of wall time (from the /clock rate, "
        "at most 1 s) before the next wait, so that the waits per tick do not grow with the wall "
        "time of a tick (default 1; 0 = --batch-period only)",
    )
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
    # the DDS defaults (architecture.md §8), init, the executor and teardown
    runtime = ProcessRuntime(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    from rclpy.node import Node

    node = runtime.add(
        Node(RECORDER_NODE.lstrip("/"), parameter_overrides=[Parameter("use_sim_time", Parameter.Type.BOOL, True)])
    )
    executor = runtime.executor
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
        runtime.close()
    return status


if __name__ == "__main__":
    sys.exit(main())

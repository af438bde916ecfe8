"""The swarm_record node (docs/architecture.md §5): subscribes to every selected topic raw (the
CDR bytes go to disk undecoded, through :class:`~swarm_tracking.bag.sink.BagSink`), says when it
is ready, drains on SIGINT and finalises the bag. The command line is
:mod:`swarm_tracking.bag.record_cli`; which topics and frames: :mod:`.selection`; the log time
of a message: :mod:`.log_time`.
"""

from __future__ import annotations

import threading
import time
from collections import Counter
from contextlib import ExitStack

import rclpy
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.exceptions import InvalidHandle
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from swarm_tracking.bag.log_time import log_time_ns, stamp_rule
from swarm_tracking.bag.qos import profile_dict
from swarm_tracking.bag.selection import ImagePolicy, TopicSelection
from swarm_tracking.bag.sink import BagSink
from swarm_tracking.bag.topics import IMAGE_TYPE, cdr_stamp_ns, expected_topics, message_class, normalise_topic
from swarm_tracking.bag.writer import BagWriter
from swarm_tracking.ros.links import CONNECTION_PERIOD, connection_status

#: No QoS event handlers on the recorder's subscriptions. rclpy's defaults (incompatible QoS,
#: incompatible type) add two waitables per subscription, which every executor wait walks in
#: Python: with 7 robots (127 topics) that was about a third of the recorder's CPU per tick
#: (py-spy). The recorder picks each subscription's QoS from what the publishers offer, so the
#: incompatible-QoS warning cannot fire for the publishers it saw.
NO_EVENTS = SubscriptionEventCallbacks(use_default_callbacks=False)

#: a spin that took longer than this waited for its message: the recorder is caught up
BLOCKED_S = 0.001

#: at most this many wall s of sleep between two waits (stop and drain stay responsive)
BATCH_MAX_S = 1.0

#: wall s between spins of the node's executor (its parameter and type-description services,
#: the time source's /clock): the recorded topics are taken by :class:`RawTaker`, not by it
SERVICE_PERIOD = 1.0


def next_poll_period(period: float, ready: bool, found: bool, base: float, cap: float) -> float:
    """The wall s to the next graph poll (:meth:`Recorder.run`): 0.2 s (at most ``base``) until
    ready; then ``base`` after a poll that found a new topic, else twice ``period``, at most
    ``cap`` (never below ``base``: ``cap`` <= ``base`` is the fixed period)."""
    if not ready:
        return min(0.2, base)
    if found:
        return base
    return min(max(2 * period, base), max(base, cap))


class RawTaker:
    """The recorder's own wait on its raw subscriptions (issue 9), instead of the executor's.

    An executor wake takes one message per ready subscription, and each wake costs a pass over
    every subscription (in Python and in rmw_wait; an empty one over 148 subscriptions, 7
    robots, costs 0.15-0.2 ms of CPU), for ~140 messages a tick. Taking them here cut the
    recorder from 41 to 29 ms of CPU per tick (bench_scale, 7 robots, seed 1, load 24). One
    wait is followed by taking *every* queued message of each ready subscription
    (``take_message`` until it has none), the /clock subscription first so that the sim time at
    receipt is that of the newest tick. The wait set
    and the entered handles are kept, rebuilt only when a subscription is added. Callbacks are
    called with the raw CDR bytes only.
    """

    def __init__(self, context):
        self.context = context
        self._stack: ExitStack | None = None
        self._wait_set = None
        self._entries: list = []
        self._by_pointer: dict = {}

    def set_subscriptions(self, subscriptions: list) -> None:
        """Wait on these (rclpy Subscriptions; the first is taken first on every wake)."""
        self.close()
        stack = ExitStack()
        stack.enter_context(self.context.handle)
        entries = []
        for sub in subscriptions:
            try:
                stack.enter_context(sub.handle)
            except InvalidHandle:
                continue
            entries.append((sub.handle, sub.handle.pointer, sub.msg_type, sub.callback))
        self._entries = entries
        self._by_pointer = {entry[1]: entry for entry in entries}
        self._wait_set = _rclpy.WaitSet(len(entries), 0, 0, 0, 0, 0, self.context.handle)
        self._stack = stack

    def close(self) -> None:
        stack, self._stack = self._stack, None
        self._wait_set, self._entries, self._by_pointer = None, [], {}
        if stack is not None:
            stack.close()

    def poll(self) -> int:
        """Take every message queued on every subscription, in order (the first, /clock, first),
        with no wait; returns how many were taken. After the recorder slept a tick nearly every
        subscription has a message, and a wait over all of them (~600 at 30 robots: rcl and
        rmw_wait attach and detach each one) only said so."""
        taken = 0
        for handle, _, msg_type, callback in self._entries:
            take = handle.take_message
            while (got := take(msg_type, True)) is not None:
                callback(got[0])
                taken += 1
        return taken

    def take(self, timeout_sec: float) -> int:
        """Wait up to ``timeout_sec`` for a message, then take every message queued on each
        ready subscription; returns how many were taken."""
        ws = self._wait_set
        if ws is None:
            time.sleep(timeout_sec)
            return 0
        ws.clear_entities()
        for handle, _, _, _ in self._entries:
            ws.add_subscription(handle)
        ws.wait(int(timeout_sec * 1e9))
        ready = ws.get_ready_entities("subscription")
        if not ready:
            return 0
        # only the ready ones are visited (a wake at 30 robots has ~750 entries and a few ready),
        # the first entry (/clock) first, the others in wait-set order as before
        entries = self._entries
        by_pointer = self._by_pointer
        first = entries[0][1]
        if first in ready:
            order = [first] + [p for p in ready if p != first]
        else:
            order = ready
        taken = 0
        for pointer in order:
            entry = by_pointer.get(pointer)
            if entry is None:
                continue
            handle, _, msg_type, callback = entry
            take = handle.take_message
            while (got := take(msg_type, True)) is not None:
                callback(got[0])
                taken += 1
        return taken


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
        self.taker = RawTaker(node.context)
        self._batch: list = []  # messages of the current wake: one queue item for the writer thread
        self._next_service = 0.0
        self.wakes = 0  # waits that took at least one recorded message
        self.polls = 0  # graph polls made
        self.poll_cpu = 0.0  # CPU s in graph polls (they run every --poll-period wall s)
        self.poll_graph_query_cpu = 0.0  # of which in get_topic_names_and_types
        self.unsubscribed_checks: Counter = Counter()  # topics polled that had no subscription yet
        self.subscriptions: dict[str, object] = {}
        self.types: dict[str, str] = {}
        self.received: Counter = Counter()
        self.written: Counter = Counter()
        self.unreadable_stamps: Counter = Counter()
        self.skipped_topics: dict[str, str] = {}
        self.clock_ns = 0
        self.clock_count = 0  # /clock messages taken (recorded or followed): the ticks
        self.clock_only = None
        self.ready = False
        self.ready_at: float | None = None
        self.start_wall = time.monotonic()
        self.cpu_start = time.process_time()
        self.cpu_ready = None
        self.clock_at_ready = None
        from diagnostic_msgs.msg import DiagnosticArray
        from std_msgs.msg import Empty

        from swarm_tracking.ros.qos import LATCHED, RELIABLE

        self._empty, self._diagnostic_array = Empty, DiagnosticArray
        self.ready_pub = node.create_publisher(Empty, self.ready_topic, LATCHED) if self.ready_topic else None
        # the connection report (report_connection) for swarm_launch
        self.diagnostics_pub = node.create_publisher(DiagnosticArray, "/diagnostics", RELIABLE)
        self._next_connection_report = 0.0

    # ------------------------------------------------------------ subscribing
    def poll_graph(self) -> None:
        cpu = time.process_time()
        graph = self.node.get_topic_names_and_types()
        self.poll_graph_query_cpu += time.process_time() - cpu
        for topic, types in graph:
            if topic in self.subscriptions or topic in self.skipped_topics:
                continue
            if topic == "/clock" and not self.select(topic) and self.clock_only is None:
                self._subscribe_clock_only()
            if not self.select(topic):
                continue
            self.unsubscribed_checks[topic] += 1
            self.subscribe(topic, types)

    def _subscribe_clock_only(self) -> None:
        """/clock not recorded: still followed, for the log times."""
        from rosgraph_msgs.msg import Clock

        def on_clock(data: bytes, info=None) -> None:  # RawTaker passes the message only
            stamp = cdr_stamp_ns(data)
            if stamp is not None:
                self._on_clock_value(stamp, info)

        qos = QoSProfile(depth=self.options.queue_depth, reliability=ReliabilityPolicy.BEST_EFFORT)
        self.clock_only = self.node.create_subscription(
            Clock, "/clock", on_clock, qos, raw=True, event_callbacks=NO_EVENTS
        )
        self.clock_only.taken_elsewhere = True  # RawTaker's, not the executor's
        self._update_taker()

    def subscribe(self, topic: str, graph_types: list[str]) -> None:
        # count first: get_publishers_info_by_topic builds Python objects per endpoint (~1.7 ms a
        # topic at 7 robots), and before the robots are up every poll meets topics that only
        # have subscribers (world_sim's wheels/command) or none yet
        if self.node.count_publishers(topic) == 0:
            return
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
            channel = self.writer_add_topic(topic, typename, [profile_dict(i.qos_profile) for i in infos])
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
        sub = self.node.create_subscription(cls, topic, callback, qos, raw=True, event_callbacks=NO_EVENTS)
        # taken by RawTaker only: the executor (spun once a SERVICE_PERIOD for the node's services)
        # waited on every one of them too, and took one message of each (~600 at 30 robots) through
        # its own, costlier path: 11.8 % of the recorder's CPU at 30 robots (py-spy)
        sub.taken_elsewhere = True
        self.subscriptions[topic] = sub
        self.types[topic] = typename
        self._update_taker()

    def _update_taker(self) -> None:
        clock = self.subscriptions.get("/clock", self.clock_only)
        subs = [clock] if clock is not None else []
        self.taker.set_subscriptions(subs + [s for t, s in self.subscriptions.items() if s is not clock])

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

        self.flush_batch()
        self.sink.queue.put(add)
        done.wait()
        if "error" in result:
            raise result["error"]
        return result["id"]

    def _on_clock_value(self, stamp: int, info=None) -> None:
        self.clock_ns = stamp
        self.clock_count += 1

    def _callback(self, topic: str, typename: str, channel: int):
        is_clock = topic == "/clock" and typename == "rosgraph_msgs/msg/Clock"
        rule = stamp_rule(typename)
        is_image = typename == IMAGE_TYPE
        put = self._batch.append
        received, written = self.received, self.written
        policy = self.images

        def on_message(data: bytes, info=None) -> None:  # info: unused (RawTaker passes none)
            index = received[topic]
            received[topic] = index + 1
            if is_clock:
                stamp = cdr_stamp_ns(data)
                if stamp is None:
                    self.unreadable_stamps[topic] += 1
                else:
                    self.clock_ns = stamp
                self.clock_count += 1
                put((channel, self.clock_ns, data, self.clock_ns, index))
                written[topic] += 1
                return
            if is_image and not policy.keep(index):
                return
            written[topic] += 1
            if rule != "none" and len(data) < 12:
                self.unreadable_stamps[topic] += 1
            # log time: the message's own stamp (log_time.py); publish time: the sim time at receipt
            put((channel, log_time_ns(data, rule, self.clock_ns), data, self.clock_ns, index))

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

    def report_connection(self) -> None:
        """From ready until the first tick: the recorder's connection report on /diagnostics
        (ros.links), its inputs the topics it has subscribed. Its own side is matched once ready
        (:meth:`missing`), but a writer may not have matched it yet and then writes its first
        messages past it; swarm_launch checks each writer's report for the recorder
        (launcher.connection) before it opens the world's start gate."""
        status = connection_status(self.node.get_fully_qualified_name(), "swarm_record", [], self.subscriptions, {})
        self.diagnostics_pub.publish(self._diagnostic_array(status=[status]))

    # ------------------------------------------------------------ the loop
    def flush_batch(self) -> None:
        """Hand the messages taken so far to the writer thread, as one queue item."""
        if self._batch:
            self.sink.queue.put(self._batch.copy())
            self._batch.clear()

    def spin_once(self, timeout_sec: float, poll: bool = False) -> int:
        """One wait on the recorded topics (:class:`RawTaker`; with ``poll``, a pass that takes
        from every one first, and the wait only if it found nothing), and, every
        ``SERVICE_PERIOD``, one non-blocking spin of the node's executor (services, the time
        source); returns how many recorded messages were taken."""
        now = time.monotonic()
        if now >= self._next_service:
            self._next_service = now + SERVICE_PERIOD
            self.executor.spin_once(timeout_sec=0.0)
        taken = self.taker.poll() if poll else 0
        if not taken:
            taken = self.taker.take(timeout_sec)
        self.wakes += taken > 0
        self.flush_batch()
        return taken

    def run(self, stop: threading.Event) -> None:
        """Spin until ``stop``. Batching (``--batch-period``): every wait costs a pass over all
        subscriptions (in Python and in rcl), and a recorder that is caught up would wait once
        per arriving message. So when a wait blocked (nothing was ready), the recorder sleeps
        ``batch_period`` before the next wait, which then takes what arrived meanwhile in one
        go. Log times are the messages' stamps, so a few ms of delay change none.

        Graph polls (issue 9): one costs a query of the whole graph (~800 topics at 30 robots,
        tens of ms of CPU under load) and they ran every ``--poll-period`` wall s, so their cost
        per tick grew with the graph times the wall time of a tick (N^2 in lockstep). Once
        ready, a poll that found nothing new doubles the period, up to ``--poll-period-max``;
        one that found a topic goes back to ``--poll-period`` (``--poll-period-max`` equal to
        ``--poll-period``: the fixed period of before).

        Waits paced by the tick (issue 9): with ``--batch-ticks`` K > 0 the sleep after a
        blocked wait is at least K ticks of wall time (measured from the /clock rate, at most
        ``BATCH_MAX_S``), so the waits per tick stay about 1/K as the swarm, and the wall time
        of a lockstep tick, grows: with a fixed sleep their number per tick grew with the wall
        time of a tick and the cost of each with the number of subscriptions (N^2)."""
        next_poll = 0.0
        period = self.options.poll_period
        batch = self.options.batch_period
        batch_ticks = self.options.batch_ticks
        mark_wall, mark_ticks, tick_wall = time.monotonic(), 0, 0.0
        poll = False  # after a batch sleep: take from every subscription without a wait first
        while not stop.is_set() and rclpy.ok(context=self.node.context):
            before = time.monotonic()
            taken = self.spin_once(0.05, poll=poll)
            now = time.monotonic()
            if now - mark_wall >= 1.0:
                ticks = self.clock_count - mark_ticks
                tick_wall = (now - mark_wall) / ticks if ticks > 0 else tick_wall
                mark_wall, mark_ticks = now, self.clock_count
            # sleep when the wait blocked (caught up) or a poll took the whole queue
            poll = batch > 0 and self.ready and (now - before > BLOCKED_S or (poll and taken > 0))
            if poll:
                time.sleep(min(BATCH_MAX_S, max(batch, batch_ticks * tick_wall)))
            if now >= next_poll:
                cpu = time.process_time()
                known = len(self.subscriptions) + len(self.skipped_topics)
                self.poll_graph()
                self.poll_cpu += time.process_time() - cpu
                self.polls += 1
                found = len(self.subscriptions) + len(self.skipped_topics) != known
                period = next_poll_period(
                    period, self.ready, found, self.options.poll_period, self.options.poll_period_max
                )
                next_poll = now + period
            if not self.ready:
                self.check_ready()
            elif self.clock_count == 0 and now >= self._next_connection_report:
                self._next_connection_report = now + CONNECTION_PERIOD
                self.report_connection()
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
            self.spin_once(0.02)

    def finish(self) -> dict:
        # the bag first, the subscriptions after: with a large swarm under load the teardown
        # is slow, and a recorder killed during it must leave a finalised bag
        self.flush_batch()
        self.taker.close()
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
            "log_time": "the message's own stamp (its header, its Time, its first element's header; "
            "swarm_tracking/bag/log_time.py), else the sim time at receipt",
            "cpu_seconds": round(cpu, 3),
            "cpu_per_tick_ms": round(1e3 * cpu_run / ticks_run, 4) if cpu_run is not None and ticks_run > 0 else None,
            "ticks": ticks,
            "wakes": self.wakes,
            "graph_polls": self.polls,
            "graph_poll_cpu_seconds": round(self.poll_cpu, 3),
            "graph_query_cpu_seconds": round(self.poll_graph_query_cpu, 3),
            "unsubscribed_checks": dict(self.unsubscribed_checks.most_common(10)),
            "wall_seconds": round(time.monotonic() - self.start_wall, 3),
        }
        self.writer.add_metadata("swarm_tracking", report)
        self.writer.set_custom_data("swarm_tracking", report)
        info = self.writer.close()
        for sub in self.subscriptions.values():
            self.node.destroy_subscription(sub)
        self.subscriptions.clear()
        if self.sink.error is not None:
            raise RuntimeError(f"bag writer failed: {self.sink.error!r}")
        report["messages"] = info["message_count"]
        report["bytes"] = self.writer.mcap_path.stat().st_size
        return report

"""The shell shared by a robot's eight nodes (docs/architecture.md §2, §4, §5).

- parameters declared from ``config/robot.yaml`` (its ``/**`` section and the node's own
  ``/**/<node>`` one), with descriptions and ranges from the file's comments; ``--params-file`` /
  ``-p`` override them; those a node builds something from once are read_only, the node's
  DYNAMIC_PARAMETERS take effect on the next tick through the set-parameters callback;
- simulated time (``use_sim_time`` true unless the command line says otherwise);
- input hygiene: a message with NaN, the wrong size, encoding or frame, or a stamp from the future is
  dropped, counted by kind, logged once per kind, and the node keeps going;
- joining several inputs: by exact stamp in lockstep (one output per tick once all inputs of
  that tick are in, older incomplete ticks discarded and counted), by latest value in realtime.
"""

from __future__ import annotations

from collections import Counter, OrderedDict
from collections.abc import Callable, Sequence
from types import SimpleNamespace
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.clock import Clock, ClockType, JumpThreshold
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.parameter import Parameter

from swarm_tracking.core.config_files import node_parameter_defaults
from swarm_tracking.ros import cdr, convert, intra
from swarm_tracking.ros.links import CONNECTION_PERIOD, MatchedReaders, connection_status
from swarm_tracking.ros.params import declare_all, watch_parameters
from swarm_tracking.ros.qos import RELIABLE, sensor_qos

#: The frame of each input topic's header.frame_id, after the robot prefix (``robot_3/base_link``):
#: a message in another frame (the wrong link, empty, garbage) is dropped, kind ``frame``. The
#: prefix is not checked, so a bag of one robot replayed into another's namespace still works.
#: Topics not listed (wheels/state: joint space) carry no frame.
INPUT_FRAMES = {
    "ir/sweep": "ir_link",
    "ir/scan": "ir_link",
    "camera/image_raw": "camera_optical_frame",
    "camera/camera_info": "camera_optical_frame",
    "camera/features": "camera_optical_frame",
    "observation/neighbors": "base_link",
    "observation/targets": "base_link",
    "tracking/neighbors": "base_link",
    "tracking/target": "base_link",
    "tracking/target_estimate": "base_link",
    "interaction/goal": "base_link",
    "odom": "odom",
    "cmd_vel": "base_link",
}


def check_frame(topic: str, frame_id: str) -> None:
    """Raise DropInput (kind ``frame``) when ``frame_id`` is not the frame of ``topic``."""
    link = INPUT_FRAMES.get(topic)
    if link is not None and frame_id.rsplit("/", 1)[-1] != link:
        raise DropInput("frame", f"frame {frame_id!r} is not the {link} frame")


class DropInput(Exception):
    """Raised by a message parser: the message is dropped and counted under ``kind``."""

    def __init__(self, kind: str, detail: str):
        super().__init__(detail)
        self.kind, self.detail = kind, detail


class StampJoin:
    """Joins named inputs of one tick.

    lockstep: ``callback(stamp_ns, values)`` once every key has a value with that exact stamp;
    pending older stamps are then discarded (and counted as incomplete ticks).
    realtime: ``callback`` on each arrival of the ``trigger`` key, with the latest value of every
    key (None for keys never received).
    """

    def __init__(
        self,
        keys: Sequence[str],
        callback: Callable[[int, dict], None],
        mode: str,
        trigger: str | None = None,
        max_pending: int = 64,
    ):
        self.keys = tuple(keys)
        self.callback, self.mode = callback, mode
        self.trigger = trigger or self.keys[0]
        self.max_pending = max_pending
        self.pending: OrderedDict[int, dict] = OrderedDict()
        self.latest: dict[str, Any] = {}
        self.incomplete_ticks = 0
        self.last_emitted = -1

    def add(self, key: str, stamp_ns: int, value: Any) -> None:
        if self.mode != "lockstep":
            self.latest[key] = value
            if key == self.trigger:
                self.callback(stamp_ns, {k: self.latest.get(k) for k in self.keys})
            return
        if stamp_ns <= self.last_emitted:
            self.incomplete_ticks += 1  # a straggler of a tick already answered or given up
            return
        slot = self.pending.setdefault(stamp_ns, {})
        slot[key] = value
        if len(slot) == len(self.keys):
            for old in [s for s in self.pending if s < stamp_ns]:
                del self.pending[old]
                self.incomplete_ticks += 1
            del self.pending[stamp_ns]
            self.last_emitted = stamp_ns
            self.callback(stamp_ns, slot)
        while len(self.pending) > self.max_pending:
            self.pending.popitem(last=False)
            self.incomplete_ticks += 1


class RobotNode(Node):
    """Base class of the per-robot nodes. Subclasses declare inputs with :meth:`subscribe_input`."""

    #: Publish the node's counters on ``/diagnostics`` every this many processed ticks.
    DIAGNOSTICS_EVERY = 20
    #: Parameters that may change at run time (read from self.params on every tick); all
    #: others are declared read_only. Subclasses add theirs.
    DYNAMIC_PARAMETERS: frozenset[str] = frozenset({"future_tolerance"})
    #: Allowed values of string parameters, checked on start-up and on every change.
    CHOICES: dict[str, tuple[str, ...]] = {"mode": ("lockstep", "realtime")}

    def __init__(self, name: str, **node_kwargs):
        super().__init__(name, **node_kwargs)
        if "use_sim_time" not in self._parameter_overrides:  # the command line may still choose wall time
            self.set_parameters([Parameter("use_sim_time", Parameter.Type.BOOL, True)])
        spec = node_parameter_defaults(name)
        values = declare_all(
            self,
            {k: v for k, (v, _, _) in spec.items()},
            {k: d for k, (_, d, _) in spec.items()},
            {k: r for k, (_, _, r) in spec.items() if r is not None},
            changeable=self.DYNAMIC_PARAMETERS,
        )
        for name, value in values.items():
            reason = self._check_parameter(name, value)
            if reason:
                raise ValueError(f"parameter {name}: {reason}")
        self.params = SimpleNamespace(**values)
        watch_parameters(self, self._apply_parameter, self._check_parameter)
        self.mode = self.params.mode
        self.sensor_qos = sensor_qos(self.mode)
        self.drops: Counter = Counter()
        # check_stamp_ns asks the clock only for a stamp ahead of the last time it read (~15 us a
        # read under load, every input message asked: 2 % of a robot's callbacks); a clock that
        # goes back (a restarted simulation) or changes source makes it forget that time
        self._clock_jumps = self.get_clock().create_jump_callback(
            JumpThreshold(min_forward=None, min_backward=Duration(nanoseconds=-1), on_clock_change=True),
            pre_callback=self._forget_now,
        )
        self._logged_kinds: set[str] = set()
        self.ticks = 0
        self._joins: list[StampJoin] = []
        # health on the standard, absolute /diagnostics (what diagnostic_aggregator reads), the
        # robot named by hardware_id; nobody inside a robot subscribes to it
        self.record_publishers: list = []  # read by the recorder and tools (create_record_output)
        self._matched_readers = MatchedReaders(self)
        self._diagnostics_pub = self.create_record_output(DiagnosticArray, "/diagnostics", RELIABLE)
        self.hardware_id = self.get_namespace().strip("/") or "robot"
        self.internal_publishers: list = []  # the robot's chain: the robot host waits until all are matched
        # Until its first tick, a node says on /diagnostics whether every input and chain
        # output is matched, so that a launcher can open the lockstep world only when nothing
        # of tick 0 can be lost, whatever the process layout. Wall-clock timer: there is no
        # /clock yet, and it is gone before the control chain runs.
        self._connection_timer = self.create_timer(
            CONNECTION_PERIOD, self._report_connection, clock=Clock(clock_type=ClockType.STEADY_TIME)
        )

    def _check_parameter(self, name: str, value) -> str | None:
        choices = self.CHOICES.get(name)
        if choices is not None and value not in choices:
            return f"must be one of {', '.join(choices)}, got {value!r}"
        return None

    def _apply_parameter(self, name: str, value) -> None:
        if name in self.DYNAMIC_PARAMETERS and hasattr(self, "params"):
            setattr(self.params, name, value)
            self.parameters_changed(name)

    def parameters_changed(self, name: str) -> None:
        """A dynamic parameter got a new value (self.params holds it): rebuild what depends on it."""

    def create_subscription(self, *args, **kwargs):
        """Also receives in-process from a chain output of the same process (ros.intra): the
        callback gets the publisher's message object and must not change it."""
        subscription = super().create_subscription(*args, **kwargs)
        self.__dict__.setdefault("input_subscriptions", []).append(
            subscription
        )  # also /clock, made inside Node.__init__
        intra.bus_of(self.context).add_subscription(self, subscription)
        return subscription

    def chain_outputs(self) -> list:
        """The publishers whose readers must all be matched before tick 0: the robot's chain."""
        return self.internal_publishers

    def unmatched_topics(self) -> list[str]:
        """Inputs without a matched publisher and chain outputs that have not matched every reader
        in the graph (ros.qos.reaches_every_reader: the reader's side alone would say connected)."""
        inputs = [s.topic_name for s in self.__dict__.get("input_subscriptions", []) if s.get_publisher_count() == 0]
        return inputs + [p.topic_name for p in self.chain_outputs() if self._matched_readers(p) is None]

    def connection_outputs(self) -> dict[str, list[str]]:
        """Per chain and record output, the reader nodes its writer has matched
        (ros.links.MatchedReaders): what a launcher checks the readers' reports against
        (launcher.connection), the recorder's among them."""
        return {p.topic_name: self._matched_readers(p) or [] for p in self.chain_outputs() + self.record_publishers}

    def _report_connection(self) -> None:
        if self.ticks > 0:
            self.destroy_timer(self._connection_timer)
            return
        inputs = [s.topic_name for s in self.__dict__.get("input_subscriptions", [])]
        status = connection_status(
            self.get_fully_qualified_name(),
            self.hardware_id,
            self.unmatched_topics(),
            inputs,
            self.connection_outputs(),
        )
        arr = DiagnosticArray(status=[status])
        arr.header.stamp = self.get_clock().now().to_msg()  # simulated time: 0 until the first /clock
        self._diagnostics_pub.publish(arr)

    def create_output(self, msg_type, topic: str):
        """A publisher of the robot's internal chain (sensor QoS of the mode), with in-process
        delivery to the nodes of the same process (ros.intra: the subscriber gets this message
        object; DDS only carries it when a subscriber outside the process is matched). A node
        builds a new message for every publish and never changes one it has published."""
        publisher = intra.create_publisher(self, msg_type, topic, self.sensor_qos)
        self.internal_publishers.append(publisher)
        return publisher

    def create_record_output(self, msg_type, topic: str, qos):
        """A publisher outside the robot's chain (diagnostics, status, tf, the shadow filter's
        estimates: read by the recorder and by tools, by no node of the robot). Through ros.intra
        all the same: its DDS write waits for the end of the executor's spin, where it goes out
        back to back with the chain's copies for the recorder (LeanExecutor.flush_publishes)."""
        publisher = intra.create_publisher(self, msg_type, topic, qos)
        self.record_publishers.append(publisher)
        return publisher

    def frame(self, name: str) -> str:
        """A frame of this robot: ``robot_3/base_link`` in namespace /robot_3 (REP-105 style prefix)."""
        frames = self.__dict__.setdefault("_frames", {})  # a node's namespace never changes: asked once a name
        frame = frames.get(name)
        if frame is None:
            prefix = self.get_namespace().strip("/")
            frame = frames[name] = f"{prefix}/{name}" if prefix else name
        return frame

    # ------------------------------------------------------------------ inputs
    def drop(self, kind: str, detail: str) -> None:
        self.drops[kind] += 1
        if kind not in self._logged_kinds:
            self._logged_kinds.add(kind)
            self.get_logger().warning(f"dropping input: {detail} (kind '{kind}'; counted, logged once per kind)")

    def check_stamp(self, stamp) -> int:
        """The stamp in ns; raises DropInput for a stamp from the future (beyond the tolerance)."""
        return self.check_stamp_ns(convert.ns_from_stamp(stamp))

    def check_stamp_ns(self, stamp_ns: int) -> int:
        """check_stamp of a stamp in ns."""
        # the clock's integer time, as Clock.now().nanoseconds without building an rclpy Time
        # (~3 % of a robot process's CPU: every input message asks); the node's clock and its
        # handle never change (the TimeSource sets the time on that handle)
        tolerance_ns = int(self.params.future_tolerance * 1e9)
        if stamp_ns <= self._known_now_ns + tolerance_ns:
            return stamp_ns  # not ahead of a time the clock has already reached (_forget_now)
        handle = self.__dict__.get("_clock_handle")
        if handle is None:
            handle = self._clock_handle = self.get_clock().handle
        now_ns = self._known_now_ns = handle.get_now().nanoseconds
        if stamp_ns > now_ns + tolerance_ns:
            if now_ns == 0 and self.get_clock().ros_time_is_active:
                # Simulated time that has not started: no /clock has reached this node, so nothing
                # can be judged ahead of it. rclpy's TimeSource reads /clock best effort, which the
                # world's wait for acknowledgements does not cover: a robot added mid-run (a lockstep
                # add fault) lost its first /clock under load, dropped that tick's sensors as
                # "future" and missed the tick (test_faults_launch, a clean-clone CI run of 2877e0b).
                # Logged once, as drop()'s kinds are. Not through a shared log-once helper: rclpy keys a
                # logger's state by call site, and one call site logging at two severities (this info,
                # drop()'s warning) raises "Logger severity cannot be changed between calls".
                if "before_clock" not in self._logged_kinds:
                    self._logged_kinds.add("before_clock")
                    self.get_logger().info(
                        f"input stamped {stamp_ns * 1e-9:.3f} s taken before any /clock reached this node "
                        "(simulated time not started; later inputs are checked against the clock)"
                    )
                return stamp_ns
            raise DropInput("future", f"stamp {stamp_ns * 1e-9:.3f} s is ahead of the clock ({now_ns * 1e-9:.3f} s)")
        return stamp_ns

    #: no time known yet: the first stamp asks the clock
    _NO_TIME = -(1 << 62)
    _known_now_ns = _NO_TIME

    def _forget_now(self) -> None:
        """The clock jumped back or changed source (its jump callback): ask it again."""
        self._known_now_ns = self._NO_TIME

    def make_join(
        self, keys: Sequence[str], callback: Callable[[int, dict], None], trigger: str | None = None
    ) -> StampJoin:
        join = StampJoin(keys, self._guarded(callback), self.mode, trigger)
        self._joins.append(join)
        return join

    def subscribe_input(
        self,
        msg_type,
        topic: str,
        parse: Callable[[Any], Any],
        join: StampJoin,
        key: str,
        qos=None,
        raw_parse: Callable[[bytes, memoryview, int], Any] | None = None,
    ) -> None:
        """Subscribe ``topic``; each message goes through ``parse`` (which may raise DropInput)
        into ``join`` under ``key``. A publisher of the same process delivers in-process
        (ros.intra): ``parse`` gets the publisher's own object and must not change it.

        ``raw_parse``: the subscription takes the serialised message (``raw``, no message object
        built; the graph sees the same subscription) and ``raw_parse(data, body, pos)`` reads what
        ``parse`` would return from the bytes (ros.parse's ``*_cdr``; ``body``: ros.cdr.body,
        ``pos``: after the header). For an input from world_sim, several nodes of the process
        taking one topic raw share one take (the executor's fan-out groups). For a chain output
        of the same process (published as ros.cdr bytes), ros.intra hands over those bytes as
        they are; one published as an object is serialised once for the raw receivers.

        A message dropped for its content (NaN, size, encoding) still ends its tick in lockstep:
        the join gets None for it, so the node answers that tick with "no data" instead of
        stalling its robot's whole chain. A message from the future has no trustworthy stamp
        and is simply dropped; so is, in realtime, one not newer than the last taken on its topic
        (in lockstep the join counts a stale stamp as an incomplete tick).
        """

        newest = [None]  # realtime: the newest stamp taken on this topic (lockstep: the join judges)

        def take(stamp_ns: int, frame_id: str, parse_body: Callable, *args) -> None:
            try:
                self.check_stamp_ns(stamp_ns)
                if self.mode != "lockstep" and newest[0] is not None and stamp_ns <= newest[0]:
                    raise DropInput("past", f"stamp {stamp_ns * 1e-9:.3f} s is not after the last one taken")
            except DropInput as drop:
                self.drop(drop.kind, f"{topic}: {drop.detail}")
                return
            try:
                check_frame(topic, frame_id)
                parsed = parse_body(*args)
            except DropInput as drop:
                self.drop(drop.kind, f"{topic}: {drop.detail}")
                if self.mode == "lockstep":
                    join.add(key, stamp_ns, None)
                return
            newest[0] = stamp_ns
            join.add(key, stamp_ns, parsed)

        if raw_parse is None:

            def on_message(msg) -> None:
                header = msg.header
                take(convert.ns_from_stamp(header.stamp), header.frame_id, parse, msg)

            self.create_subscription(msg_type, topic, on_message, qos if qos is not None else self.sensor_qos)
            return

        def on_serialised(data: bytes) -> None:
            try:
                body = cdr.body(data)
                stamp_ns, frame_id, pos = cdr.read_header(body)
            except ValueError as err:  # not a message at all: no stamp to end a tick with
                self.drop("malformed", f"{topic}: {err}")
                return
            take(stamp_ns, frame_id, raw_parse, data, body, pos)

        subscription = self.create_subscription(
            msg_type, topic, on_serialised, qos if qos is not None else self.sensor_qos, raw=True
        )
        subscription.shared_raw_take = True  # runtime.LeanExecutor._fanout_groups

    def _guarded(self, callback: Callable[[int, dict], None]) -> Callable[[int, dict], None]:
        def run(stamp_ns: int, values: dict) -> None:
            callback(stamp_ns, values)
            self.ticks += 1
            if self.ticks % self.DIAGNOSTICS_EVERY == 0:
                self.publish_diagnostics(stamp_ns)

        return run

    def publish_diagnostics(self, stamp_ns: int) -> None:
        """The node's counters on /diagnostics, serialised straight from them (ros.cdr; nobody in
        the robot subscribes): level WARN with "dropped inputs" or "incomplete ticks", else OK."""
        incomplete = sum(j.incomplete_ticks for j in self._joins)
        level = DiagnosticStatus.WARN if (self.drops or incomplete) else DiagnosticStatus.OK
        message = "dropped inputs" if self.drops else ("incomplete ticks" if incomplete else "ok")
        values = [("ticks", str(self.ticks)), ("incomplete_ticks", str(incomplete))]
        values += [(f"dropped.{k}", str(v)) for k, v in sorted(self.drops.items())]
        status = (level, self.get_fully_qualified_name(), message, self.hardware_id, values)
        self._diagnostics_pub.publish(cdr.diagnostic_array(stamp_ns, [status]))

"""The process runtime shared by every executable (docs/architecture.md §1, §8): the DDS
transport defaults, rclpy init, the executor, spinning until shutdown, and teardown.

A process that starts nodes does::

    with ProcessRuntime(args) as runtime:
        runtime.add(SomeNode())
        runtime.spin()

``run_node`` is that for a single-node executable. The launcher and the bag tools use
``make_executor`` and ``spin_until_shutdown`` for their own nodes.
"""

from __future__ import annotations

import inspect
import os
import threading
import time
from collections import deque
from contextlib import ExitStack

import rclpy
from rclpy.exceptions import InvalidHandle
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.qos import DurabilityPolicy
from rclpy.subscription import Subscription
from rclpy.time_source import TimeSource
from rclpy.utilities import timeout_sec_to_nsec
from rclpy.waitable import NumberOfEntities

from swarm_tracking.ros import intra
from swarm_tracking.ros.transport import apply_dds_defaults


def spin_until_shutdown(executor, context=None) -> None:
    """Spin by spin_once so that Ctrl-C and shutdown are noticed promptly (docs/dependency-costs.md: plain
    spin() of some executors ignores signals)."""
    try:
        while rclpy.ok(context=context):
            executor.spin_once(timeout_sec=0.1)
    except STOP_ERRORS as err:
        if not is_stop(err, context):
            raise


#: what a Ctrl-C or a shutdown raises out of a spin or a publish (sorted out by :func:`is_stop`)
STOP_ERRORS = (KeyboardInterrupt, ExternalShutdownException, RuntimeError)


def is_stop(err: BaseException, context=None) -> bool:
    """The error is a normal stop: Ctrl-C, an external shutdown, or an rcl error raised because
    the context was shut down under the call. rclpy's RCLError (a private module's) is a
    RuntimeError: SIGINT's handler may shut the context down between an ``ok()`` check and the
    wait set or a publish (seen in CI: "publisher's context is invalid"); any other RuntimeError,
    with the context still up, is a failure."""
    if isinstance(err, (KeyboardInterrupt, ExternalShutdownException)):
        return True
    return isinstance(err, RuntimeError) and not rclpy.ok(context=context)


def _is_in(entity, ready: set) -> bool:
    """The entity is among the ready ones of the last wait (False once a callback destroyed it)."""
    try:
        return entity.handle.pointer in ready
    except InvalidHandle:
        return False


def _is_time_source(sub) -> bool:
    """A node's own /clock subscription (rclpy's TimeSource, message-only, not raw)."""
    return isinstance(getattr(sub.callback, "__self__", None), TimeSource) and not sub.raw


def _timer_ready(timer) -> bool:
    try:
        return timer.handle.is_timer_ready()  # rcl may report a cancelled timer
    except InvalidHandle:
        return False


class LeanExecutor(SingleThreadedExecutor):
    """A single-threaded executor that keeps its wait set (docs/dependency-costs.md, issue 9).

    rclpy's SingleThreadedExecutor rebuilds its wait set on every wake-up (a Python pass over
    every subscription, service, timer and QoS event handler of every node, each entered
    through an ExitStack) and wraps each callback in a Task that triggers its guard condition,
    so each message costs about two full rebuilds. Here:

    - the entities are collected, and their handles entered (kept alive), once, and again only
      when a node adds or destroys one (``Node._wake_executor`` -> :meth:`wake`);
    - one wait runs every ready callback, in a fixed order (node by node as added: timers,
      subscriptions, guard conditions, clients, services);
    - a subscription's message is taken and its callback called directly (our callbacks are
      plain functions; a coroutine callback is run to its end as rclpy would);
    - timers, services, clients and guard conditions go through rclpy's own handlers;
    - QoS event handlers (incompatible QoS warnings, nothing our lockstep waits for) are in the
      wait set once every :attr:`EVENTS_PERIOD` wall seconds; their status stays set until taken.
      A robot process has 124 of them (two per publisher and subscription); each poll added them
      to the wait set and asked each whether it was ready, ~1 % of a robot's CPU at 0.5 s (issue
      9, cProfile of a 7-robot run): at 2 s a warning comes that much later;
    - services (every node's six parameter services and its type-description service: 56 in a
      robot process, against ~20 subscriptions) likewise once every :attr:`SERVICES_PERIOD`
      seconds: a request waits in its queue until then (a wait is cut short to that moment), so
      ``ros2 param`` answers within that period, and a lockstep wake-up no longer walks them all.
      Each poll costs ~0.1-0.2 ms in a robot process (56 handles added, attached to and detached
      from Fast DDS's wait set); at 0.05 s it was polled 1.3-1.4 times per lockstep tick of the
      7-robot swarm (issue 9, measured with thread_time around the executor's phases);
    - the in-process bus's refresh (every publisher's matched count, every in-process topic's
      publisher count: ~40 rmw graph queries in a robot process) once every
      :attr:`REFRESH_PERIOD` seconds, not on every service poll (ros.intra: a publisher that
      believes nobody outside listens asks again on each publish, so a new subscriber is served
      from its match on; one that left, or an outside publisher that appeared, is noticed within
      the period);
    - the handles of the timers, guard conditions, clients and services are looked up once per
      rebuild, not per wait (a Python property call each).

    - in-process delivery (ros.intra, on unless ``SWARM_INTRA_PROCESS=0`` or ``intra_process=False``):
      a message published in-process to a subscription of a node this executor spins is queued
      here and dispatched after the wait's callbacks, in publish order, up to
      :attr:`INTRA_BUDGET` of them per spin_once (a cycle of nodes cannot starve the wait set);
      while any are queued the wait does not block. The DDS readers of those subscriptions are
      kept out of the wait set while their topic is delivered in-process; the poll of the
      services re-checks each topic's publishers (an outside publisher turns DDS delivery back on).

    - /clock: every node's TimeSource subscribes it (8 in a robot process); one reader is taken
      and its message handed to every TimeSource, the others stay matched but out of the wait set
      (with in-process delivery on; 7 takes and wake-up entries fewer per tick and robot); so are
      the other topics of an outside publisher that several nodes subscribe (:meth:`_fanout_groups`).

    Lockstep results do not depend on the order callbacks run in: each node joins its inputs by
    stamp (ros.robot_node.StampJoin), and the ground-truth digest test guards that.
    """

    EVENTS_PERIOD = 2.0
    SERVICES_PERIOD = 0.2
    REFRESH_PERIOD = 0.5
    INTRA_BUDGET = 1000

    def __init__(self, *, context=None, intra_process: bool | None = None):
        super().__init__(context=context)
        self.intra_process = intra.enabled() if intra_process is None else intra_process
        self._intra_queue: deque = deque()  # (IntraSubscription, message), filled by IntraPublisher.publish
        self._muted: set[int] = set()
        self._fanout: dict[int, list] = {}  # id(a group's leader subscription) -> the group's others
        self._fanout_muted: set[int] = set()
        self._fanout_key: dict[int, tuple] = {}  # id(leader) -> its group's (topic, type)
        self._fanout_leader: dict[tuple, int] = {}  # (topic, type) -> id(its leader), kept across rebuilds
        self._fanout_last: dict[tuple, int] = {}  # (topic, type) -> source timestamp of the last take
        self._fanout_floor: dict[int, int] = {}  # id(new leader) -> skip its messages up to this source timestamp
        self._muted_version = -1
        self._waited_muted = None  # the muted set _wait_handles was computed for
        self._wait_handles: list = []
        self._sub_position: dict[int, int] = {}  # subscription handle pointer -> index in _subs
        self.intra_dispatched = 0
        self._order: list = []  # nodes in the order added
        self._held: ExitStack | None = None
        self._dirty = True
        self._thread = None
        self._next_events = 0.0
        self._next_services = 0.0
        self._next_refresh = 0.0
        #: True while spin_once runs callbacks: an IntraPublisher then queues its DDS write in
        #: _dds_queue (publisher, message, intra_copy), written back to back at the end of the spin
        self.deferring = False
        self._dds_queue: list = []
        #: the deferred writes of publishers with ``flush_first`` (base_driver's wheel command): ahead of the rest
        self._dds_first: list = []

    # ------------------------------------------------------------------ entities
    def add_node(self, node) -> bool:
        added = super().add_node(node)
        if added:
            self._order.append(node)
            if self.intra_process:
                intra.bus_of(node.context).attach(node, self)
            self.wake()
        return added

    def remove_node(self, node) -> None:
        if self._dds_queue or self._dds_first:
            self.flush_publishes()
        super().remove_node(node)
        if self.intra_process:
            intra.bus_of(node.context).detach(node)
        if node in self._order:
            self._order.remove(node)
        self.wake()

    def wake(self) -> None:
        """An entity was created or destroyed: release the handles (from the spinning thread; from
        another one the release waits for the next spin_once) and rebuild before the next wait."""
        self._dirty = True
        if self.intra_process:  # the bus recomputes its live publishers and subscriptions
            intra.bus_of(self._context).mark_stale()
        if self._held is not None and (self._thread is None or self._thread == threading.get_ident()):
            self._release()
        super().wake()

    def _release(self) -> None:
        held, self._held = self._held, None
        if held is not None:
            held.close()

    def shutdown(self, timeout_sec=None) -> bool:
        if self._dds_queue or self._dds_first:
            self.flush_publishes()
        self._release()
        return super().shutdown(timeout_sec)

    def _rebuild(self) -> None:
        self._release()
        stack = ExitStack()
        nodes = [n for n in self._order if n in self.get_nodes()]

        def entered(entities, handle=lambda e: e.handle):
            kept = []
            for entity in entities:
                try:
                    stack.enter_context(handle(entity))
                except InvalidHandle:
                    continue
                kept.append(entity)
            return kept

        self._timers = entered([t for n in nodes for t in n.timers])
        # a subscription marked taken_elsewhere (the recorder's raw ones: bag.recorder.RawTaker
        # takes them) is not this executor's to wait on
        self._subs = entered([s for n in nodes for s in n.subscriptions if not getattr(s, "taken_elsewhere", False)])
        self._guards = entered([g for n in nodes for g in n.guards])
        self._clients = entered([c for n in nodes for c in n.clients])
        self._services = entered([v for n in nodes for v in n.services])
        self._own_guards = entered([g for g in (self._guard, self._sigint_gc) if g is not None])
        self._timer_handles = [t.handle for t in self._timers]
        self._guard_handles = [g.handle for g in (*self._guards, *self._own_guards)]
        self._client_handles = [c.handle for c in self._clients]
        self._service_handles = [v.handle for v in self._services]
        self._waitables = entered([w for n in nodes for w in n.waitables], handle=lambda w: w)
        # one reader per topic subscribed several times (/clock, world_sim's camera_info and
        # wheels/state: _fanout_groups); the others' callbacks get the leader's message
        self._fanout: dict[int, list] = {}
        self._fanout_muted: set[int] = set()
        self._fanout_key: dict[int, tuple] = {}
        for key, group in self._fanout_groups().items():
            leader = group[0]
            if len(group) > 1:
                self._fanout[id(leader)] = group[1:]
                self._fanout_muted.update(id(s) for s in group[1:])
                self._fanout_key[id(leader)] = key
            if self._fanout_leader.get(key, id(leader)) != id(leader) and key in self._fanout_last:
                # a new leader (the old one destroyed): its reader still holds what the old one
                # delivered to the group; those are skipped by their source timestamp
                self._fanout_floor[id(leader)] = self._fanout_last[key]
            self._fanout_leader[key] = id(leader)
        self._muted_version = -1  # recompute the skipped subscriptions
        self._waited_muted = None
        self._sub_position = {sub.handle.pointer: i for i, sub in enumerate(self._subs)}
        self._node_of = {
            id(e): n
            for n in nodes
            for e in (*n.timers, *n.subscriptions, *n.guards, *n.clients, *n.services, *n.waitables)
        }
        stack.enter_context(self._context.handle)
        events = NumberOfEntities()
        for waitable in self._waitables:
            events += waitable.get_num_entities()
        self._wait_set = _rclpy.WaitSet(
            len(self._subs) + events.num_subscriptions,
            len(self._guards) + len(self._own_guards) + events.num_guard_conditions,
            len(self._timers) + events.num_timers,
            len(self._clients) + events.num_clients,
            len(self._services) + events.num_services,
            events.num_events,
            self._context.handle,
        )
        self._held, self._dirty = stack, False

    def _fanout_groups(self) -> dict[tuple, list]:
        """Subscriptions of one topic read by one reader, the others muted (with in-process delivery on).

        - /clock: every node's TimeSource subscribes it (8 in a robot process);
        - a topic of an outside publisher subscribed by several nodes of this process with the
          same type and QoS, message-only, volatile and not raw: world_sim's ``camera/camera_info``
          (camera, hybrid_servo) and ``wheels/state`` (base_driver, nekf_estimator). A take costs
          ~90 us of a robot process's CPU under the 7-robot lockstep load (the copy out of
          shared memory, deserialisation, the message object), two of its seven takes a tick.
          A raw subscription joins a group only when its node asked for it
          (RobotNode.subscribe_input's ``raw_parse``: ``shared_raw_take``), with raw ones only;
          the recorder's raw readers stay their own.
          Topics with a publisher in this process are left to ros.intra (its mode switches drain
          every reader).

        The first subscription (creation order) is the leader: its reader is taken and each message
        handed to every callback of the group in that order; the others stay matched (the graph is
        unchanged) but out of the wait set. Their readers keep the last ``depth`` messages, unread.
        """
        if not self.intra_process:
            return {}
        bus = intra.bus_of(self._context)
        groups: dict[tuple, list] = {}
        for sub in self._subs:
            if _is_time_source(sub):
                groups.setdefault(("/clock", "time_source"), []).append(sub)
                continue
            if (
                (sub.raw and not getattr(sub, "shared_raw_take", False))
                or sub._callback_type is not Subscription.CallbackType.MessageOnly
                or sub.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL
                or bus.has_publishers(sub.topic_name, sub.msg_type)
            ):
                continue
            group = groups.setdefault((sub.topic_name, sub.msg_type), [])
            if not group or (group[0].qos_profile == sub.qos_profile and group[0].raw == sub.raw):
                group.append(sub)
        return groups  # a group of one: its reader may have been a muted one (a new leader)

    # ------------------------------------------------------------------ spinning
    def spin_once(self, timeout_sec: float | None = None) -> None:
        self._thread = threading.get_ident()
        self.deferring = True
        try:
            self._spin_once(timeout_sec)
        finally:
            self.deferring = False
            if self._dds_queue or self._dds_first:
                self.flush_publishes()

    def defer_publish(self, publisher, msg, intra_copy: bool) -> None:
        queue = self._dds_first if getattr(publisher, "flush_first", False) else self._dds_queue
        queue.append((publisher, msg, intra_copy))

    def flush_publishes(self) -> None:
        """Write the DDS publishes deferred during this spin, in publish order and back to back.

        A robot's ~15 messages a tick that only the recorder reads cost 60-200 us each when
        written one by one between the nodes' callbacks (cold caches in rclpy and Fast DDS), and
        ~15-20 us each in a burst (issue 9; /tmp micro-benchmark in the commit message). The lockstep
        chain does not wait for them; an in-process receiver got its object before this.

        base_driver's wheel command, which world_sim's lockstep barrier waits for, is deferred too
        (its publisher's ``flush_first``) and written first, ahead of the recorder's copies. The
        chain's last callback publishes it, so it goes out when the spin ends, within microseconds
        of where it went out before. Measured (thread_time around Publisher.publish, 7-robot lockstep
        run, load 17-21, one run each): the command alone 115-123 us, first in the burst ~100 us
        (waking world_sim's reader is most of it), all of a tick's writes 0.52 -> 0.46 ms."""
        queue = self._dds_first + self._dds_queue if self._dds_first else self._dds_queue
        self._dds_first, self._dds_queue = [], []
        for publisher, msg, intra_copy in queue:
            try:
                publisher.send_now(msg, intra_copy, encoded=True)
            except InvalidHandle:  # its node was destroyed by a callback of this spin
                continue

    def _spin_once(self, timeout_sec: float | None) -> None:
        self._run_pending_tasks()
        if self._dirty or self._held is None:
            self._rebuild()
        now = time.monotonic()
        with_services = now >= self._next_services
        bus = intra.bus_of(self._context) if self.intra_process else None
        if bus is not None:
            if now >= self._next_refresh or bus.stale:  # stale: an entity came or went, recompute at once
                self._next_refresh = now + self.REFRESH_PERIOD
                bus.refresh()  # an outside publisher may have appeared on a topic delivered here
            if bus.version != self._muted_version:
                self._muted, self._muted_version = bus.muted() | self._fanout_muted, bus.version
            if self._intra_queue:
                timeout_sec = 0.0
        if self._waited_muted is not self._muted:  # the handles of the subscriptions to wait on
            self._waited_muted = self._muted
            self._wait_handles = [sub.handle for sub in self._subs if id(sub) not in self._muted]
        ws = self._wait_set
        ws.clear_entities()
        for handle in self._wait_handles:
            ws.add_subscription(handle)
        for handle in self._timer_handles:
            ws.add_timer(handle)
        for handle in self._guard_handles:
            ws.add_guard_condition(handle)
        for handle in self._client_handles:
            ws.add_client(handle)
        if with_services:
            self._next_services = now + self.SERVICES_PERIOD
            for handle in self._service_handles:
                ws.add_service(handle)
        elif self._services and (timeout_sec is None or timeout_sec < 0 or now + timeout_sec > self._next_services):
            timeout_sec = max(self._next_services - now, 0.0)  # wake up for the next service check
        with_events = now >= self._next_events
        if with_events:
            self._next_events = now + self.EVENTS_PERIOD
            for waitable in self._waitables:
                waitable.add_to_wait_set(ws)
        ws.wait(timeout_sec_to_nsec(timeout_sec))
        if self._is_shutdown:
            return
        if not self._context.ok():
            raise ExternalShutdownException()
        if with_events:
            for waitable in [w for w in self._waitables if w.is_ready(ws)]:
                self._run_handler(waitable, self._take_waitable)
        ready_timers = set(ws.get_ready_entities("timer")) if self._timers else ()
        ready_subs = ws.get_ready_entities("subscription")
        ready_guards = set(ws.get_ready_entities("guard_condition"))
        ready_clients = set(ws.get_ready_entities("client")) if self._clients else ()
        ready_services = set(ws.get_ready_entities("service")) if with_services else set()
        for gc in self._guards:
            if _is_in(gc, ready_guards):
                gc._executor_triggered = True
        if ready_timers:
            for tmr in self._timers:
                if _is_in(tmr, ready_timers) and _timer_ready(tmr):
                    self._run_handler(tmr, self._take_timer)
        if ready_subs:  # in the fixed order, looked up by handle (a pass over every subscription cost more)
            position = self._sub_position
            for index in sorted(position[p] for p in ready_subs if p in position):
                self._take_and_call(self._subs[index])
        if self._intra_queue:
            self._dispatch_intra()
        for gc in self._guards:
            if gc._executor_triggered:
                self._run_handler(gc, self._take_guard_condition)
        if ready_clients:
            for cli in self._clients:
                if _is_in(cli, ready_clients):
                    self._run_handler(cli, self._take_client)
        if ready_services:
            for srv in self._services:
                if _is_in(srv, ready_services):
                    self._run_handler(srv, self._take_service)

    def _dispatch_intra(self) -> None:
        """Call the in-process subscriptions' callbacks with their queued messages, oldest first
        (also those queued by these callbacks, up to INTRA_BUDGET)."""
        queue = self._intra_queue
        for _ in range(self.INTRA_BUDGET):
            if not queue:
                break
            sub, msg = queue.popleft()
            if sub.executor is not self:  # its node was removed since
                continue
            sub.delivered += 1
            self.intra_dispatched += 1
            sub.callback(msg)

    def _take_and_call(self, sub) -> None:
        try:
            with sub.handle:
                msg_info = sub.handle.take_message(sub.msg_type, sub.raw)
        except InvalidHandle:  # destroyed by a callback of this same wake-up
            return
        if msg_info is None:
            return
        if self._fanout_floor:
            floor = self._fanout_floor.get(id(sub))
            if floor is not None:
                if msg_info[1]["source_timestamp"] <= floor:  # the group got it from the old leader
                    return
                del self._fanout_floor[id(sub)]
        fanout = self._fanout.get(id(sub))
        if fanout:
            self._fanout_last[self._fanout_key[id(sub)]] = msg_info[1]["source_timestamp"]
        args = (msg_info[0],) if sub._callback_type is Subscription.CallbackType.MessageOnly else msg_info
        result = sub.callback(*args)
        if fanout:
            for other in fanout:
                other.callback(msg_info[0])
        if inspect.iscoroutine(result):
            self._run_handler(sub, lambda _sub: lambda: result)

    def _run_handler(self, entity, take) -> None:
        handler = self._make_handler(entity, self._node_of.get(id(entity)), take)
        handler()
        if handler.exception() is not None:
            raise handler.exception()
        self._forget_done_tasks()

    def _run_pending_tasks(self) -> None:
        with self._tasks_lock:
            pending = [t for t, _, _ in self._tasks if not t.executing() and not t.done()]
        for task in pending:
            task()
        if pending:
            self._forget_done_tasks()

    def _forget_done_tasks(self) -> None:
        with self._tasks_lock:
            self._tasks = [t for t in self._tasks if not t[0].done()]


def make_executor(context=None):
    """The executor of our processes: :class:`LeanExecutor` by default; rclpy's
    SingleThreadedExecutor with SWARM_EXECUTOR=single, its EventsExecutor with SWARM_EXECUTOR=events.

    The EventsExecutor is ~4x cheaper per message (docs/dependency-costs.md; world_sim + 3 robots, 600 lockstep
    ticks: 15.3 s wall against 24.4 s) but in this rclpy it now and then sits on a received
    message until the next one arrives on the same subscription (seen as a robot missing the
    lockstep barrier for the whole lockstep_timeout: 1 run in 4 of 2 robots x 80 ticks in one
    process; never in 4 runs single-threaded). A late tick breaks lockstep determinism, so it
    stays an opt-in for large realtime runs."""
    kind = os.environ.get("SWARM_EXECUTOR", "lean")
    if kind == "events":
        from rclpy.experimental import EventsExecutor

        return EventsExecutor(context=context)
    if kind == "single":
        return SingleThreadedExecutor(context=context)
    return LeanExecutor(context=context)


class ProcessRuntime:
    """rclpy init, one executor for every node of the process, and teardown on exit (nodes
    destroyed, context shut down). Ctrl-C and an external shutdown end ``spin`` quietly."""

    def __init__(self, args=None, **init_kwargs):
        apply_dds_defaults(os.environ)
        rclpy.init(args=args, **init_kwargs)
        self.nodes: list = []
        self.executor = make_executor()

    def add(self, node):
        self.nodes.append(node)
        self.executor.add_node(node)
        return node

    def spin(self) -> None:
        spin_until_shutdown(self.executor)

    def close(self) -> None:
        for node in reversed(self.nodes):
            node.destroy_node()
        self.nodes.clear()
        self.executor.shutdown()
        if rclpy.ok():
            rclpy.shutdown()

    def __enter__(self) -> ProcessRuntime:
        return self

    def __exit__(self, exc_type, exc, tb) -> bool:
        self.close()
        return exc_type is not None and issubclass(exc_type, (KeyboardInterrupt, ExternalShutdownException))


def run_node(node_class, args=None) -> int:
    """main() of a single-node executable (what `ros2 run swarm_tracking <node>` starts);
    ``--help`` / ``-h`` print its usage and parameters without starting rclpy."""
    import sys

    from swarm_tracking.ros.usage import help_requested, node_usage

    if help_requested(sys.argv if args is None else args):
        print(node_usage(node_class))
        return 0
    with ProcessRuntime(args) as runtime:
        runtime.add(node_class())
        runtime.spin()
    return 0

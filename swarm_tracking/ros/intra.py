"""In-process delivery between the nodes of one process (docs/architecture.md §5, issue 9 §3), as rclcpp's
intra-process communication does.

rclpy has no intra-process path: every message between two nodes of one robot process is
serialised, handed to Fast DDS, woken up in the wait set, taken and deserialised again. rclpy
7.1 (Jazzy) does not reach what the middleware offers either: ``Node.create_subscription``
builds ``_rclpy.Subscription(node, type, topic, qos)`` with no subscription options, so rmw's
``ignore_local_publications`` is out of reach (rmw_zenoh#496: "Neither rclcpp nor rclpy actually
do anything with this option"), and rmw_fastrtps implements that flag by taking and dropping the
local samples anyway (rmw_fastrtps#536), which keeps the wake-ups we want to lose; the message
info rclpy returns (source/received timestamp, publication/reception sequence numbers) names no
publisher, so a copy cannot be told from its sender either. Hence this module, on the executor:

- :class:`IntraPublisher` wraps an rclpy Publisher. ``publish(msg)`` queues the message object
  itself for every live in-process subscription of the topic (:class:`IntraSubscription`) in the
  executor that spins its node; the executor's spin loop dispatches the queue in publish order
  (subscriptions of a topic in the order they were created), never inside ``publish``;
- the message goes out on DDS when, and only when, a subscriber outside the process is matched:
  ``get_subscription_count()`` minus the live in-process subscriptions of the topic (the nodes of
  one rclpy context share one participant, whose own endpoints match on creation); the count is
  kept from the executor's poll and asked again only when it says nobody outside listens. A
  transient-local publisher always publishes (a late joiner needs its last message);
- the DDS subscriptions of in-process subscribers stay (``ros2 topic echo``, the recorder and the
  graph audit see the graph they saw), but are kept out of the wait set while every publisher of
  the topic is in-process (:meth:`IntraBus.refresh`, every LeanExecutor.REFRESH_PERIOD, 0.5 s): a copy the
  recorder's subscription causes is never delivered twice. When a publisher outside the process
  appears (``ros2 topic pub``), the topic falls back to DDS delivery for everyone until it is
  gone again; at that switch the copies of earlier in-process deliveries still queued in a
  reader are discarded by their source timestamp.

- the DDS write of a publish made inside the executor's spin (a node's callback) is deferred to
  the end of that spin (``LeanExecutor.flush_publishes``), where the process's writes go out back
  to back, in publish order, each serialised by ros.cdr's encoder of its type when there is one:
  one by one between the nodes' callbacks each cost 60-200 us (cold caches), in a burst ~15-20 us.
  A latched publisher, a publish from another thread and one outside a spin write at once; so do
  plain rclpy publishers. A publisher with ``flush_first`` (base_driver's wheel command, the
  lockstep barrier's input) is written first in that burst.

Messages are handed over as they were published, shared by every in-process receiver: an object
to a subscription that takes objects, bytes (a chain output built by ros.cdr) to a raw one; the
other kind is made once per publish (deserialised, or serialised by ros.cdr's encoder) for the
receivers that need it. A receiver must not mutate a received message (our nodes' parsers only
read). Off with ``SWARM_INTRA_PROCESS=0`` (every message over DDS, as before).
"""

from __future__ import annotations

import os
import threading
import time
import weakref

from rclpy.exceptions import InvalidHandle
from rclpy.qos import DurabilityPolicy, ReliabilityPolicy
from rclpy.serialization import deserialize_message, serialize_message
from rclpy.subscription import Subscription

from swarm_tracking.ros import cdr

#: the switch: "0", "false", "off" or "no" turns in-process delivery off
ENV = "SWARM_INTRA_PROCESS"


def enabled(environ=os.environ) -> bool:
    """Whether in-process delivery is on (the default) in this environment."""
    return environ.get(ENV, "1").strip().lower() not in ("0", "false", "off", "no")


class IntraSubscription:
    """An in-process subscriber: the rclpy Subscription (kept for DDS and for the graph) and its callback."""

    __slots__ = ("node", "subscription", "callback", "executor", "delivered", "capable", "raw", "__weakref__")

    def __init__(self, node, subscription: Subscription):
        self.node, self.subscription = node, subscription
        self.callback = subscription.callback
        self.executor = None  # the executor that dispatches to it (None: not live, DDS only)
        self.delivered = 0  # messages handed over in-process
        #: a raw subscription takes serialised messages: in-process, the bytes of a publish of bytes (a
        #: chain output built by ros.cdr), or an object's serialisation
        self.raw = bool(subscription.raw)
        #: a message-only callback on a volatile subscription (a transient-local one needs DDS's history)
        self.capable = (
            subscription._callback_type is Subscription.CallbackType.MessageOnly
            and subscription.qos_profile.durability != DurabilityPolicy.TRANSIENT_LOCAL
        )


class _Topic:
    __slots__ = ("publishers", "subscriptions", "targets", "live", "intra", "last_copy_ns")

    def __init__(self):
        self.publishers: list[IntraPublisher] = []
        self.live: list[IntraPublisher] = []  # the publishers of nodes an executor spins
        self.subscriptions: list[IntraSubscription] = []
        self.targets: list[IntraSubscription] = []  # the live in-process subscriptions
        self.intra = False  # every publisher of the topic is in-process: deliver here, mute the readers
        self.last_copy_ns = 0  # wall time of the last DDS publish of an in-process-delivered message


class IntraPublisher:
    """An rclpy Publisher with in-process delivery (module docstring). Counters: ``intra_delivered``
    (messages handed to in-process subscriptions), ``dds_published`` and ``dds_skipped`` (publishes
    that did or did not go out on DDS)."""

    def __init__(self, bus: IntraBus, node, publisher):
        self._bus, self.node, self.publisher = bus, node, publisher
        self._topic = bus.topic(publisher.topic_name, publisher.msg_type)
        qos = publisher.qos_profile
        self._latched = qos.durability == DurabilityPolicy.TRANSIENT_LOCAL
        self._reliable = qos.reliability == ReliabilityPolicy.RELIABLE
        self.intra_delivered = self.dds_published = self.dds_skipped = 0
        #: a deferred write of this publisher goes out ahead of the others at the end of the spin
        #: (LeanExecutor.flush_publishes: base_driver's wheel command, which world_sim waits for)
        self.flush_first = False
        #: the executor spinning this node (set by the bus's refresh), which may defer the DDS write
        self.executor = None
        self._encode = cdr.encoder_for(publisher.msg_type)
        #: the publisher's matched subscriptions, as of the bus's last refresh (the executor's poll,
        #: every LeanExecutor.REFRESH_PERIOD) or publish. Asking rmw on every publish cost ~1 % of a
        #: robot's CPU: a publish asks only when this says nobody outside listens (a new subscriber
        #: gets every message from its match on); one that left is noticed at the next refresh
        self.matched = 0
        self.count_matched()

    def count_matched(self) -> None:
        try:
            self.matched = self.publisher.get_subscription_count()
        except InvalidHandle:
            self.matched = 0

    def _recount(self) -> int:
        self.count_matched()
        return self.matched

    def publish(self, msg) -> None:
        """Publish a message object, or its serialised CDR (``bytes``: an output built by ros.cdr). An
        in-process receiver gets what it takes: a raw subscription bytes (these, or the object's
        serialisation), any other an object (this one, or these bytes deserialised), each made once
        per publish and shared."""
        topic = self._topic
        if topic.intra:
            targets = topic.targets
            if targets:
                if isinstance(msg, bytes):
                    data, obj = msg, None
                else:
                    data, obj = None, msg
                for sub in targets:
                    if sub.raw:
                        if data is None:
                            data = self._serialise(obj)
                        sub.executor._intra_queue.append((sub, data))
                    else:
                        if obj is None:
                            obj = deserialize_message(data, self.publisher.msg_type)
                        sub.executor._intra_queue.append((sub, obj))
            self.intra_delivered += len(targets)
            if not self._latched and self.matched <= len(targets) and self._recount() <= len(targets):
                self.dds_skipped += 1
                return
            self._send(msg, True)
        elif self._bus.active and not self._latched and self.matched == 0 and self._recount() == 0:
            self.dds_skipped += 1
            return
        else:
            self._send(msg, False)
        self.dds_published += 1

    def _serialise(self, msg) -> bytes:
        """The CDR of a message object (ros.cdr's encoder of its type, else rclpy's)."""
        return self._encode(msg) if self._encode is not None else serialize_message(msg)

    def _send(self, msg, intra_copy: bool) -> None:
        """Out on DDS: now, or (inside a spin of the executor that spins this node, not latched) at
        the end of that spin, with the other deferred publishes of the process (module docstring)."""
        executor = self.executor
        if (
            executor is not None
            and executor.deferring
            and not self._latched
            and executor._thread == threading.get_ident()  # another thread's publish goes out at once
        ):
            executor.defer_publish(self, msg, intra_copy)
        else:
            self.send_now(msg, intra_copy)

    def send_now(self, msg, intra_copy: bool = False, encoded: bool = False) -> None:
        """Publish on DDS; ``encoded`` (the executor's flush): serialised by ros.cdr's encoder of the
        type when there is one (a publish outside a spin hands rclpy the object, as before)."""
        encode = self._encode if encoded and not isinstance(msg, bytes) else None
        self.publisher.publish(msg if encode is None else encode(msg))
        if intra_copy:  # after the write: a switch to DDS mode drops the copies up to this time
            self._topic.last_copy_ns = time.time_ns()

    def __getattr__(self, name):  # topic_name, get_subscription_count, handle, ... of the rclpy Publisher
        return getattr(self.publisher, name)


class IntraBus:
    """The in-process publishers and subscriptions of one rclpy Context, by topic."""

    def __init__(self):
        self._topics: dict[tuple[str, type], _Topic] = {}
        self._executors: dict = {}  # node -> the executor that dispatches its in-process messages
        self.active = False  # some node is attached: in-process delivery is on in this context
        self.version = 0  # bumped when a topic changes mode: the executors recompute what they mute
        self.stale = True  # an entity or node came or went: recompute the live subscriptions

    def topic(self, name: str, msg_type) -> _Topic:
        return self._topics.setdefault((name, msg_type), _Topic())

    def has_publishers(self, name: str, msg_type) -> bool:
        """Some node of this context publishes the topic through ros.intra."""
        topic = self._topics.get((name, msg_type))
        return topic is not None and bool(topic.publishers)

    def add_publisher(self, node, publisher) -> IntraPublisher:
        wrapped = IntraPublisher(self, node, publisher)
        wrapped._topic.publishers.append(wrapped)
        self.stale = True
        self.refresh()
        return wrapped

    def add_subscription(self, node, subscription: Subscription) -> IntraSubscription:
        sub = IntraSubscription(node, subscription)
        self.topic(subscription.topic_name, subscription.msg_type).subscriptions.append(sub)
        self.stale = True
        self.refresh()
        return sub

    def attach(self, node, executor) -> None:
        """``executor`` spins ``node`` and dispatches in-process messages to it."""
        self._executors[node] = executor
        self.active = True
        self.stale = True
        self.refresh()

    def detach(self, node) -> None:
        self._executors.pop(node, None)
        self.active = bool(self._executors)
        self.stale = True
        self.refresh()

    def muted(self) -> set[int]:
        """id() of the rclpy Subscriptions to keep out of the wait set (their topic is delivered here)."""
        return {id(s.subscription) for t in self._topics.values() if t.intra for s in t.targets}

    def mark_stale(self) -> None:
        """Some entity was created or destroyed (the executor's wake-up): the next refresh recomputes all."""
        self.stale = True

    def refresh(self) -> None:
        """Recompute each topic's mode (called on every change and by the executor's poll):
        in-process when the topic has in-process publishers and subscriptions and its readers see
        no publisher beyond those; and each publisher's matched count. The live subscriptions and
        publishers are recomputed only when something came or went (:meth:`mark_stale`)."""
        full, self.stale = self.stale, False
        for topic in self._topics.values():
            if full:
                for sub in topic.subscriptions:
                    sub.executor = self._executors.get(sub.node) if sub.capable else None
                topic.targets = [s for s in topic.subscriptions if s.executor is not None and _valid(s.subscription)]
                topic.live = [p for p in topic.publishers if p.node in self._executors and _valid(p.publisher)]
                for publisher in topic.publishers:
                    publisher.executor = self._executors.get(publisher.node)
            for publisher in topic.publishers:  # also those of nodes no executor of ours spins
                publisher.count_matched()
            intra = bool(topic.live and topic.targets)
            if intra:
                try:
                    intra = topic.targets[0].subscription.get_publisher_count() <= len(topic.publishers)
                except InvalidHandle:
                    intra = False
            if intra != topic.intra:
                self._switch(topic, intra)

    def _switch(self, topic: _Topic, intra: bool) -> None:
        """Drain the readers of the topic's in-process subscriptions: into DDS mode, the copies of
        messages already delivered here are dropped (source timestamp up to the last copy sent);
        back into in-process mode, what DDS delivered and nobody took yet is dispatched."""
        for sub in topic.targets:
            while True:
                try:
                    with sub.subscription.handle:
                        taken = sub.subscription.handle.take_message(sub.subscription.msg_type, sub.raw)
                except InvalidHandle:
                    break
                if taken is None:
                    break
                msg, info = taken
                if intra or info["source_timestamp"] > topic.last_copy_ns:
                    sub.executor._intra_queue.append((sub, msg))
        topic.intra = intra
        self.version += 1


def _valid(entity) -> bool:
    try:
        with entity.handle:
            return True
    except InvalidHandle:
        return False


_BUSES: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def bus_of(context) -> IntraBus:
    """The bus of an rclpy Context (one per process unless a process makes several contexts)."""
    bus = _BUSES.get(context)
    if bus is None:
        bus = _BUSES[context] = IntraBus()
    return bus


def create_publisher(node, msg_type, topic: str, qos) -> IntraPublisher:
    """``node.create_publisher`` with in-process delivery."""
    return bus_of(node.context).add_publisher(node, node.create_publisher(msg_type, topic, qos))


def create_subscription(node, msg_type, topic: str, callback, qos) -> Subscription:
    """``node.create_subscription`` that also receives in-process (the callback takes the message only)."""
    subscription = node.create_subscription(msg_type, topic, callback, qos)
    bus_of(node.context).add_subscription(node, subscription)
    return subscription

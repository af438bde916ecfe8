"""The recorder's own wait (swarm_tracking/bag/recorder.py RawTaker, issue 9) with real rclpy
entities in this process: one wake takes every message queued on each ready subscription, raw,
in order, /clock's subscription first; and the recorder's writer queue gets one item per wake
whose messages land in a bag that mcap and rosbags both read back."""

from __future__ import annotations

import time
from pathlib import Path

import pytest
import rclpy
from mcap.reader import make_reader
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from std_msgs.msg import Header, String

from swarm_tracking.bag.recorder import RawTaker, next_poll_period
from swarm_tracking.bag.sink import BagSink
from swarm_tracking.bag.writer import BagWriter

QOS = QoSProfile(depth=100, reliability=ReliabilityPolicy.RELIABLE)


@pytest.fixture
def node():
    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node("taker_test", context=context)
    yield node
    node.destroy_node()
    rclpy.shutdown(context=context)


def wait_matched(pubs, timeout=10.0):
    deadline = time.monotonic() + timeout
    while any(p.get_subscription_count() == 0 for p in pubs):
        assert time.monotonic() < deadline, "publishers never matched"
        time.sleep(0.02)


def take_until(taker, count, got, timeout=10.0):
    deadline = time.monotonic() + timeout
    wakes = 0
    while len(got) < count:
        assert time.monotonic() < deadline, f"took {len(got)} of {count}"
        if taker.take(0.05):
            wakes += 1
    return wakes


def test_one_wake_takes_every_queued_message_clock_first(node):
    order: list[tuple[str, bytes]] = []
    first = node.create_subscription(Header, "/taker/clockish", lambda d: order.append(("first", d)), QOS, raw=True)
    other = node.create_subscription(String, "/taker/other", lambda d: order.append(("other", d)), QOS, raw=True)
    pub_first = node.create_publisher(Header, "/taker/clockish", QOS)
    pub_other = node.create_publisher(String, "/taker/other", QOS)
    taker = RawTaker(node.context)
    taker.set_subscriptions([first, other])
    wait_matched([pub_first, pub_other])
    for i in range(40):
        pub_other.publish(String(data=f"m{i}"))
    pub_first.publish(Header(frame_id="tick"))
    time.sleep(1.0)  # everything is queued (same process: delivered at once; a loaded machine: slack)
    take_until(taker, 41, order)
    # the first subscription of the list goes first within a wake, even though it was published last
    assert order[0][0] == "first"
    assert deserialize_message(order[0][1], Header).frame_id == "tick"
    others = [deserialize_message(d, String).data for kind, d in order if kind == "other"]
    assert others == [f"m{i}" for i in range(40)]  # raw bytes, in order, none lost
    assert all(isinstance(d, bytes) for _, d in order)
    assert taker.take(0.01) == 0  # nothing left
    taker.close()


def test_only_the_ready_subscriptions_are_taken_first_one_first_when_ready(node):
    got: list[tuple[int, str]] = []
    subs, pubs = [], []
    for i in range(6):
        subs.append(
            node.create_subscription(
                String,
                f"/taker/many_{i}",
                lambda d, i=i: got.append((i, deserialize_message(d, String).data)),
                QOS,
                raw=True,
            )
        )
        pubs.append(node.create_publisher(String, f"/taker/many_{i}", QOS))
    taker = RawTaker(node.context)
    taker.set_subscriptions(subs)
    wait_matched(pubs)
    for k in range(5):  # the first subscription idle: the others in wait-set order, each in order
        pubs[4].publish(String(data=f"d{k}"))
        pubs[2].publish(String(data=f"b{k}"))
    time.sleep(1.0)
    take_until(taker, 10, got)
    assert [d for i, d in got if i == 2] == [f"b{k}" for k in range(5)]
    assert [d for i, d in got if i == 4] == [f"d{k}" for k in range(5)]
    assert {i for i, _ in got} == {2, 4}
    got.clear()
    pubs[3].publish(String(data="c"))
    pubs[0].publish(String(data="a"))  # published last, taken first
    time.sleep(1.0)
    take_until(taker, 2, got)
    assert got[0] == (0, "a") and got[1:] == [(3, "c")]
    assert taker.take(0.01) == 0
    taker.close()


def test_graph_polls_back_off_once_ready_and_reset_on_a_new_topic():
    assert next_poll_period(1.0, False, False, 1.0, 4.0) == 0.2  # until ready: 0.2 s
    assert next_poll_period(0.2, True, False, 1.0, 4.0) == 1.0  # never below the base period
    periods = [1.0]
    for _ in range(4):
        periods.append(next_poll_period(periods[-1], True, False, 1.0, 4.0))
    assert periods == [1.0, 2.0, 4.0, 4.0, 4.0]  # nothing new: doubling up to the cap
    assert next_poll_period(4.0, True, True, 1.0, 4.0) == 1.0  # a new topic: back to the base
    assert next_poll_period(1.0, True, False, 1.0, 1.0) == 1.0  # cap = base: the fixed period


def test_a_wake_takes_a_burst_in_one_go(node):
    got: list[bytes] = []
    sub = node.create_subscription(String, "/taker/burst", got.append, QOS, raw=True)
    pub = node.create_publisher(String, "/taker/burst", QOS)
    taker = RawTaker(node.context)
    taker.set_subscriptions([sub])
    wait_matched([pub])
    for i in range(60):
        pub.publish(String(data=str(i)))
    time.sleep(1.0)
    wakes = take_until(taker, 60, got)
    # the executor took one message per wake (60 wakes); the taker needs one (a few if the
    # delivery straddled the wait)
    assert wakes <= 3
    taker.close()


def test_a_poll_takes_every_queued_message_of_every_subscription_in_order(node):
    """RawTaker.poll (the recorder after a batch sleep): no wait; every queued message of every
    subscription, the first subscription's first, then the others in order, each in publish
    order; 0 when nothing is queued."""
    order: list[tuple[str, str]] = []
    subs = [
        node.create_subscription(String, f"/taker/poll{k}", lambda d, k=k: order.append((k, d)), QOS, raw=True)
        for k in ("a", "b", "c")
    ]
    pubs = {k: node.create_publisher(String, f"/taker/poll{k}", QOS) for k in ("a", "b", "c")}
    taker = RawTaker(node.context)
    taker.set_subscriptions(subs)
    wait_matched(list(pubs.values()))
    assert taker.poll() == 0
    for i in range(4):
        for k in ("c", "b", "a"):
            pubs[k].publish(String(data=f"{k}{i}"))
    time.sleep(1.0)
    taken = taker.poll()
    while len(order) < 12:  # a loaded machine may deliver late: poll again
        taken += taker.poll()
        time.sleep(0.05)
    assert taken == 12
    got = [(k, deserialize_message(d, String).data) for k, d in order]
    for k in ("a", "b", "c"):
        assert [v for kk, v in got if kk == k] == [f"{k}{i}" for i in range(4)]
    if len({k for k, _ in got[:4]}) == 1:  # all delivered before the first poll: a's, then b's, then c's
        assert [k for k, _ in got] == ["a"] * 4 + ["b"] * 4 + ["c"] * 4
    assert taker.poll() == 0
    taker.close()


def test_the_executor_leaves_the_recorders_subscriptions_to_the_taker(node):
    """A subscription marked ``taken_elsewhere`` (the recorder's: Recorder.subscribe) is not in
    the node's executor's wait set (ros.runtime.LeanExecutor), which the recorder spins once a
    second for its services: it took one queued message of each of them (~600 at 30 robots)
    through its own path. The taker takes them all; a plain subscription of the node still
    goes through the executor."""
    from swarm_tracking.ros.runtime import LeanExecutor

    taken: list[bytes] = []
    via_executor: list[bytes] = []
    recorded = node.create_subscription(String, "/taker/recorded", taken.append, QOS, raw=True)
    recorded.taken_elsewhere = True
    node.create_subscription(String, "/taker/plain", via_executor.append, QOS, raw=True)
    pub_recorded = node.create_publisher(String, "/taker/recorded", QOS)
    pub_plain = node.create_publisher(String, "/taker/plain", QOS)
    executor = LeanExecutor(context=node.context, intra_process=False)
    executor.add_node(node)
    taker = RawTaker(node.context)
    taker.set_subscriptions([recorded])
    wait_matched([pub_recorded, pub_plain])
    for i in range(5):
        pub_recorded.publish(String(data=f"r{i}"))
        pub_plain.publish(String(data=f"p{i}"))
    deadline = time.monotonic() + 10.0
    while len(via_executor) < 5:
        assert time.monotonic() < deadline, f"the executor took {len(via_executor)} of 5"
        executor.spin_once(timeout_sec=0.05)
    for _ in range(5):
        executor.spin_once(timeout_sec=0.01)
    assert taken == []  # the executor never took the recorder's
    take_until(taker, 5, taken)
    assert [deserialize_message(d, String).data for d in taken] == [f"r{i}" for i in range(5)]
    taker.close()
    executor.shutdown()


def test_batched_queue_items_make_a_bag_mcap_and_rosbags_read(tmp_path: Path):
    from rosbags.highlevel import AnyReader

    from swarm_tracking.bag.topics import cdr_stamp_ns  # noqa: F401  (the package's zstd shim)

    writer = BagWriter(tmp_path / "bag")
    sink = BagSink(writer)
    sink.start()
    channel = writer.add_topic("/taker/header", "std_msgs/msg/Header", [])
    from rclpy.serialization import serialize_message

    batches = []
    for b in range(5):
        batch = []
        for i in range(30):
            n = b * 30 + i
            msg = Header(frame_id=f"f{n}")
            msg.stamp.sec, msg.stamp.nanosec = divmod(n * 50_000_000, 1_000_000_000)
            batch.append((channel, n * 50_000_000, serialize_message(msg), n * 50_000_000, n))
        batches.append(batch)
        sink.queue.put(batch)
    sink.queue.put(BagSink.STOP)
    sink.join()
    assert sink.error is None
    writer.close()
    with open(writer.mcap_path, "rb") as f:
        messages = list(make_reader(f).iter_messages())
    assert [m.log_time for _, _, m in messages] == [n * 50_000_000 for n in range(150)]
    assert [m.sequence for _, _, m in messages] == list(range(150))
    with AnyReader([tmp_path / "bag"]) as reader:
        frames = [reader.deserialize(raw, conn.msgtype).frame_id for conn, _, raw in reader.messages()]
    assert frames == [f"f{n}" for n in range(150)]

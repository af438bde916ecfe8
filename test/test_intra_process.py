"""In-process delivery (swarm_tracking/ros/intra.py) with real rclpy nodes, a real LeanExecutor and,
for what crosses the process boundary, a real second process: a same-process subscriber gets each
published object exactly once, with or without an outside subscriber; an outside subscriber
still gets every message; an outside publisher still reaches a same-process node; and nothing
goes out on DDS (the publisher's own counter) while no subscriber outside is matched."""

from __future__ import annotations

import subprocess
import sys
import time

import pytest
import rclpy
from rclpy.qos import QoSProfile
from rosproc import spin_until
from std_msgs.msg import Header

from swarm_tracking.ros import intra
from swarm_tracking.ros.qos import RELIABLE
from swarm_tracking.ros.runtime import LeanExecutor

#: the product's RELIABLE with a history deeper than any test's message count: what these tests
#: claim (every message, in order, once) is the intra path's, not KEEP_LAST 10's under load (a CI
#: run's listener, stalled, kept m10-m19 of a burst and dropped m6-m9)
DEEP = QoSProfile(depth=64, reliability=RELIABLE.reliability, history=RELIABLE.history)

pytestmark = [pytest.mark.timeout(180)]

#: an outside process: listens on TOPIC and prints each frame_id, or publishes COUNT messages
#: once a subscriber is matched and then stays until it is told to go (stdin closed)
PEER = r"""
import sys, time, threading
import rclpy
from std_msgs.msg import Header
from rclpy.qos import QoSProfile
from swarm_tracking.ros.qos import RELIABLE
DEEP = QoSProfile(depth=64, reliability=RELIABLE.reliability, history=RELIABLE.history)
role, topic, count = sys.argv[1], sys.argv[2], int(sys.argv[3])
rclpy.init()
node = rclpy.create_node("intra_peer_" + role)
if role == "listen":
    sub = node.create_subscription(Header, topic, lambda m: print("got", m.frame_id, flush=True), DEEP)
    # ready once this reader matched the test's publisher too: the publisher's own count can see this
    # reader first, and a sample written then is dropped here (seen under load: m0-m9 of 20 lost)
    while sub.get_publisher_count() == 0:
        rclpy.spin_once(node, timeout_sec=0.05)
    print("ready", flush=True)
    threading.Thread(target=lambda: (sys.stdin.read(), rclpy.try_shutdown()), daemon=True).start()
    try:
        rclpy.spin(node)
    except Exception:
        pass
else:
    pub = node.create_publisher(Header, topic, DEEP)
    while pub.get_subscription_count() == 0:
        time.sleep(0.05)
    time.sleep(1.0)  # the other side's poll (LeanExecutor.REFRESH_PERIOD, 0.5 s) sees this publisher
    for i in range(count):
        pub.publish(Header(frame_id=f"outside_{i}"))
        time.sleep(0.05)
    print("sent", flush=True)
    if role == "talk2":  # a second batch once told (a line on stdin)
        sys.stdin.readline()
        for i in range(count, 2 * count):
            pub.publish(Header(frame_id=f"outside_{i}"))
            time.sleep(0.05)
        print("sent", flush=True)
    sys.stdin.read()
"""


def spin_for(executor, seconds):
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.05)


def peer(ros_env, role, topic, count=0):
    return subprocess.Popen(
        [sys.executable, "-c", PEER, role, topic, str(count)],
        env=ros_env,
        stdin=subprocess.PIPE,
        stdout=subprocess.PIPE,
        text=True,
        start_new_session=True,
    )


def chain(topic, executor=None):
    """A publishing node and a subscribing node on ``topic``, both in-process, spun by one executor."""
    executor = executor or LeanExecutor(intra_process=True)
    source, sink = rclpy.create_node("intra_source"), rclpy.create_node("intra_sink")
    pub = intra.create_publisher(source, Header, topic, DEEP)
    got: list = []
    intra.create_subscription(sink, Header, topic, got.append, DEEP)
    executor.add_node(source)
    executor.add_node(sink)
    spin_until(executor, lambda: pub.get_subscription_count() >= 1, 60.0)  # the graph still sees the subscription
    return executor, pub, got


def test_a_same_process_subscriber_gets_each_object_once_and_nothing_goes_on_dds(context):
    executor, pub, got = chain("/intra/alone")
    sent = [Header(frame_id=f"m{i}") for i in range(30)]
    for msg in sent:
        pub.publish(msg)
        assert len(got) < len(sent)  # never delivered inside publish
    spin_until(executor, lambda: len(got) == len(sent), 60.0)
    spin_for(executor, 0.5)  # no second copy arrives later over DDS
    assert len(got) == len(sent) and all(a is b for a, b in zip(got, sent))  # the objects, in order
    assert (pub.intra_delivered, pub.dds_published, pub.dds_skipped) == (30, 0, 30)
    assert pub.get_subscription_count() == 1  # the DDS subscription exists, for the graph
    executor.shutdown()


def test_the_switch_turns_it_off(context):
    executor, pub, got = chain("/intra/off", LeanExecutor(intra_process=False))
    sent = [Header(frame_id=f"m{i}") for i in range(5)]
    for msg in sent:
        pub.publish(msg)
    spin_until(executor, lambda: len(got) == 5, 60.0)
    spin_for(executor, 0.3)
    assert [m.frame_id for m in got] == [m.frame_id for m in sent] and got[0] is not sent[0]  # over DDS
    assert (pub.intra_delivered, pub.dds_published) == (0, 5)
    executor.shutdown()


def test_an_outside_subscriber_gets_every_message_and_the_inside_one_no_copy(context, ros_env):
    executor, pub, got = chain("/intra/watched")
    listener = peer(ros_env, "listen", "/intra/watched")
    try:
        assert listener.stdout.readline().strip() == "ready"
        spin_until(executor, lambda: pub.get_subscription_count() == 2, 60.0)
        for i in range(20):
            pub.publish(Header(frame_id=f"m{i}"))
            spin_for(executor, 0.02)
        spin_for(executor, 1.0)
        out = listener.communicate(input="", timeout=60)[0].split("\n")
    finally:
        if listener.poll() is None:
            listener.kill()
    assert [m.frame_id for m in got] == [f"m{i}" for i in range(20)]  # once each, in order
    assert [line for line in out if line.startswith("got")] == [f"got m{i}" for i in range(20)]
    assert (pub.intra_delivered, pub.dds_published, pub.dds_skipped) == (20, 20, 0)
    executor.shutdown()


def test_an_outside_publisher_still_reaches_a_same_process_node(context, ros_env):
    executor, pub, got = chain("/intra/shared")
    pub.publish(Header(frame_id="before"))
    spin_until(executor, lambda: len(got) == 1, 60.0)
    talker = peer(ros_env, "talk", "/intra/shared", count=5)
    try:
        spin_until(executor, lambda: any(m.frame_id == "outside_4" for m in got), 60.0)
        pub.publish(Header(frame_id="during"))  # the topic has an outside publisher now: over DDS
        spin_until(executor, lambda: any(m.frame_id == "during" for m in got), 60.0)
        spin_for(executor, 0.5)
        talker.stdin.close()
        talker.wait(timeout=60)
        spin_for(executor, 0.5)  # its publisher gone: in-process again
        pub.publish(Header(frame_id="after"))
        spin_until(executor, lambda: any(m.frame_id == "after" for m in got), 60.0)
        spin_for(executor, 0.5)
    finally:
        if talker.poll() is None:
            talker.kill()
    names = [m.frame_id for m in got]
    assert names == ["before", *[f"outside_{i}" for i in range(5)], "during", "after"]  # each once
    executor.shutdown()


def test_a_publish_inside_a_spin_goes_out_on_dds_at_its_end_in_order(context, ros_env):
    """The DDS write of a publish from a callback waits for the end of the executor's spin
    (LeanExecutor.flush_publishes); the outside subscriber still gets every message, in order,
    and the inside one each object once."""
    executor, pub, got = chain("/intra/deferred")
    listener = peer(ros_env, "listen", "/intra/deferred")
    queued_in_callback: list = []
    sent = [0]
    source = pub.node

    def tick():
        if sent[0] < 20:
            pub.publish(Header(frame_id=f"m{sent[0]}"))
            pub.publish(Header(frame_id=f"m{sent[0] + 1}"))
            sent[0] += 2
            queued_in_callback.append(len(executor._dds_queue))

    try:
        assert listener.stdout.readline().strip() == "ready"
        spin_until(executor, lambda: pub.get_subscription_count() == 2, 60.0)
        source.create_timer(0.02, tick)
        spin_until(executor, lambda: sent[0] >= 20, 60.0)
        assert not executor._dds_queue  # written at the end of the spin that queued them
        spin_for(executor, 1.0)
        out = listener.communicate(input="", timeout=60)[0].split("\n")
    finally:
        if listener.poll() is None:
            listener.kill()
    assert queued_in_callback and all(n >= 2 for n in queued_in_callback)  # deferred, not written in publish
    assert [m.frame_id for m in got] == [f"m{i}" for i in range(20)]
    assert [line for line in out if line.startswith("got")] == [f"got m{i}" for i in range(20)]
    assert (pub.intra_delivered, pub.dds_published, pub.dds_skipped) == (20, 20, 0)
    executor.shutdown()


def test_a_topic_two_nodes_subscribe_is_taken_once_and_a_new_leader_repeats_nothing(context, ros_env):
    """An outside publisher's topic subscribed by two nodes of the process (world_sim's camera_info
    and wheels/state in a robot): one reader is taken and each message handed to both callbacks
    (LeanExecutor._fanout_groups); the other reader stays matched, out of the wait set. Once the
    first node is gone, the second's reader takes over without delivering again what it holds."""
    executor = LeanExecutor(intra_process=True)
    first, second = rclpy.create_node("fanout_first"), rclpy.create_node("fanout_second")
    got_first: list = []
    got_second: list = []
    sub_first = first.create_subscription(Header, "/fanout/topic", got_first.append, RELIABLE)
    sub_second = second.create_subscription(Header, "/fanout/topic", got_second.append, RELIABLE)
    executor.add_node(first)
    executor.add_node(second)
    talker = peer(ros_env, "talk2", "/fanout/topic", count=5)
    try:
        spin_until(executor, lambda: len(got_second) == 5, 60.0)
        assert talker.stdout.readline().strip() == "sent"
        spin_for(executor, 0.5)
        batch = [f"outside_{i}" for i in range(5)]
        assert [m.frame_id for m in got_first] == batch and [m.frame_id for m in got_second] == batch
        assert all(a is b for a, b in zip(got_first, got_second))  # one take, one object for both
        assert id(sub_second) in executor._fanout_muted and id(sub_first) not in executor._fanout_muted
        assert sub_second.get_publisher_count() == 1  # still matched: the graph is unchanged
        executor.remove_node(first)
        first.destroy_node()
        spin_for(executor, 0.5)  # the second's reader holds the first batch: not delivered again
        assert [m.frame_id for m in got_second] == batch
        talker.stdin.write("more\n")
        talker.stdin.flush()
        spin_until(executor, lambda: len(got_second) >= 10, 60.0)
        spin_for(executor, 0.5)
    finally:
        talker.kill()
        talker.wait(timeout=60)
    assert [m.frame_id for m in got_second] == [f"outside_{i}" for i in range(10)]
    assert len(got_first) == 5
    executor.shutdown()

"""The process runtime's LeanExecutor (swarm_tracking/ros/runtime.py) with real rclpy entities in
this process: it must run what rclpy's own executor runs (subscriptions, timers, services and
their clients, guard conditions), follow entities created and destroyed while it spins, and
stop quietly on shutdown."""

from __future__ import annotations

import time

import rclpy
from rcl_interfaces.srv import GetParameters
from rosproc import spin_until
from std_msgs.msg import Header, String

from swarm_tracking.ros.qos import RELIABLE
from swarm_tracking.ros.runtime import LeanExecutor, ProcessRuntime, make_executor


def test_the_default_executor_is_the_lean_one(context, monkeypatch):
    monkeypatch.delenv("SWARM_EXECUTOR", raising=False)
    assert isinstance(make_executor(), LeanExecutor)
    monkeypatch.setenv("SWARM_EXECUTOR", "single")
    assert not isinstance(make_executor(), LeanExecutor)


def test_messages_timers_services_and_guards_all_run(context):
    executor = LeanExecutor()
    node = rclpy.create_node("lean_a")
    peer = rclpy.create_node("lean_b")
    executor.add_node(node)
    executor.add_node(peer)
    got, fired, guarded = [], [], []
    node.create_subscription(String, "/lean/topic", got.append, RELIABLE)
    pub = peer.create_publisher(String, "/lean/topic", RELIABLE)
    node.create_timer(0.02, lambda: fired.append(1))
    guard = node.create_guard_condition(lambda: guarded.append(1))
    spin_until(executor, lambda: pub.get_subscription_count() > 0)
    for i in range(8):  # within the depth of RELIABLE (10): nothing may be lost
        pub.publish(String(data=str(i)))
    spin_until(executor, lambda: len(got) == 8)
    assert [m.data for m in got] == [str(i) for i in range(8)]  # in order, none lost
    spin_until(executor, lambda: len(fired) >= 3)
    guard.trigger()
    spin_until(executor, lambda: guarded)
    # a parameter service of node, called by a client of peer (service + client + future)
    client = peer.create_client(GetParameters, "/lean_a/get_parameters")
    spin_until(executor, client.service_is_ready)
    future = client.call_async(GetParameters.Request(names=["use_sim_time"]))
    spin_until(executor, future.done)
    assert future.result().values[0].bool_value is False
    executor.shutdown()
    node.destroy_node()
    peer.destroy_node()


def test_entities_created_and_destroyed_while_spinning(context):
    executor = LeanExecutor()
    node = rclpy.create_node("lean_c")
    executor.add_node(node)
    pub = node.create_publisher(Header, "/lean/h", RELIABLE)
    first, second = [], []
    holder = {}

    def on_first(msg):
        first.append(msg)
        node.destroy_subscription(holder["sub"])  # inside its own callback
        holder["late"] = node.create_subscription(Header, "/lean/h", second.append, RELIABLE)

    holder["sub"] = node.create_subscription(Header, "/lean/h", on_first, RELIABLE)
    spin_until(executor, lambda: pub.get_subscription_count() == 1)
    pub.publish(Header(frame_id="1"))
    spin_until(executor, lambda: first and pub.get_subscription_count() == 1 and "late" in holder)
    pub.publish(Header(frame_id="2"))
    spin_until(executor, lambda: second)
    assert [m.frame_id for m in first] == ["1"] and [m.frame_id for m in second] == ["2"]
    # a node added after spinning started is served too
    other = rclpy.create_node("lean_d")
    heard = []
    other.create_subscription(Header, "/lean/h", heard.append, RELIABLE)
    executor.add_node(other)
    spin_until(executor, lambda: pub.get_subscription_count() == 2)
    pub.publish(Header(frame_id="3"))
    spin_until(executor, lambda: heard)
    executor.shutdown()
    node.destroy_node()
    other.destroy_node()


def test_process_runtime_stops_quietly_when_the_context_shuts_down():
    with ProcessRuntime() as runtime:
        node = runtime.add(rclpy.create_node("lean_e"))
        node.create_timer(0.05, rclpy.shutdown)  # like SIGINT's handler: the context goes down
        started = time.monotonic()
        runtime.spin()
        assert time.monotonic() - started < 5.0
    assert not rclpy.ok()


def test_a_robot_host_stopped_while_it_waits_for_its_chain_returns_quietly():
    """nodes.robot.wait_until_connected: the context going down under the wait (SIGINT's handler) ends it
    with False, not with the rcl error of a spin or of a connection report's graph query on the dead
    context ("publisher's context is invalid": a clean-clone CI run of a65fb49, test_multihost's robot alone
    on its host, stopped while it waited for a world that never came)."""
    from swarm_tracking.nodes.robot import create_robot_nodes, wait_until_connected

    with ProcessRuntime() as runtime:
        nodes = [runtime.add(node) for node in create_robot_nodes(["/robot_46"])]
        # no world: the chain never connects (a plain node's timer: the robot nodes' clocks are simulated time)
        runtime.add(rclpy.create_node("stopper")).create_timer(0.3, rclpy.shutdown)
        started = time.monotonic()
        assert wait_until_connected(nodes, runtime.executor, timeout=30.0) is False
        assert time.monotonic() - started < 10.0
    assert not rclpy.ok()

"""LeanExecutor's deferred DDS writes (issue 9): a publisher with ``flush_first`` (base_driver's wheel
command, which world_sim's lockstep barrier waits for) is written ahead of the others at the end of the
spin, the others in publish order; a publish outside a spin is written at once."""

from __future__ import annotations

import threading

import numpy as np
import rclpy
from sensor_msgs.msg import JointState

from swarm_tracking.ros import intra
from swarm_tracking.ros.qos import RELIABLE
from swarm_tracking.ros.runtime import LeanExecutor


class _Recorder:
    def __init__(self, name: str, written: list, flush_first: bool = False):
        self.name, self.written, self.flush_first = name, written, flush_first

    def send_now(self, msg, intra_copy=False, encoded=False):
        self.written.append((self.name, msg))


def test_flush_first_writes_go_out_ahead_in_publish_order(context):
    executor = LeanExecutor()
    written: list = []
    a, b = _Recorder("a", written), _Recorder("b", written)
    wheels = _Recorder("wheels", written, flush_first=True)
    for publisher, msg in ((a, 1), (b, 2), (wheels, 3), (a, 4), (wheels, 5)):
        executor.defer_publish(publisher, msg, False)
    executor.flush_publishes()
    assert written == [("wheels", 3), ("wheels", 5), ("a", 1), ("b", 2), ("a", 4)]
    written.clear()
    executor.flush_publishes()  # both queues were emptied
    assert written == []


def test_base_drivers_command_is_deferred_to_the_end_of_the_spin_and_written_first(context):
    from swarm_tracking.nodes.base_driver import BaseDriver

    executor = LeanExecutor()
    driver = BaseDriver()
    listener = rclpy.create_node("chain_flush_listener")  # not spun by the executor: an outside subscriber
    received: list = []
    listener.create_subscription(JointState, "wheels/command", received.append, RELIABLE)
    try:
        executor.add_node(driver)
        assert isinstance(driver.command_pub, intra.IntraPublisher) and driver.command_pub.flush_first
        deadline = 50
        while driver.command_pub.get_subscription_count() == 0 and deadline:
            executor.spin_once(timeout_sec=0.1)
            deadline -= 1
        driver.command_pub.count_matched()
        executor.deferring = True  # as inside spin_once: the write waits for the flush
        executor._thread = threading.get_ident()
        driver.command(1_000_000, np.zeros(3))
        executor.deferring = False
        assert len(executor._dds_first) == 1 and not executor._dds_queue
        executor.flush_publishes()
        assert not executor._dds_first
        for _ in range(50):
            rclpy.spin_once(listener, timeout_sec=0.1)
            if received:
                break
        assert len(received) == 1 and received[0].header.stamp.nanosec == 1_000_000
    finally:
        executor.remove_node(driver)
        driver.destroy_node()
        listener.destroy_node()

"""base_driver's lockstep join of cmd_vel with wheels/state, by order of arrival (issue 9).

Real rclpy nodes in this process exchanging real messages: a stand-in for world_sim and the
chain publishes ``wheels/state`` and ``cmd_vel`` in a chosen order, and reads ``wheels/command``.
The case that went wrong under load: world_sim gives up on a tick (lockstep_timeout) and sends
the next state before the chain's cmd_vel of the first one arrived. Each command must still
answer its own tick, in order, and the robot must be back in step at once (with the cmd_vel
stamped by its tick, and with an unstamped one).
"""

from __future__ import annotations

import numpy as np
import pytest
import rclpy
import rosproc
from geometry_msgs.msg import TwistStamped
from sensor_msgs.msg import JointState

from swarm_tracking.core.base_control import wheel_setpoints
from swarm_tracking.ros import convert
from swarm_tracking.ros.qos import RELIABLE
from swarm_tracking.ros.runtime import make_executor

NS = "/join_test"
TICK_NS = 50_000_000


@pytest.fixture
def rig():
    from swarm_tracking.nodes.base_driver import BaseDriver

    rclpy.init()
    driver = BaseDriver(namespace=NS)
    peer = rclpy.create_node("join_peer", namespace=NS)
    state_pub = peer.create_publisher(JointState, "wheels/state", RELIABLE)
    twist_pub = peer.create_publisher(TwistStamped, "cmd_vel", RELIABLE)
    commands: list = []
    peer.create_subscription(JointState, "wheels/command", commands.append, RELIABLE)
    executor = make_executor()
    executor.add_node(driver)
    executor.add_node(peer)

    def spin_until(condition, timeout=10.0):
        rosproc.spin_until(executor, condition, timeout)

    spin_until(lambda: state_pub.get_subscription_count() and twist_pub.get_subscription_count())
    spin_until(lambda: driver.command_pub.get_subscription_count() > 0)

    def send_state(tick):
        before = len(driver.unanswered) + (driver.last_command_stamp or 0)
        state_pub.publish(convert.joint_state(convert.stamp_from_ns(tick * TICK_NS), [0.0] * 3, [0.0] * 3, [0.0] * 3))
        spin_until(lambda: len(driver.unanswered) + (driver.last_command_stamp or 0) != before)

    def send_twist(vx, tick, expect_command: bool):
        """hybrid_servo's cmd_vel of ``tick`` (None: unstamped, a zero stamp)."""
        count, queued = len(commands), len(driver.plain_twists) + len(driver.stamped_twists)
        msg = TwistStamped()
        msg.header.stamp = convert.stamp_from_ns(0 if tick is None else tick * TICK_NS)
        msg.twist.linear = convert_vector(vx)
        twist_pub.publish(msg)
        if expect_command:
            spin_until(lambda: len(commands) > count)
        else:
            spin_until(lambda: len(driver.plain_twists) + len(driver.stamped_twists) > queued)

    yield driver, commands, send_state, send_twist, spin_until
    executor.shutdown()
    driver.destroy_node()
    peer.destroy_node()
    rclpy.shutdown()


def convert_vector(vx):
    from geometry_msgs.msg import Vector3

    return Vector3(x=float(vx), y=0.0, z=0.0)


def setpoints_of(driver, vx):
    return wheel_setpoints(np.array([vx, 0.0, 0.0]), driver.geometry, driver.params.max_wheel_speed)


def test_each_command_answers_its_own_tick_in_either_order_and_after_a_missed_barrier(rig):
    driver, commands, send_state, send_twist, spin_until = rig
    # tick 0: the state first, then the chain's cmd_vel
    send_state(0)
    send_twist(0.10, 0, expect_command=True)
    # tick 1: the chain wins the race; the command waits for its state
    send_twist(0.20, 1, expect_command=False)
    assert len(commands) == 1
    send_state(1)
    spin_until(lambda: len(commands) == 2)
    # tick 2 is late: world_sim gives up on it and sends tick 3 before the chain's cmd_vel of 2
    send_state(2)
    send_state(3)
    assert len(commands) == 2
    send_twist(0.30, 2, expect_command=True)  # the chain's answer to tick 2
    send_twist(0.40, 3, expect_command=True)  # ... and to tick 3: back in step
    # ticks 4 and 5 unstamped (a zero stamp): each answers the oldest state not answered yet
    send_state(4)
    send_state(5)
    send_twist(0.50, None, expect_command=True)
    send_twist(0.60, None, expect_command=True)
    # tick 6 has no cmd_vel at all (the chain dropped it); tick 7's, stamped, answers tick 7
    send_state(6)
    send_state(7)
    send_twist(0.80, 7, expect_command=True)
    stamps = [convert.ns_from_stamp(c.header.stamp) // TICK_NS for c in commands]
    assert stamps == [0, 1, 2, 3, 4, 5, 7]
    for command, vx in zip(commands, (0.10, 0.20, 0.30, 0.40, 0.50, 0.60, 0.80)):
        np.testing.assert_allclose(np.frombuffer(command.velocity, float), setpoints_of(driver, vx))
    assert not driver.unanswered and not driver.plain_twists and not driver.stamped_twists

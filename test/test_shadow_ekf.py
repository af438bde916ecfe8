"""nekf_estimator's shadow EKF (issue 10 §4): the plain EKF beside the NEKF on the same inputs.

A real NekfEstimator node in this process, fed real wheels/state and observation/targets
messages by a peer node: with ``filter: nekf`` it publishes ``odom_ekf`` and
``tracking/target_estimate_ekf`` every tick, and they are what a plain core EKF gives on the
inputs the peer sent (so the shadow sees exactly the NEKF's inputs); with ``filter: ekf`` or
``shadow_ekf: false`` there is no shadow topic.
"""

from __future__ import annotations

import time

import numpy as np
import pytest
import rclpy
import rosproc
from geometry_msgs.msg import PoseArray
from nav_msgs.msg import Odometry
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

from swarm_tracking.core.config_files import node_parameter_defaults
from swarm_tracking.core.estimator_tick import EstimatorTick, make_filter
from swarm_tracking.interfaces import ODOM, ODOM_EKF, TARGET_ESTIMATE, TARGET_ESTIMATE_EKF
from swarm_tracking.ros import convert
from swarm_tracking.ros.qos import RELIABLE
from swarm_tracking.ros.runtime import make_executor

NS = "/shadow_test"
TICK_NS = 50_000_000
TICKS = 40


def inputs(tick: int):
    """Wheel speeds turning the robot, and a target moving across its view (x, y, class id)."""
    speeds = np.array([2.0 + np.sin(0.2 * tick), -1.0, 0.5 * np.cos(0.1 * tick)])
    target = np.array([[1.5 + 0.01 * tick, 0.3 - 0.005 * tick, 1.0]])
    return speeds, target


def run_node(overrides: list[Parameter]):
    from swarm_tracking.nodes.nekf_estimator import NekfEstimator

    rclpy.init()
    try:
        node = NekfEstimator(namespace=NS, parameter_overrides=overrides)
        peer = rclpy.create_node("shadow_peer", namespace=NS)
        clock_pub = peer.create_publisher(Clock, "/clock", RELIABLE)
        wheels_pub = peer.create_publisher(JointState, "wheels/state", RELIABLE)
        targets_pub = peer.create_publisher(PoseArray, "observation/targets", RELIABLE)
        # the estimator's target assignment (target_choice) also joins observation's neighbours: none here
        neighbours_pub = peer.create_publisher(PoseArray, "observation/neighbors", RELIABLE)
        received: dict[str, list] = {t: [] for t in (ODOM, TARGET_ESTIMATE, ODOM_EKF, TARGET_ESTIMATE_EKF)}
        for topic, got in received.items():
            peer.create_subscription(Odometry, topic, got.append, RELIABLE)
        executor = make_executor()
        executor.add_node(node)
        executor.add_node(peer)

        def spin_until(condition, timeout=300.0):
            rosproc.spin_until(executor, condition, timeout)

        spin_until(lambda: all(p.get_subscription_count() for p in (wheels_pub, targets_pub, neighbours_pub)))
        spin_until(lambda: node.odom_pub.get_subscription_count() > 0)
        shadow_topics = [f"{NS}/{ODOM_EKF}", f"{NS}/{TARGET_ESTIMATE_EKF}"]
        if node.shadow is not None:
            spin_until(lambda: all(peer.count_publishers(t) > 0 for t in shadow_topics))
            time.sleep(0.2)
            executor.spin_once(timeout_sec=0.1)
        for tick in range(1, TICKS + 1):
            stamp = convert.stamp_from_ns(tick * TICK_NS)
            speeds, target = inputs(tick)
            clock_pub.publish(Clock(clock=stamp))
            wheels_pub.publish(convert.joint_state(stamp, velocity=list(speeds)))
            targets_pub.publish(convert.points_pose_array(target[:, :2], stamp, "base_link", z=target[:, 2]))
            neighbours_pub.publish(convert.points_pose_array(np.zeros((0, 2)), stamp, "base_link"))
            spin_until(lambda t=tick: len(received[ODOM]) >= t)
        if node.shadow is not None:
            spin_until(lambda: len(received[TARGET_ESTIMATE_EKF]) >= TICKS)
        else:
            for _ in range(10):
                executor.spin_once(timeout_sec=0.02)
        publishers = {t: peer.count_publishers(t) for t in shadow_topics}
        node.destroy_node()
        peer.destroy_node()
        return received, publishers
    finally:
        rclpy.shutdown()


def plain_ekf_on_the_same_inputs():
    params = {k: v for k, (v, _, _) in node_parameter_defaults("nekf_estimator").items()}
    ekf, tick = make_filter("ekf", params), EstimatorTick()
    poses, targets = [], []
    for k in range(1, TICKS + 1):
        speeds, target = inputs(k)
        tick.step([ekf], k * TICK_NS, speeds, target)
        poses.append(ekf.pose)
        targets.append(ekf.target_in_robot_frame()[0])
    return np.array(poses), np.array(targets)


def pose_of(msg) -> np.ndarray:
    p = msg.pose.pose
    return np.array([p.position.x, p.position.y, convert.yaw_from_quaternion(p.orientation)])


@pytest.mark.timeout(900)
def test_the_shadow_ekf_is_the_plain_ekf_on_the_nekfs_inputs():
    received, publishers = run_node([])
    assert all(publishers.values()), publishers
    shadow_odom = sorted(received[ODOM_EKF], key=lambda m: convert.ns_from_stamp(m.header.stamp))
    shadow_est = sorted(received[TARGET_ESTIMATE_EKF], key=lambda m: convert.ns_from_stamp(m.header.stamp))
    assert [convert.ns_from_stamp(m.header.stamp) for m in shadow_odom] == [k * TICK_NS for k in range(1, TICKS + 1)]
    assert shadow_odom[0].header.frame_id == received[ODOM][0].header.frame_id == "shadow_test/odom"
    assert shadow_est[-1].child_frame_id == received[TARGET_ESTIMATE][-1].child_frame_id == "shadow_test/target"
    poses, targets = plain_ekf_on_the_same_inputs()
    np.testing.assert_allclose([pose_of(m) for m in shadow_odom], poses, atol=1e-9)
    got = [
        [m.pose.pose.position.x, m.pose.pose.position.y, m.twist.twist.linear.x, m.twist.twist.linear.y]
        for m in shadow_est
    ]
    np.testing.assert_allclose(got, targets, atol=1e-9)
    # the robot turned and moved: the pose is no trivial zero
    assert np.hypot(*poses[-1, :2]) > 0.05


@pytest.mark.timeout(900)
@pytest.mark.parametrize(
    "overrides",
    [[Parameter("filter", value="ekf")], [Parameter("shadow_ekf", value=False)]],
    ids=["filter_ekf", "shadow_off"],
)
def test_no_shadow_topics_without_the_nekf_or_with_the_shadow_off(overrides):
    received, publishers = run_node(overrides)
    assert not any(publishers.values()), publishers
    assert len(received[ODOM]) >= TICKS and not received[ODOM_EKF]

"""nekf_estimator: the robot's own motion and the tracked target's position and velocity.

Paper §6, docs/algorithms.md E. Parameter ``filter``: ``nekf`` (default) runs the neural-network EKF
(core.nekf.NeuralEkf: f_true plus a small torch MLP whose weights are filter states, trained
online by the filter), ``ekf`` the plain EKF (core.ekf.TargetTrackingEkf) for comparison runs.
Both predict from the wheel encoders through the omni forward kinematics (f_true) and a
constant-velocity target, and update with the target's range and bearing from the observation
function. The target followed is the one the tracker follows: the largest 1/d^2 preference
(core.tracking.gravitational_preference), or with ``target_choice: assignment`` the one the robot's
nearest-pair assignment gives it (core.tracking.TargetAssignment, stepped here on the tracker's own
inputs: observation's neighbours and targets, the odom twist of the last tick); its class id is the
filter's target identity. A target the assignment gives but the camera no longer sees gets no update.
torch is imported only when ``filter`` is ``nekf`` (docs/dependency-costs.md: ~1 s and ~210 MB per process).

Publishes ``odom`` (nav_msgs/Odometry, frame robot_i/odom, child robot_i/base_link, body
twist from the encoders, with the NEKF's learnt wheel correction), the same pose as the
TF ``robot_i/odom -> robot_i/base_link`` on ``tf`` (ros.tf, REP-105), and
``tracking/target_estimate`` (Odometry in robot_i/base_link: the target centre relative to the
robot, its velocity over the floor in base_link axes, with covariances; child_frame_id
``robot_i/target`` when there is an estimate, "" when there is none). The velocity is the
hybrid servo's eq. 2 feed-forward v_p_hat.

Shadow EKF (parameter ``shadow_ekf``, default on; issue 10 §4): with ``filter: nekf`` the node also
runs the plain EKF on the same inputs (the same wheel speeds, the same followed target's range and
bearing, the same re-initialisations) and publishes its estimates on ``odom_ekf`` and
``tracking/target_estimate_ekf``, messages of the same form as ``odom`` and
``tracking/target_estimate``, so one recorded run compares the NEKF with the EKF (report
section estimation, bench/nekf_swarm.py). Nothing in the robot subscribes to them: the robot's
control uses the configured filter only, and they are not chain outputs (the launcher's
connection check does not wait for them; the recorder records them when it sees them). No TF.
Its cost is the plain EKF's predict and update per tick (bench/bench_nekf.py ``ekf_update_ms``,
bench/nekf_replay.py ``ms_per_tick``).

    ros2 run swarm_tracking nekf_estimator --ros-args -r __ns:=/robot_3
"""

from __future__ import annotations

import numpy as np
from geometry_msgs.msg import PoseArray
from nav_msgs.msg import Odometry
from sensor_msgs.msg import JointState

from swarm_tracking.core.ekf import OCCLUDED_MEASUREMENT, TargetTrackingEkf
from swarm_tracking.core.estimator_tick import EstimatorTick, make_filter
from swarm_tracking.core.omni import OmniGeometry, twist_from_wheel_speeds
from swarm_tracking.core.tracking import TARGET_CHOICES, target_assignment
from swarm_tracking.interfaces import (
    OBSERVATION_NEIGHBORS,
    OBSERVATION_TARGETS,
    ODOM,
    ODOM_EKF,
    TARGET_ESTIMATE,
    TARGET_ESTIMATE_EKF,
    WHEEL_STATE,
)
from swarm_tracking.nodes import run_node
from swarm_tracking.ros import cdr, convert, parse
from swarm_tracking.ros.robot_node import RobotNode
from swarm_tracking.ros.tf import TfBroadcaster

FILTERS = ("nekf", "ekf")
NO_ESTIMATE = ""  # child_frame_id of a target estimate that does not exist


class NekfEstimator(RobotNode):
    #: the filter is built from its parameters at start-up: all read_only
    CHOICES = {
        **RobotNode.CHOICES,
        "filter": FILTERS,
        "occluded_measurement": OCCLUDED_MEASUREMENT,
        "target_choice": TARGET_CHOICES,
    }

    def __init__(self, **node_kwargs):
        super().__init__("nekf_estimator", **node_kwargs)
        p = self.params
        self.geometry = OmniGeometry(p.wheel_radius, p.wheel_distance)
        self.filter = make_filter(p.filter, vars(p))  # nekf imports torch
        # the plain EKF beside the NEKF on the same inputs (module docstring); never used for control
        self.shadow: TargetTrackingEkf | None = None
        if p.filter == "nekf" and p.shadow_ekf:
            self.shadow = make_filter("ekf", vars(p))
            # plain publishers, not create_output: nobody in the robot's chain subscribes
            self.shadow_odom_pub = self.create_record_output(Odometry, ODOM_EKF, self.sensor_qos)
            self.shadow_estimate_pub = self.create_record_output(Odometry, TARGET_ESTIMATE_EKF, self.sensor_qos)
        self.tick = EstimatorTick()  # the per-tick use of the inputs (core.estimator_tick)
        self.odom_pub = self.create_output(Odometry, ODOM)
        self.tf = TfBroadcaster(self)  # not in the chain: nobody inside the robot listens
        self.estimate_pub = self.create_output(Odometry, TARGET_ESTIMATE)
        # the target to filter is the one the tracker follows: with target_choice assignment the same
        # core.tracking.TargetAssignment stepped on the tracker's inputs (neighbours, targets, the last odom)
        self.assignment = target_assignment(p.target_choice, p.target_memory, p.assignment_hysteresis)
        self.join = self.make_join(["wheels", "targets", "neighbors"], self.on_tick, trigger="wheels")
        self.subscribe_input(
            JointState, WHEEL_STATE, parse.wheel_state, self.join, "wheels", raw_parse=parse.wheel_state_cdr
        )
        # observation's targets arrive serialised (ros.cdr; RobotNode.subscribe_input's raw_parse)
        targets = dict(parse=parse.flagged_points, raw_parse=parse.flagged_points_cdr)
        self.subscribe_input(PoseArray, OBSERVATION_TARGETS, join=self.join, key="targets", **targets)
        self.subscribe_input(
            PoseArray, OBSERVATION_NEIGHBORS, parse.points, self.join, "neighbors", raw_parse=parse.points_cdr
        )

    def on_tick(self, stamp_ns: int, inputs: dict) -> None:
        wheel_speeds = inputs["wheels"][1] if inputs["wheels"] is not None else None
        filters = [self.filter] if self.shadow is None else [self.filter, self.shadow]
        targets, followed = inputs["targets"], None
        if self.assignment is not None:
            _, followed = self.assignment.step(stamp_ns, targets, inputs["neighbors"])
        used = self.tick.step(filters, stamp_ns, wheel_speeds, targets, followed)
        self.publish(stamp_ns, used)

    def publish(self, stamp_ns: int, wheel_speeds: np.ndarray) -> None:
        corrected_twist = getattr(self.filter, "corrected_twist", None)
        twist = (
            corrected_twist(wheel_speeds) if corrected_twist else twist_from_wheel_speeds(wheel_speeds, self.geometry)
        )
        # odom and the estimate serialised as they are built (ros.cdr): the in-process readers parse these
        # bytes (ros.parse's odometry_cdr), the recorder gets them
        self.odom_pub.publish(self.odometry_message(stamp_ns, self.filter, twist, cdr.odometry))
        if self.assignment is not None:
            self.assignment.record_twist(twist)
        # TF and the shadow filter's estimates: nobody in the robot subscribes, so serialised straight
        # from the numbers (ros.cdr, the bytes of the message objects: test_cdr)
        self.tf.send_serialised(cdr.planar_tf(stamp_ns, self.frame("odom"), self.frame("base_link"), self.filter.pose))
        self.estimate_pub.publish(self.estimate_message(stamp_ns, self.filter, cdr.odometry))
        if self.shadow is not None:
            plain_twist = twist_from_wheel_speeds(wheel_speeds, self.geometry)
            self.shadow_odom_pub.publish(self.odometry_message(stamp_ns, self.shadow, plain_twist, cdr.odometry))
            self.shadow_estimate_pub.publish(self.estimate_message(stamp_ns, self.shadow, cdr.odometry))

    def odometry_message(self, stamp, estimator: TargetTrackingEkf, twist, build=convert.odometry) -> Odometry | bytes:
        """``odom``: the pose in robot_i/odom, child robot_i/base_link, with this body twist (``build``:
        convert.odometry, an object stamped with a Time, or cdr.odometry, its bytes stamped in ns)."""
        return build(
            stamp, self.frame("odom"), self.frame("base_link"), estimator.pose, twist, estimator.pose_covariance
        )

    def estimate_message(self, stamp, estimator: TargetTrackingEkf, build=convert.odometry) -> Odometry | bytes:
        """``tracking/target_estimate``: the relative target and its velocity (child "" = none; ``build``
        as in odometry_message)."""
        if estimator.has_target:
            estimate, cov = estimator.target_in_robot_frame()
            position_cov = np.zeros((3, 3))
            position_cov[:2, :2] = cov[:2, :2]
            velocity_cov = np.zeros((3, 3))
            velocity_cov[:2, :2] = cov[2:, 2:]
            return build(
                stamp,
                self.frame("base_link"),
                self.frame("target"),
                [estimate[0], estimate[1], 0.0],
                [estimate[2], estimate[3], 0.0],
                position_cov,
                velocity_cov,
            )
        return build(stamp, self.frame("base_link"), NO_ESTIMATE, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0])


def main(args=None) -> int:
    return run_node(NekfEstimator, args)

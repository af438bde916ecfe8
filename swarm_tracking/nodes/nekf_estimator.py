"""nekf_estimator: the robot's own motion and the tracked target's position and velocity.

Paper §6, docs/algorithms.md E. Parameter ``filter``: ``nekf`` (default) runs the neural-network EKF
(core.nekf.NeuralEkf: f_true plus a small torch MLP whose weights are filter states, trained
online by the filter), ``ekf`` the plain EKF (core.ekf.TargetTrackingEkf) for comparison runs.
Both predict from the wheel encoders through the omni forward kinematics (f_true) and a
constant-velocity target, and update with the target's range and bearing from the observation
function. The target followed is the one the tracker follows: the largest 1/d^2 preference
(core.tracking.gravitational_preference); its class id is the filter's target identity.
torch is imported only when ``filter`` is ``nekf`` (docs/dependency-costs.md: ~1 s and ~210 MB per process).

Publishes ``odom`` (nav_msgs/Odometry, frame robot_i/odom, child robot_i/base_link, body
twist from the encoders, with the NEKF's learnt wheel correction), the same pose as the
TF ``robot_i/odom -> robot_i/base_link`` on ``tf`` (ros.tf, REP-105), and
``tracking/target_estimate`` (Odometry in robot_i/base_link: the target centre relative to the
robot, its velocity over the floor in base_link axes, with covariances; child_frame_id
``robot_i/target`` when there is an estimate, "" when there is none). The velocity is the
hybrid servo's eq. 2 feed-forward v_p_hat.

    ros2 run swarm_tracking nekf_estimator --ros-args -r __ns:=/robot_3
"""

from __future__ import annotations

import numpy as np
from geometry_msgs.msg import PoseArray
from nav_msgs.msg import Odometry
from sensor_msgs.msg import JointState

from swarm_tracking.core.ekf import EkfNoise, TargetTrackingEkf, range_bearing
from swarm_tracking.core.omni import OmniGeometry, twist_from_wheel_speeds
from swarm_tracking.core.tracking import gravitational_preference
from swarm_tracking.interfaces import OBSERVATION_TARGETS, ODOM, TARGET_ESTIMATE, WHEEL_STATE
from swarm_tracking.nodes import run_node
from swarm_tracking.ros import convert, parse
from swarm_tracking.ros.robot_node import RobotNode
from swarm_tracking.ros.tf import TfBroadcaster

FILTERS = ("nekf", "ekf")
NO_ESTIMATE = ""  # child_frame_id of a target estimate that does not exist


class NekfEstimator(RobotNode):
    #: the filter is built from its parameters at start-up: all read_only
    CHOICES = {**RobotNode.CHOICES, "filter": FILTERS}

    def __init__(self, **node_kwargs):
        super().__init__("nekf_estimator", **node_kwargs)
        p = self.params
        self.geometry = OmniGeometry(p.wheel_radius, p.wheel_distance)
        noise = EkfNoise(
            wheel_speed_std=p.wheel_speed_std,
            target_accel_std=p.target_accel_std,
            range_std=p.range_std,
            bearing_std=p.bearing_std,
        )
        if p.filter == "nekf":
            from swarm_tracking.core.nekf import NekfConfig, NeuralEkf  # imports torch

            config = NekfConfig(
                hidden=p.hidden,
                weight_noise=p.weight_noise,
                wheel_weight_std=p.wheel_weight_std,
                target_weight_std=p.target_weight_std,
                seed=p.network_seed,
            )
            self.filter = NeuralEkf(self.geometry, noise, config, reinit_after=p.lost_after)
        else:
            self.filter = TargetTrackingEkf(self.geometry, noise, reinit_after=p.lost_after)
        self.last_stamp_ns: int | None = None
        self.last_wheel_speeds = np.zeros(3)
        self.odom_pub = self.create_output(Odometry, ODOM)
        self.tf = TfBroadcaster(self)  # not in the chain: nobody inside the robot listens
        self.estimate_pub = self.create_output(Odometry, TARGET_ESTIMATE)
        self.join = self.make_join(["wheels", "targets"], self.on_tick, trigger="wheels")
        self.subscribe_input(JointState, WHEEL_STATE, parse.wheel_state, self.join, "wheels")
        self.subscribe_input(PoseArray, OBSERVATION_TARGETS, parse.points, self.join, "targets")

    def on_tick(self, stamp_ns: int, inputs: dict) -> None:
        wheel_speeds = inputs["wheels"][1] if inputs["wheels"] is not None else self.last_wheel_speeds
        if self.last_stamp_ns is not None and stamp_ns > self.last_stamp_ns:
            dt = (stamp_ns - self.last_stamp_ns) * 1e-9
            # encoders give instantaneous speeds: their mean over the interval is the better input
            self.filter.predict(0.5 * (wheel_speeds + self.last_wheel_speeds), dt)
        self.last_stamp_ns, self.last_wheel_speeds = stamp_ns, wheel_speeds
        targets = inputs["targets"]
        if targets is not None and len(targets):
            _, followed = gravitational_preference(targets[:, :2])
            if followed is not None:
                range_m, bearing = range_bearing(targets[followed, :2])
                self.filter.update_target(range_m, bearing, target_id=int(targets[followed, 2]))
        self.publish(stamp_ns, wheel_speeds)

    def publish(self, stamp_ns: int, wheel_speeds: np.ndarray) -> None:
        stamp = convert.stamp_from_ns(stamp_ns)
        corrected_twist = getattr(self.filter, "corrected_twist", None)
        twist = (
            corrected_twist(wheel_speeds) if corrected_twist else twist_from_wheel_speeds(wheel_speeds, self.geometry)
        )
        self.odom_pub.publish(
            convert.odometry(
                stamp, self.frame("odom"), self.frame("base_link"), self.filter.pose, twist, self.filter.pose_covariance
            )
        )
        self.tf.send([convert.planar_transform(stamp, self.frame("odom"), self.frame("base_link"), self.filter.pose)])
        if self.filter.has_target:
            estimate, cov = self.filter.target_in_robot_frame()
            position_cov = np.zeros((3, 3))
            position_cov[:2, :2] = cov[:2, :2]
            velocity_cov = np.zeros((3, 3))
            velocity_cov[:2, :2] = cov[2:, 2:]
            msg = convert.odometry(
                stamp,
                self.frame("base_link"),
                self.frame("target"),
                [estimate[0], estimate[1], 0.0],
                [estimate[2], estimate[3], 0.0],
                position_cov,
                velocity_cov,
            )
        else:
            msg = convert.odometry(stamp, self.frame("base_link"), NO_ESTIMATE, [0.0, 0.0, 0.0], [0.0, 0.0, 0.0])
        self.estimate_pub.publish(msg)


def main(args=None) -> int:
    return run_node(NekfEstimator, args)

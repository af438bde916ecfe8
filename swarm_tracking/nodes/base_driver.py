"""base_driver: cmd_vel -> wheel torques by omni inverse kinematics and per-wheel PID.

Paper §7-8, Table 1; docs/algorithms.md F; core.base_control (Table 1 gains with an explicit unit
scale and an inverse-dynamics feed-forward, argued there). ``cmd_vel`` (TwistStamped, stamped
with its tick by hybrid_servo; the pairing below does not rely on the stamp, so an unstamped
publisher works too): in lockstep each cmd_vel answers the one ``wheels/state`` not answered yet (world_sim publishes
the next tick only after this command, so there is at most one), and the command is stamped
with that state's stamp. The two arrive in either order: the state comes straight from
world_sim, the cmd_vel through the robot's whole chain, and under load the chain can win (then
the cmd_vel waits for its state; pairing it with the previous tick's state instead would stamp
the command with an old tick and stall the lockstep barrier for the whole timeout).
In realtime the PID runs on each wheels/state with the latest cmd_vel.

Publishes ``wheels/command`` (JointState: velocity = wheel speed setpoints, effort = torques).

    ros2 run swarm_tracking base_driver --ros-args -r __ns:=/robot_3
"""

from __future__ import annotations

import numpy as np
from geometry_msgs.msg import TwistStamped
from sensor_msgs.msg import JointState

from swarm_tracking.core.base_control import WheelPid, wheel_inertia_matrix, wheel_setpoints
from swarm_tracking.core.omni import OmniGeometry
from swarm_tracking.nodes import run_node
from swarm_tracking.ros import convert, parse
from swarm_tracking.ros.qos import RELIABLE
from swarm_tracking.ros.robot_node import DropInput, RobotNode


class BaseDriver(RobotNode):
    #: the PID and the omni geometry are built at start-up; these two are read on every command
    DYNAMIC_PARAMETERS = RobotNode.DYNAMIC_PARAMETERS | {"max_wheel_speed", "tick_rate"}
    #: The robot host creates the command publisher only once the robot's chain is connected.
    DEFERRED_ACTIVATION = True

    def __init__(self, activate_now: bool = True, **node_kwargs):
        super().__init__("base_driver", **node_kwargs)
        p = self.params
        self.geometry = OmniGeometry(p.wheel_radius, p.wheel_distance)
        self.pid = WheelPid(
            kp=p.kp,
            ki=p.ki,
            kd=p.kd,
            gain_scale=p.gain_scale,
            max_torque=p.max_torque,
            wheel_friction=p.wheel_friction,
            wheel_inertia=wheel_inertia_matrix(p.mass, p.inertia, self.geometry),
            geometry=self.geometry,
            feedforward=p.feedforward,
        )
        self.command_pub = None
        self.state: tuple[int, np.ndarray] | None = None  # (stamp_ns, wheel speeds) of the latest wheels/state
        self.last_command_stamp: int | None = None
        self.twist_waiting = False  # lockstep: a cmd_vel arrived before its tick's wheels/state
        self.twist = np.zeros(3)
        self.create_subscription(TwistStamped, "cmd_vel", self.on_cmd_vel, self.sensor_qos)
        self.create_subscription(JointState, "wheels/state", self.on_wheel_state, self.sensor_qos)
        if activate_now:
            self.activate()

    def activate(self) -> None:
        """Offer wheels/command: from now on world_sim waits for this robot (lockstep)."""
        if self.command_pub is None:
            self.command_pub = self.create_publisher(JointState, "wheels/command", RELIABLE)

    def on_wheel_state(self, msg: JointState) -> None:
        try:
            stamp_ns = self.check_stamp(msg.header.stamp)
            _, speeds = parse.wheel_state(msg)
        except DropInput as drop:
            self.drop(drop.kind, f"wheels/state: {drop.detail}")
            return
        self.state = (stamp_ns, speeds)
        if self.mode != "lockstep":
            self.command(stamp_ns, speeds)
        elif self.twist_waiting:  # this tick's cmd_vel came first
            self.twist_waiting = False
            self.command(stamp_ns, speeds)

    def on_cmd_vel(self, msg: TwistStamped) -> None:
        twist = convert.twist_from_stamped(msg)
        if not np.all(np.isfinite(twist)):
            self.drop("not_finite", "cmd_vel: NaN or inf; this tick stops the wheels")
            twist = np.zeros(3)
        self.twist = twist
        if self.mode != "lockstep":
            return
        if self.state is not None and (self.last_command_stamp is None or self.state[0] > self.last_command_stamp):
            self.command(*self.state)
        else:
            self.twist_waiting = True  # its wheels/state is still on the way

    def command(self, stamp_ns: int, speeds: np.ndarray) -> None:
        setpoints = wheel_setpoints(self.twist, self.geometry, self.params.max_wheel_speed)
        dt = (stamp_ns - self.last_command_stamp) * 1e-9 if self.last_command_stamp is not None else 0.0
        if not dt > 0:
            dt = 1.0 / self.params.tick_rate
        torques = self.pid.step(setpoints, speeds, dt)
        self.last_command_stamp = stamp_ns
        if self.command_pub is not None:
            self.command_pub.publish(
                convert.joint_state(convert.stamp_from_ns(stamp_ns), velocity=setpoints, effort=torques)
            )
        self.ticks += 1
        if self.ticks % self.DIAGNOSTICS_EVERY == 0:
            self.publish_diagnostics(stamp_ns)


def main(args=None) -> int:
    return run_node(BaseDriver, args)

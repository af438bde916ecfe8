"""base_driver: cmd_vel -> wheel torques by omni inverse kinematics and per-wheel PID.

Paper §7-8, Table 1; docs/algorithms.md F; core.base_control (Table 1 gains with an explicit unit
scale and an inverse-dynamics feed-forward, argued there).

Lockstep: each tick's ``wheels/state`` is answered by exactly one command, computed with that
tick's ``cmd_vel`` and stamped with that state's stamp. The two arrive in either order (the state
comes straight from world_sim, the cmd_vel through the robot's whole chain). ``cmd_vel``
(TwistStamped) is stamped with its tick by hybrid_servo and joined to the state of that stamp.
A cmd_vel with a zero stamp (an unstamped publisher) answers the *oldest* state not answered
yet: world_sim sends tick k+1 only after tick k's command, or after giving up on it
(lockstep_timeout), so the unanswered states are this tick's and, after a timeout, the ticks it
gave up on, which the chain answers in order. (Pairing each cmd_vel with the newest state, as
before, put a robot that had missed the barrier once one tick behind for the rest of the run:
every later command used the previous tick's cmd_vel.)
In realtime the PID runs on each wheels/state with the latest cmd_vel.

Publishes ``wheels/command`` (JointState: velocity = wheel speed setpoints, effort = torques).

    ros2 run swarm_tracking base_driver --ros-args -r __ns:=/robot_3
"""

from __future__ import annotations

from collections import deque

import numpy as np
from geometry_msgs.msg import TwistStamped
from sensor_msgs.msg import JointState

from swarm_tracking.core.base_control import WheelPid, wheel_inertia_matrix, wheel_setpoints
from swarm_tracking.core.omni import OmniGeometry
from swarm_tracking.interfaces import CMD_VEL, WHEEL_COMMAND, WHEEL_STATE
from swarm_tracking.nodes import run_node
from swarm_tracking.ros import cdr, convert, intra, parse
from swarm_tracking.ros.qos import RELIABLE, known_nodes
from swarm_tracking.ros.robot_node import DropInput, RobotNode, check_frame


def wheel_pid(p) -> WheelPid:
    """The driver's wheel PID (its omni geometry in ``.geometry``) from the node's parameters p."""
    geometry = OmniGeometry(p.wheel_radius, p.wheel_distance)
    return WheelPid(
        kp=p.kp,
        ki=p.ki,
        kd=p.kd,
        gain_scale=p.gain_scale,
        max_torque=p.max_torque,
        wheel_friction=p.wheel_friction,
        wheel_inertia=wheel_inertia_matrix(p.mass, p.inertia, geometry),
        geometry=geometry,
        feedforward=p.feedforward,
    )


class BaseDriver(RobotNode):
    #: the PID and the omni geometry are built at start-up; these two are read on every command
    DYNAMIC_PARAMETERS = RobotNode.DYNAMIC_PARAMETERS | {"max_wheel_speed", "tick_rate"}
    #: The robot host creates the command publisher only once the robot's chain is connected.
    DEFERRED_ACTIVATION = True

    def __init__(self, activate_now: bool = True, **node_kwargs):
        super().__init__("base_driver", **node_kwargs)
        self.pid = wheel_pid(self.params)
        self.geometry = self.pid.geometry
        self.command_pub = None
        self.last_command_stamp: int | None = None
        self.last_state_stamp: int | None = None  # of the latest wheels/state taken
        self.last_speeds: np.ndarray | None = None  # its wheel speeds (the last good ones)
        # lockstep: wheels/state not answered yet (stamp -> speeds, oldest first), and cmd_vels
        # waiting for their state: stamped ones by stamp, unstamped ones in order of arrival
        self.unanswered: dict[int, np.ndarray] = {}
        self.stamped_twists: dict[int, np.ndarray] = {}
        self.plain_twists: deque[np.ndarray] = deque(maxlen=self.MAX_UNANSWERED)
        self.twist = np.zeros(3)
        self.create_subscription(TwistStamped, CMD_VEL, self.on_cmd_vel, self.sensor_qos)
        # world_sim's wheel state serialised, one take shared with nekf_estimator (raw_parse there)
        state = self.create_subscription(JointState, WHEEL_STATE, self.on_wheel_state, self.sensor_qos, raw=True)
        state.shared_raw_take = True
        if activate_now:
            self.activate()

    MAX_UNANSWERED = 64

    def activate(self) -> None:
        """Offer wheels/command: from now on world_sim waits for this robot (lockstep)."""
        if self.command_pub is None:
            # through ros.intra (no in-process receiver): inside a spin its DDS write is deferred to the
            # spin's end and written first there, with the recorder's copies after it in one burst
            # (LeanExecutor.flush_publishes; issue 9: measured, below)
            self.command_pub = intra.create_publisher(self, JointState, WHEEL_COMMAND, RELIABLE)
            self.command_pub.flush_first = True

    def world_reader_known(self) -> bool:
        """This process's graph shows the world's reader of wheels/command: a reader in a node that
        also writes this robot's wheels/state (world_sim, or swarm_replay --lockstep; not a recorder).

        A writer created from then on matches that reader at once. Created earlier, it matches
        only when the world's announcement of the reader arrives, which can be after the world
        has matched the writer, counted the robot ready and sent it a tick: the command written
        then is lost (the robot added at 5 s missed tick 100 so, a lockstep_timeout stall, in a
        clean-clone CI run of 5a5d2b5). So the robot host activates base_driver only once this holds."""
        world = known_nodes(self.get_publishers_info_by_topic(self.resolve_topic_name(WHEEL_STATE)))
        return bool(world & known_nodes(self.get_subscriptions_info_by_topic(self.resolve_topic_name(WHEEL_COMMAND))))

    def chain_outputs(self) -> list:
        """Also wheels/command, once offered: a command written before it has matched world_sim's
        reader is lost, and the world waits a lockstep_timeout for it."""
        chain = super().chain_outputs()
        return chain if self.command_pub is None else [*chain, self.command_pub]

    def on_wheel_state(self, data: bytes) -> None:
        """A serialised wheels/state (ros.parse.wheel_state_cdr reads it)."""
        try:
            body = cdr.body(data)
            stamp_ns, _, pos = cdr.read_header(body)
        except ValueError as err:
            self.drop("malformed", f"wheels/state: {err}")
            return
        try:
            self.check_stamp_ns(stamp_ns)
            if self.last_state_stamp is not None and stamp_ns <= self.last_state_stamp:
                raise DropInput("past", f"stamp {stamp_ns * 1e-9:.3f} s is not after the last state's")
        except DropInput as drop:
            self.drop(drop.kind, f"wheels/state: {drop.detail}")
            return
        try:
            _, speeds = parse.wheel_state_cdr(data, body, pos)
        except DropInput as drop:
            self.drop(drop.kind, f"wheels/state: {drop.detail}")
            if self.mode != "lockstep" or self.last_speeds is None:
                return
            speeds = self.last_speeds  # lockstep: the tick is still answered, from the last good speeds
        self.last_state_stamp, self.last_speeds = stamp_ns, speeds
        if self.mode != "lockstep":
            self.command(stamp_ns, speeds)
            return
        if self.last_command_stamp is not None and stamp_ns <= self.last_command_stamp:
            return  # a repeat of a tick already answered
        self.unanswered[stamp_ns] = speeds
        while len(self.unanswered) > self.MAX_UNANSWERED:
            del self.unanswered[next(iter(self.unanswered))]
        self._answer()

    def on_cmd_vel(self, msg: TwistStamped) -> None:
        twist = convert.twist_from_stamped(msg)
        stamp = convert.ns_from_stamp(msg.header.stamp)  # 0: an unstamped publisher (a teleop tool)
        frame = msg.header.frame_id
        try:
            if stamp:
                self.check_stamp(msg.header.stamp)
            if stamp and self.last_command_stamp is not None and stamp <= self.last_command_stamp:
                raise DropInput("past", f"stamp {stamp * 1e-9:.3f} s of a tick already answered")
        except DropInput as drop:
            self.drop(drop.kind, f"cmd_vel: {drop.detail}")
            return
        try:
            if frame:  # empty: a teleop tool's, taken as base_link
                check_frame("cmd_vel", frame)
        except DropInput as drop:
            self.drop(drop.kind, f"cmd_vel: {drop.detail}; this tick stops the wheels")
            twist = np.zeros(3)
        if not np.all(np.isfinite(twist)):
            self.drop("not_finite", "cmd_vel: NaN or inf; this tick stops the wheels")
            twist = np.zeros(3)
        self.twist = twist
        if self.mode != "lockstep":
            return
        if stamp == 0:  # unstamped (tick 0 pairs the same either way: it is the oldest state then)
            self.plain_twists.append(twist)
        else:
            self.stamped_twists[stamp] = twist
            while len(self.stamped_twists) > self.MAX_UNANSWERED:
                del self.stamped_twists[min(self.stamped_twists)]
        self._answer()

    def _answer(self) -> None:
        """Lockstep: command each state whose cmd_vel is in, oldest first; states older than the
        one answered are ticks world_sim gave up on (it kept the robot's previous command)."""
        while self.unanswered:
            matches = [s for s in self.stamped_twists if s in self.unanswered]
            if matches:
                stamp = min(matches)
                twist = self.stamped_twists.pop(stamp)
            elif self.plain_twists:
                stamp = next(iter(self.unanswered))
                twist = self.plain_twists.popleft()
            else:
                return
            for old in [s for s in self.unanswered if s < stamp]:
                del self.unanswered[old]
            for old in [s for s in self.stamped_twists if s < stamp]:
                del self.stamped_twists[old]
            self.twist = twist
            self.command(stamp, self.unanswered.pop(stamp))

    def command(self, stamp_ns: int, speeds: np.ndarray) -> None:
        setpoints = wheel_setpoints(self.twist, self.geometry, self.params.max_wheel_speed)
        dt = (stamp_ns - self.last_command_stamp) * 1e-9 if self.last_command_stamp is not None else 0.0
        if not dt > 0:
            dt = 1.0 / self.params.tick_rate
        torques = self.pid.step(setpoints, speeds, dt)
        self.last_command_stamp = stamp_ns
        if self.command_pub is not None:  # serialised by ros.cdr (the bytes of convert.joint_state, test_cdr):
            # rclpy's conversion of a JointState object cost ~20 us more per command
            self.command_pub.publish(cdr.joint_state(stamp_ns, convert.WHEEL_NAMES, None, setpoints, torques))
        self.ticks += 1
        if self.ticks % self.DIAGNOSTICS_EVERY == 0:
            self.publish_diagnostics(stamp_ns)


def main(args=None) -> int:
    return run_node(BaseDriver, args)

"""world_sim: the simulated world as a ROS 2 node (docs/architecture.md §2, §4, §6).

Owns time (/clock), integrates the physics of core.world, publishes every robot's sensors into
its namespace and the ground truth for evaluation, and takes every robot's wheel torques.

Lockstep (default): at tick k it publishes /clock and all sensors stamped t_k, waits until every
live robot (one whose ``wheels/command`` has a publisher) sent a command stamped t_k, bounded by
``lockstep_timeout`` wall seconds; a robot that misses it is counted late and dead (zero torque,
not waited for again until it answers again: core.lockstep). Then the physics advances to
t_k+1. Realtime: ticks paced to wall time x real_time_factor, the latest command of each robot
is used.

    ros2 run swarm_tracking world_sim --ros-args -p scenario:=default -p robots.count:=3

Started alone (the ``ros2 run`` workflow) it waits up to ``startup_timeout`` wall seconds for
``wait_for_robots`` robots (0, the default: all ``robots.count``) before its first tick, so the
robots can be started in other terminals:

    ros2 run swarm_tracking robot --namespace /robot_0      # or the eight nodes with -r __ns:=/robot_0

Every parameter is read_only: the world is built from them at start-up.

Faults (the scenario's ``faults``, core.scenario.faults; docs/architecture.md "Faults") are
applied at the start of each tick, before its sensors are published: from a kill's tick the
barrier no longer waits for that robot and the world applies no torque to it; an add's tick is
held (``/clock`` of that tick published first, so a launcher can start the robot) until the new
robot is connected, bounded by ``startup_timeout``. The summary lists every fault with the tick
it took effect (``applied_tick``) and every dead robot with its simulated time of death.
"""

from __future__ import annotations

import difflib
import json
import struct
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseArray
from rclpy.duration import Duration
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from rclpy.serialization import serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import CameraInfo, Image, JointState, LaserScan
from std_msgs.msg import Empty
from visualization_msgs.msg import MarkerArray

from swarm_tracking import localhost_discovery_default
from swarm_tracking.core.lockstep import LockstepBarrier
from swarm_tracking.core.run_summary import (
    GroundTruthDigest,
    MinClearance,
    format_summary,
    robot_entry,
    target_entry,
)
from swarm_tracking.core.scenario import (
    PARAMETER_RANGES,
    Scenario,
    ScenarioError,
    flat_parameters,
    key_descriptions,
    load_scenario,
    resolve_scenario_path,
)
from swarm_tracking.core.world import World
from swarm_tracking.interfaces import CAMERA_IMAGE, CAMERA_INFO, IR_SWEEP, WHEEL_COMMAND, WHEEL_STATE, WORLD_SIM_NODE
from swarm_tracking.ros import cdr, convert
from swarm_tracking.ros.links import CONNECTION_PERIOD, MatchedReaders, connection_status
from swarm_tracking.ros.markers import world_markers_cdr
from swarm_tracking.ros.params import declare_all, descriptor
from swarm_tracking.ros.qos import RELIABLE, known_endpoints, reaches_every_reader, sensor_qos
from swarm_tracking.ros.runtime import STOP_ERRORS, is_stop, make_executor

#: world_sim's own parameters (besides the scenario keys): name -> (default, description)
OWN_PARAMETERS = {
    "scenario": ("default", "scenario name in config/ or path to a scenario YAML"),
    "markers_period": (0.1, "sim seconds between /world/markers"),
    "summary_path": ("", "write the end-of-run summary as JSON here ('' = no file)"),
    "print_summary": (True, "print the end-of-run summary table on stdout"),
    "start_gate": (
        "",
        "topic (std_msgs/Empty, transient local) to wait for before the first tick ('' = none); "
        "swarm_launch opens it once robots and recorder are connected",
    ),
}
OWN_RANGES = {"markers_period": (0.0, 60.0)}


class StartGateTimeout(RuntimeError):
    """The start gate stayed closed for startup_timeout seconds."""


def robot_namespace(index: int) -> str:
    return f"robot_{index}"


@dataclass
class CommandSlot:
    """The last wheel command of one robot and how its stream has behaved."""

    torques: np.ndarray = field(default_factory=lambda: np.zeros(3))
    stamp_ns: int = -1
    #: stamp of the last message, a dropped one included (the robot is alive, lockstep barrier)
    heard_ns: int = -1
    received: int = 0
    dropped: dict = field(default_factory=dict)


class WorldSim(Node):
    def __init__(self, **node_kwargs):
        super().__init__(WORLD_SIM_NODE.lstrip("/"), **node_kwargs)
        self.scenario = self._load_scenario_from_parameters()
        self.world = World.from_scenario(self.scenario)
        sc = self.scenario
        self.mode = sc.mode
        self.dt_ns = int(round(1e9 / sc.tick_rate))
        self.dt = self.dt_ns * 1e-9
        self.tick_count = sc.tick_count
        self.substeps = int(sc.physics_substeps)
        self.time_ns = 0
        self.ticks_done = 0
        self.markers_every = max(1, int(round(self.get_parameter("markers_period").value / self.dt)))
        self.diagnostics_every = max(1, int(round(1.0 / self.dt)))
        self.summary_path = self.get_parameter("summary_path").value
        self.print_summary = self.get_parameter("print_summary").value
        self.min_clearance = MinClearance()
        self.wall_start = time.monotonic()
        self.wall_run_start = self.wall_start
        self.cpu_run_start = time.process_time()
        # sha256 of the ground-truth stream (robot poses then target poses of every tick, float64
        # bytes): a lockstep run is a pure function of scenario and seed, so this proves it
        self.ground_truth_hash = GroundTruthDigest()

        qos = sensor_qos(self.mode)
        self.clock_pub = self.create_publisher(Clock, "/clock", RELIABLE)
        self.robots_pub = self.create_publisher(PoseArray, "/world/robots", RELIABLE)
        self.targets_pub = self.create_publisher(PoseArray, "/world/targets", RELIABLE)
        self.markers_pub = self.create_publisher(MarkerArray, "/world/markers", RELIABLE)
        self.diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", RELIABLE)
        self.sweep_pubs, self.image_pubs, self.info_pubs, self.wheel_pubs = [], [], [], []
        # robots added mid-run (add faults) get their topics from the start, as the others
        self.max_robots = self.world.robot_count + (len(self.world.faults.adds()) if self.world.faults else 0)
        self.commands = [CommandSlot() for _ in range(self.max_robots)]
        self.barrier = LockstepBarrier(self.max_robots, sc.lockstep_timeout)
        self.fault_applied_tick: list[int | None] = [None] * len(sc.faults)
        self.command_topics = []
        self.command_subs = []
        self._warned: set[str] = set()
        for i in range(self.max_robots):
            ns = f"/{robot_namespace(i)}"
            self.sweep_pubs.append(self.create_publisher(LaserScan, f"{ns}/{IR_SWEEP}", qos))
            self.image_pubs.append(self.create_publisher(Image, f"{ns}/{CAMERA_IMAGE}", qos))
            self.info_pubs.append(self.create_publisher(CameraInfo, f"{ns}/{CAMERA_INFO}", qos))
            self.wheel_pubs.append(self.create_publisher(JointState, f"{ns}/{WHEEL_STATE}", qos))
            self.command_topics.append(f"{ns}/{WHEEL_COMMAND}")
            self.command_subs.append(
                self.create_subscription(  # raw: parsed by ros.cdr, no message object per command
                    JointState, f"{ns}/{WHEEL_COMMAND}", lambda data, i=i: self._on_command(i, data), RELIABLE, raw=True
                )
            )
        # each sensor's fixed fields serialised once (ros.cdr writers): a tick's message is a join
        sc_ir, camera = sc.ir, self.world.camera
        self._sweep_cdr = [
            cdr.LaserScanWriter(f"{robot_namespace(i)}/ir_link", sc_ir.cells, sc_ir.d_min, sc_ir.d_max, self.dt)
            for i in range(self.max_robots)
        ]
        self._image_cdr = [
            cdr.ImageWriter(f"{robot_namespace(i)}/camera_optical_frame", camera.height, camera.width)
            for i in range(self.max_robots)
        ]
        self._wheel_cdr = cdr.JointStateWriter(convert.WHEEL_NAMES)
        self._camera_infos = [  # serialised once, restamped on every tick (ros.cdr.restamp)
            serialize_message(
                convert.camera_info(
                    self.world.camera, convert.stamp_from_ns(0), f"{robot_namespace(i)}/camera_optical_frame"
                )
            )
            for i in range(self.max_robots)
        ]
        self.executor_ = make_executor(context=self.context)
        self._next_connection_report = 0.0
        self._matched_readers = MatchedReaders(self)
        self.executor_.add_node(self)
        self.get_logger().info(
            f"scenario {sc.name!r} from {sc.source}: {self.world.robot_count} robots, "
            f"{len(sc.targets)} targets, "
            f"{sc.duration} s at {sc.tick_rate} Hz, {self.mode}"
        )

    # ------------------------------------------------------------------ parameters
    def _load_scenario_from_parameters(self) -> Scenario:
        for name, (value, description) in OWN_PARAMETERS.items():
            self.declare_parameter(name, value, descriptor(name, description, OWN_RANGES.get(name), read_only=True))
        path = resolve_scenario_path(self.get_parameter("scenario").value)
        file_scenario = load_scenario(path)
        defaults = flat_parameters(file_scenario)
        defaults["targets.count"] = len(file_scenario.targets)
        descriptions = key_descriptions()
        descriptions["targets.count"] = "number of targets: the scenario's first M, or more added at random (seeded)"
        # dynamic typing: `-p duration:=20` (an integer) must work for a float key; the scenario
        # validator checks types and ranges with messages that name the key.
        values = declare_all(self, defaults, descriptions, PARAMETER_RANGES, dynamic=True, changeable=())
        unknown = sorted(k for k in self._parameter_overrides if not self.has_parameter(k))
        if unknown:  # rclpy ignores an override of an undeclared parameter: a typo would go unnoticed
            close = difflib.get_close_matches(unknown[0], list(defaults), n=1)
            hint = f" (did you mean {close[0]!r}?)" if close else ""
            raise ScenarioError("--ros-args", unknown[0], "unknown key" + hint)
        overrides = {k: v for k, v in values.items() if v != defaults[k] or type(v) is not type(defaults[k])}
        return load_scenario(path, overrides) if overrides else file_scenario

    # ------------------------------------------------------------------ commands in
    def _drop(self, index: int, kind: str, detail: str) -> None:
        slot = self.commands[index]
        slot.dropped[kind] = slot.dropped.get(kind, 0) + 1
        if kind not in self._warned:  # once per kind, not per message
            self._warned.add(kind)
            self.get_logger().warning(
                f"dropping wheel command of {robot_namespace(index)}: {detail} (counted; logged once per kind)"
            )

    def _on_command(self, index: int, data: bytes | JointState) -> None:
        """A robot's wheel command: serialised, as the subscription takes it (ros.cdr.joint_state_effort
        reads its stamp and efforts: deserialising a JointState object cost ~50-100 us per command,
        7 a tick), or a JointState object (a caller in this process)."""
        if isinstance(data, JointState):
            heard = convert.ns_from_stamp(data.header.stamp)
            effort = np.frombuffer(memoryview(data.effort), dtype=np.float64) if len(data.effort) else np.zeros(0)
        else:
            try:
                heard, _, effort = cdr.joint_state_effort(data)
            except (ValueError, struct.error, UnicodeDecodeError) as bad:
                self._drop(index, "malformed", f"not a JointState: {bad}")
                return
        slot = self.commands[index]
        if heard <= self.time_ns:
            slot.heard_ns = max(slot.heard_ns, heard)
        if effort.shape != (3,):
            self._drop(index, "wrong_length", f"effort has {len(effort)} values, expected 3")
            return
        if not np.all(np.isfinite(effort)):
            self._drop(index, "not_finite", "effort contains NaN or inf")
            return
        stamp = heard
        if self.mode == "lockstep" and stamp > self.time_ns:
            self._drop(
                index, "future", f"stamp {stamp * 1e-9:.3f} s is ahead of the world ({self.time_ns * 1e-9:.3f} s)"
            )
            return
        slot = self.commands[index]
        if stamp < slot.stamp_ns:  # out of order: never replace a newer command by an older one
            self._drop(index, "past", f"stamp {stamp * 1e-9:.3f} s is older than the last ({slot.stamp_ns * 1e-9:.3f})")
            return
        slot.torques = effort.copy()
        slot.stamp_ns = stamp
        slot.received += 1

    def live_robots(self) -> list[int]:
        """Robots whose command publisher is matched to our subscription (the subscription's own
        count: a graph query per robot per tick cost ~5 % of world_sim's time at 12 robots)."""
        n = self.world.robot_count  # a robot an add fault has not brought in yet is not in the world
        return [i for i, sub in enumerate(self.command_subs[:n]) if sub.get_publisher_count() > 0]

    # ------------------------------------------------------------------ outputs
    def publish_tick(self) -> None:
        """Every robot's sensors of this tick, /clock and the ground truth. They are published as
        serialised CDR built from numpy (ros.cdr: the bytes rclpy would write, without building
        message objects; nothing in this process receives them)."""
        now = self.time_ns
        stamp = convert.stamp_from_ns(now)
        # sensed before /clock goes out: the robots, woken by /clock, find their sensors of the tick
        # right behind it rather than a render later (fewer wake-ups per robot and tick, issue 9)
        frame = self.world.sense()
        self.clock_pub.publish(cdr.clock(now))
        wheels = self._wheel_cdr
        for i in range(self.world.robot_count):
            self.sweep_pubs[i].publish(self._sweep_cdr[i](frame.ir_ranges[i], now))
            self.image_pubs[i].publish(self._image_cdr[i](frame.images[i], now))
            self.info_pubs[i].publish(cdr.restamp(self._camera_infos[i], now))  # constant but for its stamp
            self.wheel_pubs[i].publish(
                wheels(now, frame.wheel_positions[i], frame.wheel_speeds[i], frame.wheel_efforts[i])
            )
        self.publish_ground_truth(stamp)
        if self.ticks_done % self.markers_every == 0:
            self.markers_pub.publish(self.markers(now))
        if self.ticks_done % self.diagnostics_every == 0:
            self.diag_pub.publish(self.diagnostics(stamp))

    def publish_ground_truth(self, stamp) -> None:
        robots = self.world.poses()
        target_xy, target_v = self.world.targets_at()
        yaw = np.arctan2(target_v[:, 1], target_v[:, 0]) if len(target_v) else np.zeros(0)
        targets = np.column_stack([target_xy, yaw]) if len(yaw) else np.zeros((0, 3))
        self.ground_truth_hash.update(robots, targets)
        stamp_ns = convert.ns_from_stamp(stamp)
        self.robots_pub.publish(cdr.pose_array(robots, stamp_ns, "world"))
        self.targets_pub.publish(cdr.pose_array(targets, stamp_ns, "world"))

    def markers(self, stamp_ns: int) -> bytes:
        """Arena, robots (with heading) and targets for Foxglove/RViz, frame `world` (a serialised MarkerArray)."""
        target_xy, _ = self.world.targets_at()
        return world_markers_cdr(
            stamp_ns,
            self.world.arena_size,
            self.world.poses(),
            self.scenario.robot.radius,
            self.scenario.robot.height,
            [robot_namespace(i) for i in range(self.world.robot_count)],
            target_xy,
            self.world.target_radius,
            self.world.target_rgb,
        )

    def diagnostics(self, stamp) -> DiagnosticArray:
        arr = DiagnosticArray()
        arr.header.stamp = stamp
        wall = time.monotonic() - self.wall_run_start
        rtf = (self.time_ns * 1e-9) / wall if wall > 0 else 0.0
        world = DiagnosticStatus(
            name="world_sim", hardware_id="world_sim", level=DiagnosticStatus.OK, message=self.mode
        )
        world.values = [
            KeyValue(key="tick", value=str(self.ticks_done)),
            KeyValue(key="sim_time", value=f"{self.time_ns * 1e-9:.3f}"),
            KeyValue(key="real_time_factor", value=f"{rtf:.3f}"),
        ]
        arr.status.append(world)
        for i, slot in enumerate(self.commands[: self.world.robot_count]):
            late = self.barrier.late_ticks[i] > 0 or bool(slot.dropped)
            status = DiagnosticStatus(
                name=f"world_sim: {robot_namespace(i)}",
                hardware_id=robot_namespace(i).strip("/"),  # as the robot nodes name themselves
                level=DiagnosticStatus.WARN if late else DiagnosticStatus.OK,
                message="late or dropped commands" if late else "ok",
            )
            status.values = [
                KeyValue(key="late_ticks", value=str(self.barrier.late_ticks[i])),
                KeyValue(key="commands", value=str(slot.received)),
                KeyValue(key="contacts", value=str(int(self.world.contacts.total[i]))),
                KeyValue(key="dropped", value=json.dumps(slot.dropped)),
            ]
            arr.status.append(status)
        return arr

    def connection_report(self) -> DiagnosticArray:
        """world_sim's connection report (ros.links), sent before tick 0 while a start gate is set: the
        robots' commands it reads, and per output the reader nodes each writer has matched. A
        reader matches its side first, so a recorder that said ready could still miss the first
        ticks of a writer that had not matched it yet (10 ticks of ``/world/robots``:
        test_faults_launch, 1 clean-clone CI run of 2, 2026-12-24); swarm_launch opens the start
        gate only once every reader it knows of shows here (launcher.connection)."""
        publishers = [self.clock_pub, self.robots_pub, self.targets_pub, self.markers_pub, self.diag_pub]
        publishers += [*self.sweep_pubs, *self.image_pubs, *self.info_pubs, *self.wheel_pubs]
        outputs = {pub.topic_name: self._matched_readers(pub) or [] for pub in publishers}
        n = self.world.robot_count  # a robot an add fault brings in later has no command publisher yet
        waiting = [sub.topic_name for sub in self.command_subs[:n] if sub.get_publisher_count() == 0]
        status = connection_status(WORLD_SIM_NODE, "world_sim", waiting, self.command_topics, outputs)
        arr = DiagnosticArray(status=[status])
        arr.header.stamp = convert.stamp_from_ns(self.time_ns)
        return arr

    def _spin_reporting(self, timeout_sec: float) -> None:
        """One spin before tick 0, with the connection report every ``CONNECTION_PERIOD`` s."""
        now = time.monotonic()
        if now >= self._next_connection_report:
            self._next_connection_report = now + CONNECTION_PERIOD
            self.diag_pub.publish(self.connection_report())
        self.executor_.spin_once(timeout_sec=timeout_sec)

    # ------------------------------------------------------------------ the loop
    def wait_for_robots(self) -> None:
        """Lockstep must not tick before the robots are matched (docs/dependency-costs.md: discovery 0.05-2.6 s)."""
        wanted = int(self.scenario.wait_for_robots)
        expected = self.world.robot_count if wanted == 0 else min(wanted, self.world.robot_count)
        if expected == 0:
            return
        gated = bool(self.get_parameter("start_gate").value)
        deadline = time.monotonic() + self.scenario.startup_timeout
        while time.monotonic() < deadline:
            if sum(self.robot_ready(i) for i in range(self.world.robot_count)) >= expected:
                self.get_logger().info(f"{expected} robots connected; starting")
                return
            if gated:  # the launcher checks the report meanwhile: its wait and this one overlap
                self._spin_reporting(0.05)
            else:
                self.executor_.spin_once(timeout_sec=0.05)
        self.get_logger().warning(
            f"only {sum(self.robot_ready(i) for i in range(self.world.robot_count))} of {expected} robots connected "
            f"after {self.scenario.startup_timeout} s; starting anyway"
        )

    def robot_ready(self, i: int) -> bool:
        """Robot i's command publisher exists and /clock and each of its sensor topics reach it.

        /clock too: a robot added mid-run (an ``add`` fault) whose nodes had not yet matched /clock
        when the add's tick went out read its sensors, stamped t > 0, as ahead of their clock (0 s),
        dropped them and never answered: a lockstep_timeout stall, a late tick and another ground
        truth (test_faults_launch in 2 of 3 CI runs on 2026-12-23's hosts; robots at tick 0 are not
        affected, their stamps are the clock's 0)."""

        def reaches(pub, i: int) -> bool:
            # Lockstep: a count > 0 is not enough, the recorder subscribes every sensor topic too,
            # and a reader the writer has not matched yet misses tick 0 (volatile), so the robot
            # never answers it (a lockstep_timeout stall and a late tick). Wait until a reader in
            # the namespace of the robot's command publisher is in the graph and the writer has
            # matched every reader it knows of (ros.qos.reaches_every_reader).
            if self.mode != "lockstep":
                return pub.get_subscription_count() > 0  # realtime may lose a tick anyway
            # (endpoints whose node the graph does not know yet share one "unknown" namespace: left out)
            robot_ns = {
                p.node_namespace for p in known_endpoints(self.get_publishers_info_by_topic(self.command_topics[i]))
            }
            readers = self.get_subscriptions_info_by_topic(pub.topic_name)
            return any(r.node_namespace in robot_ns for r in readers) and reaches_every_reader(self, pub)

        # the command's other end, base_driver's writer matching this reader, is the robot's to
        # check: the robot host creates that writer only once its graph shows this reader
        # (BaseDriver.world_reader_known), and swarm_launch checks the nodes' reports of it
        return (
            self.command_subs[i].get_publisher_count() > 0
            and reaches(self.clock_pub, i)
            and all(reaches(pubs[i], i) for pubs in (self.sweep_pubs, self.wheel_pubs, self.image_pubs, self.info_pubs))
        )

    # ------------------------------------------------------------------ faults
    def apply_faults(self) -> None:
        """The faults of this tick (core.world.World.begin_tick): an added robot is waited for
        first (the tick is held, deterministic), a kill stops the barrier waiting at once."""
        tick = self.ticks_done
        adding = self.world.pending_adds(tick)
        if adding:
            # the launcher starts the new robot when /clock reaches its time: say it before holding
            self.clock_pub.publish(Clock(clock=convert.stamp_from_ns(self.time_ns)))
            deadline = time.monotonic() + self.scenario.startup_timeout
            while not all(self.robot_ready(i) for i in adding) and time.monotonic() < deadline:
                if not rclpy.ok(context=self.context):
                    return
                self.executor_.spin_once(timeout_sec=0.05)
            missing = [robot_namespace(i) for i in adding if not self.robot_ready(i)]
            if missing:
                self.get_logger().warning(
                    f"added {', '.join(missing)} not connected after {self.scenario.startup_timeout} s; adding anyway"
                )
            # the new robot's clock must read this tick before its sensors arrive: it missed the /clock
            # above (it did not exist yet) and, still at 0 s, dropped the tick's sensors as ahead of its
            # clock, so it never answered the tick (a lockstep_timeout stall and a late tick; test_faults_launch,
            # 2 of 3 CI runs on 2026-12-23's hosts). So /clock again, acknowledged by every reliable reader
            # first. rclpy's TimeSource reads /clock best effort, which no acknowledgement covers (a CI run
            # lost it so under load): the robot's nodes also take inputs before their first /clock
            # (RobotNode.check_stamp_ns).
            self.clock_pub.publish(Clock(clock=convert.stamp_from_ns(self.time_ns)))
            self.clock_pub.wait_for_all_acked(Duration(seconds=self.scenario.startup_timeout))
        started = self.world.begin_tick(tick)
        for index in started:
            fault = self.scenario.faults[index]
            self.fault_applied_tick[index] = tick
            if fault.kind == "kill":
                for r in fault.robot_indices:
                    self.barrier.kill(r, self.time_ns)
            self.get_logger().info(
                f"tick {tick} (t = {self.time_ns * 1e-9:.2f} s): fault {fault.kind} of "
                f"{', '.join(map(str, fault.robots))}" + ("" if fault.value is None else f" value {fault.value:g}")
            )

    def dead_robots(self) -> dict[str, float]:
        """Dead robots (killed, or given up on by the barrier) -> simulated time of death (s)."""
        return {robot_namespace(i): t_ns * 1e-9 for i, t_ns in sorted(self.barrier.dead.items())}

    def wait_for_start_gate(self) -> bool:
        """Hold tick 0 until someone (swarm_launch) says every process is connected: the world
        alone cannot know that a recorder or a node-per-process robot chain is matched."""
        topic = self.get_parameter("start_gate").value
        if not topic:
            return True
        opened = []
        gate_qos = QoSProfile(
            depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL
        )
        sub = self.create_subscription(Empty, topic, lambda _msg: opened.append(True), gate_qos)
        deadline = time.monotonic() + self.scenario.startup_timeout
        while not opened and time.monotonic() < deadline and rclpy.ok(context=self.context):
            self._spin_reporting(0.05)
        self.destroy_subscription(sub)
        if not opened:
            self.get_logger().error(f"start gate {topic} not opened within {self.scenario.startup_timeout} s")
        return bool(opened)

    def _await_commands(self) -> None:
        """The lockstep barrier (core.lockstep): spin until every live robot answered this tick or its time is up."""
        self.barrier.open(self.time_ns, self.live_robots(), time.monotonic())
        while True:
            step = self.barrier.poll(
                [slot.stamp_ns for slot in self.commands], time.monotonic(), [slot.heard_ns for slot in self.commands]
            )
            for i in step.died:  # once per death (core.lockstep)
                self.get_logger().warning(
                    f"tick {self.ticks_done}: {robot_namespace(i)} sent no command within "
                    f"{self.scenario.lockstep_timeout} s (its process died or hangs): counting it dead, "
                    "not waiting for it any more"
                )
            for i in step.revived:
                self.get_logger().warning(
                    f"tick {self.ticks_done}: {robot_namespace(i)} answered again; waiting for it"
                )
            if step.done:
                return
            if step.timed_out:  # every pending robot was declared dead above, and said so
                return
            self.executor_.spin_once(timeout_sec=min(step.remaining, 0.05))

    def _pace_realtime(self) -> None:
        target_wall = self.wall_run_start + (self.time_ns * 1e-9 + self.dt) / self.scenario.real_time_factor
        while (remaining := target_wall - time.monotonic()) > 0:
            self.executor_.spin_once(timeout_sec=remaining)
        self.executor_.spin_once(timeout_sec=0.0)

    def run(self) -> dict:
        self.wait_for_robots()
        if not self.wait_for_start_gate():
            raise StartGateTimeout(self.get_parameter("start_gate").value)
        self.wall_run_start = time.monotonic()
        self.cpu_run_start = time.process_time()
        while self.ticks_done < self.tick_count and rclpy.ok(context=self.context):
            if self.world.faults is not None:
                self.apply_faults()
            self.publish_tick()
            if self.mode == "lockstep":
                self._await_commands()
            else:
                self._pace_realtime()
            torques = np.array([slot.torques for slot in self.commands[: self.world.robot_count]]).reshape(-1, 3)
            for i in self.barrier.dead:  # a dead robot's motors are off (its last command does not go on)
                if i < len(torques):
                    torques[i] = 0.0
            self.world.step(torques, self.dt, self.substeps)
            self.time_ns += self.dt_ns
            self.ticks_done += 1
            self._track_clearance()
        if not rclpy.ok(context=self.context):
            # stopped mid-run (SIGINT shut the context down): main() writes the summary of the
            # ticks done and exits 130; publishing the final state here would raise RCLError
            raise ExternalShutdownException()
        # the final state, so evaluation sees t = duration
        stamp = convert.stamp_from_ns(self.time_ns)
        self.clock_pub.publish(Clock(clock=stamp))
        self.publish_ground_truth(stamp)
        summary = self.summary()  # its wall time is the simulation's, without the flush below
        # the final state must reach a recorder before this process exits (a reliable message
        # still in our history is lost with it; seen as one /world/targets short under load)
        for pub in (self.clock_pub, self.robots_pub, self.targets_pub, self.markers_pub, self.diag_pub):
            pub.wait_for_all_acked(Duration(seconds=1.0))
        return summary

    def _track_clearance(self) -> None:
        self.min_clearance.update(self.world.min_clearances())

    def summary(self) -> dict:
        wall = time.monotonic() - self.wall_run_start
        target_xy, _ = self.world.targets_at()
        return {
            "scenario": self.scenario.name,
            "source": self.scenario.source,
            "mode": self.mode,
            "seed": self.scenario.seed,
            "ticks": self.ticks_done,
            "sim_time": self.time_ns * 1e-9,
            "wall_time": wall,
            "real_time_factor": (self.time_ns * 1e-9) / wall if wall > 0 else None,
            "cpu_seconds": time.process_time() - self.cpu_run_start,  # this process, all threads, since tick 0
            "ground_truth_sha256": self.ground_truth_hash.hexdigest(),
            "min_clearance": self.min_clearance.as_dict(),
            "robots": [
                robot_entry(
                    robot_namespace(i),
                    self.world.poses()[i],
                    self.world.distance_travelled[i],
                    (
                        self.world.contacts.robot_robot[i],
                        self.world.contacts.robot_wall[i],
                        self.world.contacts.robot_target[i],
                    ),
                    self.commands[i].received,
                    self.barrier.late_ticks[i],
                    self.commands[i].dropped,
                )
                for i in range(self.world.robot_count)
            ],
            "targets": [target_entry(t.appearance, xy) for t, xy in zip(self.scenario.targets, target_xy)],
            "faults": [
                {**fault.to_dict(), "applied_tick": tick}
                for fault, tick in zip(self.scenario.faults, self.fault_applied_tick)
            ],
            "dead_robots": self.dead_robots(),
        }


def main(args=None) -> int:
    from swarm_tracking.ros.usage import help_requested, world_sim_usage

    if help_requested(sys.argv if args is None else args):
        print(world_sim_usage(__doc__, OWN_PARAMETERS))
        return 0
    localhost_discovery_default()
    rclpy.init(args=args)
    node = None
    summary = None
    status = 0
    try:
        node = WorldSim()
        summary = node.run()
    except ScenarioError as err:
        print(f"world_sim: scenario error: {err}", file=sys.stderr)
        status = 2
    except ParameterException as err:  # a -p value outside its declared range or of the wrong type
        print(f"world_sim: parameter error: {err}", file=sys.stderr)
        status = 2
    except StartGateTimeout as err:
        print(f"world_sim: start gate {err} was not opened; not starting", file=sys.stderr)
        status = 3
    except STOP_ERRORS as err:  # Ctrl-C, or a publish racing SIGINT's shutdown: a stop, with the summary
        if not is_stop(err):
            raise
        summary = node.summary() if node is not None else None
        status = 130
    finally:
        if node is not None and summary is not None:
            if node.summary_path:
                Path(node.summary_path).write_text(json.dumps(summary, indent=2))
            if node.print_summary:
                print(format_summary(summary), flush=True)
        if node is not None:
            node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
    return status


if __name__ == "__main__":
    sys.exit(main())

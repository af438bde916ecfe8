"""The simulated world: a walled arena, N omni robots driven by wheel torques, M moving targets.

docs/algorithms.md F (paper §7-8, Table 1) for the robot dynamics; docs/architecture.md §2 and §4 for what the
world exposes. Vectorised over robots with numpy; no ROS here (world_sim is the thin shell).

Dynamics per robot, integrated with semi-implicit Euler in ``physics_substeps`` steps per tick,
torques held over the tick (zero-order hold, as a real motor driver holds its last command):

    tau_applied = clip(tau_cmd, +-max_torque) * (1 - wheel_slip) * traction_j - wheel_friction * w
    (Fx, Fy, Mz)_body = J^T (tau_applied / r_j)             (omni.body_wrench_from_torques)
    m dv/dt = R(theta) (Fx, Fy),   I dw_z/dt = Mz

Unmodelled dynamics (scenario ``mismatch``, scenario.robot_mismatch): each robot's wheels have
their own true radius r_j and traction_j (slip), and each encoder reads encoder_scale_j times the
wheel's true angle and speed; the robots' models know only the nominal values, which is what the
NEKF has to learn (paper §6). With the mismatch off r_j = wheel_radius, traction = 1, scale = 1,
and the nominal code path runs (bit-identical to a world without the feature).

Wheels roll without slipping on the floor (their speeds follow from the body twist); the motor
speed limit is kept by scaling the body twist so no wheel exceeds ``max_wheel_speed``. Contacts
are resolved by projection after every substep (robots pushed apart, out of walls and off the
kinematic targets, the approaching velocity removed), and each new contact is counted.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from swarm_tracking.core import camera_render, sensors
from swarm_tracking.core.appearance import appearance_id, appearance_rgb
from swarm_tracking.core.camera import PinholeCamera
from swarm_tracking.core.geometry import rotations_from_cos_sin, wrap_angle
from swarm_tracking.core.omni import OmniGeometry, body_wrench_from_torques, wheel_speeds_from_twist
from swarm_tracking.core.scenario import (
    FaultSchedule,
    FaultState,
    Scenario,
    added_robot_mismatch,
    added_robot_pose,
    initial_robot_poses,
    robot_mismatch,
    target_trajectories,
)
from swarm_tracking.core.scenario.faults import per_robot
from swarm_tracking.core.scene import Scene


def _row_norm(v: np.ndarray) -> np.ndarray:
    """``np.linalg.norm(v, axis=-1)`` for real v, as numpy computes it (sqrt of the add.reduce of
    v * v), without its per-call checks (issue 9: the contact pass calls it every substep)."""
    return np.sqrt(np.add.reduce(v * v, axis=-1))


@dataclass
class ContactCounts:
    """New contacts (rising edges) per robot since the start."""

    robot_robot: np.ndarray
    robot_wall: np.ndarray
    robot_target: np.ndarray

    @property
    def total(self) -> np.ndarray:
        return self.robot_robot + self.robot_wall + self.robot_target


@dataclass
class SensorFrame:
    """Everything the robots sense at one tick (noisy), indexed by robot."""

    ir_ranges: np.ndarray  # (N, K) float32, 0 = no return
    images: list[np.ndarray]  # N images (H, W, 3) uint8 RGB
    wheel_positions: np.ndarray  # (N, 3) rad (integrated encoder count: noise-free, times the encoder scale)
    wheel_speeds: np.ndarray  # (N, 3) rad/s, noisy
    wheel_efforts: np.ndarray  # (N, 3) N m, applied (clipped) torque


@dataclass
class World:
    """State and physics of one run. Build with :meth:`from_scenario`."""

    scenario: Scenario
    geometry: OmniGeometry
    camera: PinholeCamera
    position: np.ndarray  # (N, 2) world, m
    heading: np.ndarray  # (N,) rad
    velocity: np.ndarray  # (N, 2) world, m/s
    yaw_rate: np.ndarray  # (N,) rad/s
    wheel_positions: np.ndarray  # (N, 3) rad
    applied_torque: np.ndarray  # (N, 3)
    trajectories: list
    target_radius: np.ndarray  # (M,)
    target_rgb: list
    target_class: np.ndarray  # (M,)
    rng_ir: np.random.Generator
    rng_camera: np.random.Generator
    rng_encoders: np.random.Generator
    #: per-robot unmodelled dynamics (scenario.robot_mismatch): 'wheel_radius', 'traction', 'encoder_scale' (N, 3)
    mismatch: dict | None = None
    time: float = 0.0
    #: the scenario's faults by tick (None: no faults, the plain code path)
    faults: FaultSchedule | None = None
    fault_state: FaultState = field(default_factory=FaultState)
    rng_faults: np.random.Generator | None = None
    #: the tick begin_tick was last called for
    tick: int = 0
    contacts: ContactCounts = field(init=False)
    distance_travelled: np.ndarray = field(init=False)
    _in_contact: dict = field(init=False, default_factory=dict)

    def __post_init__(self) -> None:
        n = len(self.position)
        self.contacts = ContactCounts(np.zeros(n, int), np.zeros(n, int), np.zeros(n, int))
        self.distance_travelled = np.zeros(n)
        self._in_contact = {
            "rr": np.zeros((n, n), bool),
            "rw": np.zeros(n, bool),
            "rt": np.zeros((n, len(self.target_radius)), bool),
        }

    # ------------------------------------------------------------------ construction
    @classmethod
    def from_scenario(cls, scenario: Scenario) -> World:
        robot = scenario.robot
        poses = initial_robot_poses(scenario)
        n = len(poses)
        # Independent noise streams per sensor: changing one sensor's model leaves the others' noise alone.
        ir_seq, cam_seq, enc_seq = np.random.SeedSequence([int(scenario.seed), 2]).spawn(3)
        return cls(
            scenario=scenario,
            geometry=OmniGeometry(robot.wheel_radius, robot.wheel_distance),
            camera=PinholeCamera.from_config(scenario.camera.to_dict()),
            position=poses[:, :2].copy(),
            heading=poses[:, 2].copy(),
            velocity=np.zeros((n, 2)),
            yaw_rate=np.zeros(n),
            wheel_positions=np.zeros((n, 3)),
            applied_torque=np.zeros((n, 3)),
            trajectories=target_trajectories(scenario),
            target_radius=np.array([t.radius for t in scenario.targets], float),
            target_rgb=[appearance_rgb(t.appearance) for t in scenario.targets],
            target_class=np.array([appearance_id(t.appearance) for t in scenario.targets], int),
            rng_ir=np.random.default_rng(ir_seq),
            rng_camera=np.random.default_rng(cam_seq),
            rng_encoders=np.random.default_rng(enc_seq),
            mismatch=robot_mismatch(scenario),
            faults=FaultSchedule(scenario.faults, int(round(1e9 / scenario.tick_rate)), n) if scenario.faults else None,
            rng_faults=np.random.default_rng(np.random.SeedSequence([int(scenario.seed), 4])),
        )

    # ------------------------------------------------------------------ faults
    def begin_tick(self, tick: int) -> list[int]:
        """Apply the faults of tick ``tick`` (t_k = k dt): robots added at it enter, the others'
        state (dead, frozen, dropouts, noise) is that tick's. Returns the indices (in
        scenario.faults) of the faults that start at this tick. No-op without faults."""
        self.tick = tick
        if self.faults is None:
            return []
        for add_tick, index in self.faults.adds():
            if add_tick <= tick and index >= self.robot_count:
                self.add_robot(index)
        self.fault_state = self.faults.state(tick)
        return self.faults.starting(tick)

    def pending_adds(self, tick: int) -> list[int]:
        """Robots an add fault brings in at ``tick`` that are not in the world yet."""
        if self.faults is None:
            return []
        return [i for t, i in self.faults.adds() if t <= tick and i >= self.robot_count]

    def add_robot(self, index: int) -> None:
        """Robot ``index`` (== robot_count) enters at a seeded free pose, at rest."""
        if index != self.robot_count:
            raise ValueError(f"robot_{index} cannot enter: the next robot is robot_{self.robot_count}")
        target_xy, _ = self.targets_at()
        pose = added_robot_pose(self.scenario, index, self.position, target_xy.reshape(-1, 2))
        self.position = np.vstack([self.position, pose[None, :2]])
        self.heading = np.append(self.heading, pose[2])
        self.velocity = np.vstack([self.velocity, np.zeros((1, 2))])
        self.yaw_rate = np.append(self.yaw_rate, 0.0)
        self.wheel_positions = np.vstack([self.wheel_positions, np.zeros((1, 3))])
        self.applied_torque = np.vstack([self.applied_torque, np.zeros((1, 3))])
        if self.mismatch is not None:
            extra = added_robot_mismatch(self.scenario, index)
            assert extra is not None
            self.mismatch = {k: np.vstack([v, extra[k]]) for k, v in self.mismatch.items()}
        for name in ("robot_robot", "robot_wall", "robot_target"):
            setattr(self.contacts, name, np.append(getattr(self.contacts, name), 0))
        self.distance_travelled = np.append(self.distance_travelled, 0.0)
        n = self.robot_count
        rr = np.zeros((n, n), bool)
        rr[: n - 1, : n - 1] = self._in_contact["rr"]
        self._in_contact = {
            "rr": rr,
            "rw": np.append(self._in_contact["rw"], False),
            "rt": np.vstack([self._in_contact["rt"], np.zeros((1, len(self.target_radius)), bool)]),
        }

    def _mask(self, robots: frozenset[int]) -> np.ndarray | None:
        if not robots:
            return None
        mask = np.zeros(self.robot_count, bool)
        mask[[r for r in robots if r < self.robot_count]] = True
        return mask

    @property
    def robot_count(self) -> int:
        return len(self.position)

    @property
    def arena_size(self) -> tuple[float, float]:
        return float(self.scenario.arena.width), float(self.scenario.arena.height)

    # ------------------------------------------------------------------ state views
    def body_twist(self) -> np.ndarray:
        """(N, 3) twist (vx, vy, wz) in each robot's body frame."""
        return self._body_twist(np.cos(self.heading), np.sin(self.heading))

    def _body_twist(self, c: np.ndarray, s: np.ndarray) -> np.ndarray:
        """:meth:`body_twist` with cos and sin of the headings given (step computes them once a substep)."""
        twist = np.empty((len(c), 3))
        np.add(c * self.velocity[:, 0], s * self.velocity[:, 1], out=twist[:, 0])
        np.add(-s * self.velocity[:, 0], c * self.velocity[:, 1], out=twist[:, 1])
        twist[:, 2] = self.yaw_rate
        return twist

    def wheel_speeds(self) -> np.ndarray:
        """(N, 3) true wheel speeds (rad/s) from the rolling constraint (each wheel's own radius)."""
        return self._wheel_speeds(np.cos(self.heading), np.sin(self.heading))

    def _wheel_speeds(self, c: np.ndarray, s: np.ndarray) -> np.ndarray:
        twist = self._body_twist(c, s)
        if self.mismatch is None:
            return wheel_speeds_from_twist(twist, self.geometry)
        return twist @ self.geometry.jacobian.T / self.mismatch["wheel_radius"]

    def _wrench(self, applied: np.ndarray) -> np.ndarray:
        """(N, 3) body wrench of the applied wheel torques (each wheel's own radius)."""
        if self.mismatch is None:
            return body_wrench_from_torques(applied, self.geometry)
        return (applied / self.mismatch["wheel_radius"]) @ self.geometry.jacobian

    def encoder_speeds(self) -> np.ndarray:
        """(N, 3) what the encoders would read without noise: true speed times each encoder's scale."""
        return self._encoder(self.wheel_speeds())

    def _encoder(self, speeds: np.ndarray) -> np.ndarray:
        return speeds if self.mismatch is None else speeds * self.mismatch["encoder_scale"]

    def targets_at(self, t: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """Target positions (M, 2) and velocities (M, 2) at time t (default: now)."""
        t = self.time if t is None else t
        if not self.trajectories:
            return np.zeros((0, 2)), np.zeros((0, 2))
        states = [traj(t) for traj in self.trajectories]
        return np.array([p for p, _ in states]), np.array([v for _, v in states])

    def poses(self) -> np.ndarray:
        return np.column_stack([self.position, self.heading])

    # ------------------------------------------------------------------ physics
    def step(self, torques: np.ndarray, dt: float, substeps: int) -> None:
        """Advance by dt with the wheel torques (N, 3) held; NaN rows are treated as zero torque."""
        robot = self.scenario.robot
        torques = np.nan_to_num(np.asarray(torques, float).reshape(self.robot_count, 3))
        commanded = np.clip(torques, -robot.max_torque, robot.max_torque) * (1.0 - robot.wheel_slip)
        if self.mismatch is not None:
            commanded = commanded * self.mismatch["traction"]
        stopped = self._mask(self.fault_state.dead | self.fault_state.frozen)
        locked = self._mask(self.fault_state.frozen)
        if stopped is not None:
            commanded = np.where(stopped[:, None], 0.0, commanded)
        h = dt / substeps
        # cos and sin of the headings once a substep (they were taken four times), and the wheel
        # speeds the encoders integrate at the end of a substep are the next one's (nothing moves
        # in between): the same operations on the same values, so the same state bit for bit
        # (issue 9: 0.85-0.89 -> 0.79-0.81 ms a tick at 7 robots, best of 60 ten-tick blocks, load 15)
        c, s = np.cos(self.heading), np.sin(self.heading)
        wheel_speeds = self._wheel_speeds(c, s)
        for _ in range(substeps):
            applied = commanded - robot.wheel_friction * wheel_speeds
            wrench = self._wrench(applied)
            force_world = np.einsum("nij,nj->ni", rotations_from_cos_sin(c, s), wrench[:, :2])
            self.velocity += h * force_world / robot.mass
            self.yaw_rate += h * wrench[:, 2] / robot.inertia
            if locked is not None:  # a frozen driver holds its wheels: the robot stands
                self.velocity[locked] = 0.0
                self.yaw_rate[locked] = 0.0
            self._limit_wheel_speeds(robot.max_wheel_speed, c, s)
            old = self.position.copy()
            self.position += h * self.velocity
            self.heading = wrap_angle(self.heading + h * self.yaw_rate)
            self.time += h
            self._resolve_contacts()
            self.distance_travelled += _row_norm(self.position - old)
            c, s = np.cos(self.heading), np.sin(self.heading)
            wheel_speeds = self._wheel_speeds(c, s)
            self.wheel_positions += h * self._encoder(wheel_speeds)  # encoder_speeds()
            self.applied_torque = applied

    def _limit_wheel_speeds(self, max_wheel_speed: float, c: np.ndarray, s: np.ndarray) -> None:
        busiest = np.abs(self._wheel_speeds(c, s)).max(axis=1)
        scale = np.where(busiest > max_wheel_speed, max_wheel_speed / np.maximum(busiest, 1e-12), 1.0)
        self.velocity *= scale[:, None]
        self.yaw_rate *= scale

    def _resolve_contacts(self, iterations: int = 4) -> None:
        """Project robots out of each other, the targets and the walls; count new contacts."""
        radius = self.scenario.robot.radius
        width, height = self.arena_size
        n = self.robot_count
        touching_rr = np.zeros((n, n), bool)
        touching_rt = np.zeros((n, len(self.target_radius)), bool)
        touching_rw = np.zeros(n, bool)
        target_xy, target_v = self.targets_at()
        eps = 1e-9
        low = np.array([radius, radius])
        high = np.array([width - radius, height - radius])
        for _ in range(iterations):
            # A pass that moves nothing (no overlap, nothing clipped at a wall) leaves the state as
            # it found it, so every later pass would repeat it exactly: stop there (issue 9, the
            # same result bit for bit; most substeps have no contact at all).
            moved = False
            # robot-robot: each pushed half the overlap along the line of centres
            if n > 1:
                diff = self.position[:, None, :] - self.position[None, :, :]
                dist = _row_norm(diff)
                np.fill_diagonal(dist, np.inf)
                overlap = 2 * radius - dist
                hit = overlap > -eps
                touching_rr |= hit
                if np.any(overlap > 0):
                    moved = True
                    normal = diff / np.maximum(dist, 1e-12)[..., None]
                    push = np.where(overlap > 0, overlap, 0.0)[..., None] * normal * 0.5
                    self.position += push.sum(axis=1)
                    # inelastic: remove the approaching part of the relative velocity
                    rel = self.velocity[:, None, :] - self.velocity[None, :, :]
                    approach = np.minimum(np.einsum("ijk,ijk->ij", rel, normal), 0.0) * (overlap > 0)
                    self.velocity -= 0.5 * (approach[..., None] * normal).sum(axis=1)
            # robot-target: targets are kinematic, the robot alone moves
            if len(self.target_radius):
                diff = self.position[:, None, :] - target_xy[None, :, :]
                dist = _row_norm(diff)
                overlap = radius + self.target_radius[None, :] - dist
                touching_rt |= overlap > -eps
                if np.any(overlap > 0):
                    moved = True
                    normal = diff / np.maximum(dist, 1e-12)[..., None]
                    self.position += (np.where(overlap > 0, overlap, 0.0)[..., None] * normal).sum(axis=1)
                    rel = self.velocity[:, None, :] - target_v[None, :, :]
                    approach = np.minimum(np.einsum("ijk,ijk->ij", rel, normal), 0.0) * (overlap > 0)
                    self.velocity -= (approach[..., None] * normal).sum(axis=1)
            # walls last: a wall always wins
            touching_rw |= np.any((self.position <= low + eps) | (self.position >= high - eps), axis=1)
            below, above = self.position < low, self.position > high
            if below.any() or above.any():
                moved = True
                self.position = np.clip(self.position, low, high)
                self.velocity[below & (self.velocity < 0)] = 0.0
                self.velocity[above & (self.velocity > 0)] = 0.0
            if not moved:
                break
        self.contacts.robot_robot += (touching_rr & ~self._in_contact["rr"]).sum(axis=1)
        self.contacts.robot_target += (touching_rt & ~self._in_contact["rt"]).sum(axis=1)
        self.contacts.robot_wall += touching_rw & ~self._in_contact["rw"]
        self._in_contact = {"rr": touching_rr, "rw": touching_rw, "rt": touching_rt}

    def min_clearances(self) -> tuple[float, float, float]:
        """Smallest robot-robot, robot-wall and robot-target surface clearance now (m)."""
        radius = self.scenario.robot.radius
        width, height = self.arena_size
        rr = rt = np.inf
        if self.robot_count > 1:
            dist = np.linalg.norm(self.position[:, None] - self.position[None], axis=-1)
            np.fill_diagonal(dist, np.inf)
            rr = float(dist.min() - 2 * radius)
        x, y = self.position[:, 0], self.position[:, 1]
        rw = float(np.min(np.concatenate([x, y, width - x, height - y])) - radius) if self.robot_count else np.inf
        if len(self.target_radius) and self.robot_count:
            target_xy, _ = self.targets_at()
            dist = np.linalg.norm(self.position[:, None] - target_xy[None], axis=-1)
            rt = float((dist - radius - self.target_radius[None]).min())
        return rr, rw, rt

    # ------------------------------------------------------------------ sensors
    def scene(self) -> Scene:
        """What the sensors see now: robots, targets (at the current time) and the arena."""
        robot = self.scenario.robot
        target_xy, _ = self.targets_at()
        return Scene(
            self.position,
            self.heading,
            robot.radius,
            robot.height,
            target_xy.reshape(-1, 2),
            self.target_radius,
            self.target_rgb,
            (*self.arena_size, self.scenario.arena.wall_height),
        )

    def sense(self, render_camera: bool = True) -> SensorFrame:
        """Every robot's noisy sensor readings at the current time."""
        ir, cam, enc = self.scenario.ir, self.scenario.camera, self.scenario.encoders
        scene = self.scene()
        n, state = self.robot_count, self.fault_state
        factor = per_robot(state.noise, n, 1.0)  # noise spikes: (N,) factor on each robot's noise std
        ir_std = ir.range_noise_std if factor is None else ir.range_noise_std * factor[:, None]
        pixel_std = cam.pixel_noise_std if factor is None else cam.pixel_noise_std * factor
        speed_std = enc.speed_noise_std if factor is None else enc.speed_noise_std * factor[:, None]
        ir_fault = per_robot(state.ir_dropout, n, 0.0)  # independent of the sensor's own dropout
        ir_drop = ir.dropout_prob if ir_fault is None else (1.0 - (1.0 - ir.dropout_prob) * (1.0 - ir_fault))[:, None]
        # targets are balls resting on the floor: the IR plane cuts them below their full radius
        ranges = sensors.ir_sweep(
            scene,
            ir.cells,
            ir.d_min,
            ir.d_max,
            ir_std,
            ir_drop,
            self.rng_ir,
            plane_height=ir.height,
        )
        images = []
        if render_camera:
            images = camera_render.render_views(
                self.camera, scene, self.rng_camera, pixel_noise_std=pixel_std, max_range=cam.max_range
            )
        if self.faults is not None and self.faults.has_camera_dropout:
            # one uniform a robot a tick, dropout or not: the draws do not depend on the windows
            draws = self.rng_faults.random(n) if self.rng_faults is not None else np.ones(n)
            drop = per_robot(state.camera_dropout, n, 0.0)
            if drop is not None and images:
                for i in np.nonzero(draws < drop)[0]:
                    images[i] = np.zeros_like(images[i])  # a dropped frame: black, of the real size
        speeds = sensors.noisy_wheel_speeds(self.encoder_speeds(), speed_std, self.rng_encoders)
        return SensorFrame(ranges, images, self.wheel_positions.copy(), speeds, self.applied_torque.copy())

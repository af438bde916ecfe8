"""world_sim's end-of-run summary: the ground-truth digest, minimum clearances, the summary
dict (``summary.json``) and its table on stdout (docs/architecture.md §6).

A lockstep run is a pure function of scenario and seed: :class:`GroundTruthDigest` (sha256 of
the ground-truth stream) proves it (test/test_lockstep_digest.py).
"""

from __future__ import annotations

import hashlib
import math
from collections.abc import Iterable, Sequence

import numpy as np


class GroundTruthDigest:
    """sha256 of the ground-truth stream: robot poses then target poses of every tick, float64 bytes."""

    def __init__(self) -> None:
        self._hash = hashlib.sha256()

    def update(self, robots: np.ndarray, targets: np.ndarray) -> None:
        """Add one tick: ``robots`` (N, 3) x, y, yaw and ``targets`` (M, 3) x, y, heading."""
        self._hash.update(np.ascontiguousarray(robots, dtype=np.float64).tobytes())
        self._hash.update(np.ascontiguousarray(targets, dtype=np.float64).tobytes())

    def hexdigest(self) -> str:
        return self._hash.hexdigest()


class MinClearance:
    """Running minimum of the robot-robot, robot-wall and robot-target clearances (m)."""

    KEYS = ("robot_robot", "robot_wall", "robot_target")

    def __init__(self) -> None:
        self.values = {k: math.inf for k in self.KEYS}

    def update(self, clearances: Iterable[float]) -> None:
        """``clearances``: this tick's three values in the order of :attr:`KEYS`."""
        for key, value in zip(self.values, clearances):
            self.values[key] = min(self.values[key], value)

    def as_dict(self) -> dict:
        """The minima, ``None`` for a pair that never occurred (inf)."""
        return {k: (None if math.isinf(v) else v) for k, v in self.values.items()}


def robot_entry(
    name: str,
    pose: Sequence[float],
    distance_travelled: float,
    contacts: tuple[int, int, int],
    commands: int,
    late_ticks: int,
    dropped: dict,
) -> dict:
    """One robot's row of the summary; ``contacts`` = (robot, wall, target) counts."""
    return {
        "name": name,
        "final_pose": [round(float(v), 4) for v in pose],
        "distance_travelled": float(distance_travelled),
        "contacts": {"robot": int(contacts[0]), "wall": int(contacts[1]), "target": int(contacts[2])},
        "commands": commands,
        "late_ticks": late_ticks,
        "dropped_commands": dict(dropped),
    }


def target_entry(appearance: str, position: Sequence[float]) -> dict:
    """One target's row of the summary."""
    return {"appearance": appearance, "final_position": [round(float(v), 4) for v in position]}


def format_summary(summary: dict) -> str:
    """The summary as the table world_sim (and swarm_launch) print at the end of a run."""
    rtf = summary["real_time_factor"]
    clear = summary["min_clearance"]
    fmt = lambda v: "-" if v is None else f"{v:.3f}"  # noqa: E731
    lines = [
        f"world_sim: scenario {summary['scenario']!r} ({summary['mode']}, seed {summary['seed']}): "
        f"{summary['ticks']} ticks, {summary['sim_time']:.2f} s simulated in {summary['wall_time']:.2f} s wall"
        + (f" (real-time factor {rtf:.1f})" if rtf else ""),
        f"min clearance (m): robot-robot {fmt(clear['robot_robot'])}, robot-wall {fmt(clear['robot_wall'])}, "
        f"robot-target {fmt(clear['robot_target'])}",
        f"ground truth sha256 {summary.get('ground_truth_sha256', '-')}",
        f"{'robot':<10} {'x':>7} {'y':>7} {'yaw':>7} {'travel m':>9} {'contacts':>9} {'commands':>9} "
        f"{'late':>5} {'dropped':>8}",
    ]
    for r in summary["robots"]:
        x, y, yaw = r["final_pose"]
        contacts = sum(r["contacts"].values())
        lines.append(
            f"{r['name']:<10} {x:7.3f} {y:7.3f} {yaw:7.3f} {r['distance_travelled']:9.3f} {contacts:9d} "
            f"{r['commands']:9d} {r['late_ticks']:5d} {sum(r['dropped_commands'].values()):8d}"
        )
    for j, t in enumerate(summary["targets"]):
        lines.append(f"target {j} ({t['appearance']}): final position {t['final_position']}")
    return "\n".join(lines)

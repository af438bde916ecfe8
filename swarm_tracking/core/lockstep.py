"""The lockstep barrier of world_sim, without rclpy (docs/architecture.md §4, §6).

At tick k world_sim publishes every sensor stamped t_k and waits until every *live* robot (one
whose ``wheels/command`` has a publisher) sent a command stamped t_k, bounded by
``lockstep_timeout`` wall seconds. A robot that misses the deadline keeps its last command and is
counted late. This module holds that decision; world_sim supplies the clock, the live set and the
stamps of the last accepted commands, and spins its executor while the barrier says wait.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field


@dataclass(frozen=True)
class BarrierStep:
    """What the barrier decided at one poll.

    ``pending``: the live robots that have not answered the tick (robot indices); ``remaining``:
    wall seconds to the deadline (<= 0 once it has passed).
    """

    pending: tuple[int, ...]
    remaining: float

    @property
    def done(self) -> bool:
        """Every live robot answered the tick."""
        return not self.pending

    @property
    def timed_out(self) -> bool:
        """Some live robot did not answer before the deadline (they were counted late)."""
        return bool(self.pending) and self.remaining <= 0


@dataclass
class LockstepBarrier:
    """Which live robots answered tick k, the deadline, and each robot's count of late ticks.

    Parameters
    ----------
    robot_count:
        number of robots N (indices 0..N-1).
    timeout:
        wall seconds a tick waits for its commands (``lockstep_timeout``).
    """

    robot_count: int
    timeout: float
    late_ticks: list[int] = field(init=False)
    live: tuple[int, ...] = field(init=False, default=())
    tick_ns: int = field(init=False, default=0)
    deadline: float = field(init=False, default=0.0)

    def __post_init__(self) -> None:
        self.late_ticks = [0] * self.robot_count

    def open(self, tick_ns: int, live: Sequence[int], now: float) -> None:
        """Start waiting for the commands of tick ``tick_ns`` (ns) from the ``live`` robots;
        ``now`` is the wall clock (s) the deadline counts from."""
        self.tick_ns = tick_ns
        self.live = tuple(live)
        self.deadline = now + self.timeout

    def pending(self, stamps_ns: Sequence[int]) -> tuple[int, ...]:
        """Live robots whose last accepted command (stamp ``stamps_ns[i]``, ns) is not the tick's."""
        return tuple(i for i in self.live if stamps_ns[i] != self.tick_ns)

    def poll(self, stamps_ns: Sequence[int], now: float) -> BarrierStep:
        """Decide at wall time ``now``: done, wait (``remaining`` s at most) or timed out. A
        time-out counts every pending robot late once; poll no further for this tick after it."""
        pending = self.pending(stamps_ns)
        if not pending:
            return BarrierStep((), self.deadline - now)
        remaining = self.deadline - now
        if remaining <= 0:
            for i in pending:
                self.late_ticks[i] += 1
        return BarrierStep(pending, remaining)

"""The lockstep barrier of world_sim, without rclpy (docs/architecture.md §4, §6).

At tick k world_sim publishes every sensor stamped t_k and waits until every *live* robot (one
whose ``wheels/command`` has a publisher) sent a command stamped t_k, bounded by
``lockstep_timeout`` wall seconds. A robot that misses the deadline is counted late (and dead,
below). This module holds that decision; world_sim supplies the clock, the live set and the
stamps of the last accepted commands, and spins its executor while the barrier says wait.

Dead robots (issue 11, docs/architecture.md "Faults"): a robot killed by the scenario's faults
(:meth:`LockstepBarrier.kill`) is never waited for again. A robot that dies unplanned must not
stall the run either: a robot that lets a tick time out (counted late) is declared dead, and so
is one whose command publisher vanished and that sent no command within one ``timeout`` after
(the graph may take longer than that to notice a killed process). A vanished robot is still waited
for until then: a starved process can drop out of the graph for a moment, and a tick that went on
without it would depend on timing. Later ticks do not wait for a
dead robot, so it costs one timeout, not one a tick. Each death is reported once
(:attr:`BarrierStep.died`). A robot declared dead unplanned that answers the tick it missed, or a
later one, was only slow: it is waited for again (:attr:`BarrierStep.revived`).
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
    #: robots declared dead at this poll (unplanned: a time-out, or a vanished publisher)
    died: tuple[int, ...] = ()
    #: robots declared dead before that answered again at this poll
    revived: tuple[int, ...] = ()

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
    #: dead robots: index -> tick (ns) of death; ``killed`` holds the planned ones (never revived)
    dead: dict[int, int] = field(init=False, default_factory=dict)
    killed: set[int] = field(init=False, default_factory=set)
    #: robots ever seen live, and the wall time a seen robot's publisher vanished
    seen: set[int] = field(init=False, default_factory=set)
    vanished: dict[int, float] = field(init=False, default_factory=dict)

    def __post_init__(self) -> None:
        self.late_ticks = [0] * self.robot_count

    def add_robot(self) -> int:
        """One more robot (an ``add`` fault): its index."""
        self.robot_count += 1
        self.late_ticks.append(0)
        return self.robot_count - 1

    def kill(self, index: int, tick_ns: int) -> None:
        """Robot ``index`` is dead from tick ``tick_ns`` on, as planned (a ``kill`` fault): never waited for again."""
        self.killed.add(index)
        self.dead.setdefault(index, tick_ns)
        self.dead[index] = min(self.dead[index], tick_ns)

    def open(self, tick_ns: int, live: Sequence[int], now: float) -> None:
        """Start waiting for the commands of tick ``tick_ns`` (ns) from the ``live`` robots that
        are not dead; ``now`` is the wall clock (s) the deadline counts from."""
        self.tick_ns = tick_ns
        live_set = set(live)
        for i in live_set:
            self.seen.add(i)
            self.vanished.pop(i, None)
        for i in self.seen - live_set:
            if i not in self.dead:
                self.vanished.setdefault(i, now)
        # a robot whose publisher vanished is still waited for (until the deadline makes it late and
        # dead): a starved process can drop out of the graph for a moment (DDS liveliness under load
        # was seen to skip 10-15 % of a robot's commands without a late tick), and skipping it silently
        # would make the run depend on timing
        self.live = tuple(sorted(i for i in live_set | self.vanished.keys() if i not in self.dead))
        self.deadline = now + self.timeout

    def pending(self, stamps_ns: Sequence[int]) -> tuple[int, ...]:
        """Live robots whose last accepted command (stamp ``stamps_ns[i]``, ns) is not the tick's."""
        return tuple(i for i in self.live if stamps_ns[i] != self.tick_ns)

    def _declare_dead(self, index: int) -> None:
        self.dead[index] = self.tick_ns
        self.vanished.pop(index, None)

    def poll(self, stamps_ns: Sequence[int], now: float, heard_ns: Sequence[int] | None = None) -> BarrierStep:
        """Decide at wall time ``now``: done, wait (``remaining`` s at most) or timed out. A
        time-out counts every pending robot late once and declares it dead (``died``), unless
        it was heard for this tick (``heard_ns[i]``: the stamp of its last message, a dropped
        malformed one included: it is alive, only wrong); poll no further for this tick after it."""
        revived = tuple(
            i for i, t in self.dead.items() if i not in self.killed and stamps_ns[i] >= t and stamps_ns[i] >= 0
        )
        for i in revived:  # only slow: it answered the tick it missed (or a later one)
            del self.dead[i]
            if i in self.seen:
                self.live = tuple(sorted({*self.live, i}))
        died = []
        for i, since in list(self.vanished.items()):
            if now - since >= self.timeout and i not in self.dead:
                self._declare_dead(i)
                died.append(i)
        pending = self.pending(stamps_ns)
        if not pending:
            return BarrierStep((), self.deadline - now, tuple(died), revived)
        remaining = self.deadline - now
        if remaining <= 0:
            for i in pending:
                self.late_ticks[i] += 1
                if (heard_ns is None or heard_ns[i] < self.tick_ns) and i not in died:
                    self._declare_dead(i)
                    died.append(i)
        return BarrierStep(pending, remaining, tuple(died), revived)

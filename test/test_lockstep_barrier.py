"""The lockstep barrier of world_sim (swarm_tracking.core.lockstep), pure: live set, answers of
tick k, deadline, late counts (docs/architecture.md §4)."""

from __future__ import annotations

import pytest

from swarm_tracking.core.lockstep import LockstepBarrier

TICK = 50_000_000  # t_1 = 0.05 s


def test_done_once_every_live_robot_answered_the_tick():
    barrier = LockstepBarrier(3, timeout=2.0)
    barrier.open(TICK, live=[0, 1, 2], now=100.0)
    step = barrier.poll([TICK, 0, TICK], now=100.1)
    assert step.pending == (1,) and not step.done and not step.timed_out
    assert step.remaining == pytest.approx(1.9)
    step = barrier.poll([TICK, TICK, TICK], now=100.2)
    assert step.done and not step.timed_out
    assert barrier.late_ticks == [0, 0, 0]


def test_a_robot_without_a_publisher_is_not_waited_for():
    barrier = LockstepBarrier(3, timeout=2.0)
    barrier.open(TICK, live=[0, 2], now=0.0)
    assert barrier.poll([TICK, -1, TICK], now=0.0).done
    assert barrier.late_ticks == [0, 0, 0]


def test_no_live_robot_is_done_at_once():
    barrier = LockstepBarrier(2, timeout=1.0)
    barrier.open(TICK, live=[], now=5.0)
    assert barrier.poll([-1, -1], now=5.0).done


def test_time_out_counts_only_the_pending_robots_late_once():
    barrier = LockstepBarrier(3, timeout=0.5)
    barrier.open(TICK, live=[0, 1, 2], now=10.0)
    assert not barrier.poll([0, 0, TICK], now=10.49).timed_out
    step = barrier.poll([0, TICK, TICK], now=10.5)
    assert step.timed_out and step.pending == (0,)
    assert barrier.late_ticks == [1, 0, 0]
    # the next tick starts a fresh deadline; a second miss adds one more
    barrier.open(2 * TICK, live=[0, 1, 2], now=11.0)
    assert barrier.poll([TICK, 2 * TICK, 2 * TICK], now=11.2).pending == (0,)
    assert barrier.poll([TICK, 2 * TICK, 2 * TICK], now=12.0).timed_out
    assert barrier.late_ticks == [2, 0, 0]


def test_an_answer_to_an_older_tick_does_not_count():
    barrier = LockstepBarrier(2, timeout=1.0)
    barrier.open(2 * TICK, live=[0, 1], now=0.0)
    assert barrier.poll([TICK, 2 * TICK], now=0.0).pending == (0,)


def test_done_wins_over_a_passed_deadline():
    barrier = LockstepBarrier(1, timeout=0.1)
    barrier.open(TICK, live=[0], now=0.0)
    step = barrier.poll([TICK], now=5.0)
    assert step.done and not step.timed_out
    assert barrier.late_ticks == [0]

"""Control-tick timing: lateness against the deadline grid, missed deadlines, skips counted."""

from __future__ import annotations

import pytest

from backend.worker.timing import TickTiming


class FakeClock:
    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now

    def wait(self, seconds: float) -> None:
        self.now += seconds


def test_on_time_ticks_wait_for_their_deadline_and_are_not_late() -> None:
    clock = FakeClock()
    timing = TickTiming(0.025, clock)
    for _ in range(4):
        clock.now += 0.005  # the tick's own work
        timing.pace(clock.wait)
    assert clock.now == pytest.approx(100.1)  # 4 periods exactly
    s = timing.summary()
    assert s["ticks"] == 4 and s["missed_deadlines"] == 0 and s["lateness_max_ms"] == 0.0


def test_a_tick_longer_than_a_period_is_late_and_one_past_a_period_is_missed() -> None:
    clock = FakeClock()
    timing = TickTiming(0.025, clock)
    clock.now += 0.040  # 15 ms into the next period: late, not missed
    timing.pace(clock.wait)
    clock.now += 0.060  # the next one starts 15 ms late and works 60 ms
    timing.pace(clock.wait)
    late = timing.lateness_s
    assert late[0] == pytest.approx(0.015)
    assert late[1] == pytest.approx(0.050)  # 50 ms > 25 ms: missed
    s = timing.summary()
    assert s["missed_deadlines"] == 1 and s["lateness_max_ms"] == pytest.approx(50.0)


def test_falling_far_behind_jumps_ahead_and_counts_every_skipped_period() -> None:
    clock = FakeClock()
    timing = TickTiming(0.025, clock)
    clock.now += 2.01  # a 2 s stall
    timing.pace(clock.wait)
    s = timing.summary()
    assert s["skipped_periods"] == 79  # 1.985 s behind: 79 whole periods
    assert s["missed_deadlines"] == 79  # and the tick after the jump is not late
    assert timing.lateness_s[0] < 0.025


def test_the_period_must_be_positive() -> None:
    with pytest.raises(ValueError, match="period_s"):
        TickTiming(0.0)

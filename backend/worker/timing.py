"""Control-tick timing of a live trial: how late each tick starts against its deadline.

A live session paces its control ticks on a fixed grid (tick ``i`` is due at
``t0 + i * period``). :class:`TickTiming` does the waiting and records, for every
tick, how late it started; a tick later than one period is a missed deadline, and
when the loop falls more than a second behind it jumps ahead and counts every period
it skipped as missed. Nothing is skipped uncounted.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np

from backend.metrics import observe_tick_lateness

__all__ = ["TickTiming"]

#: behind by more than this, the loop jumps ahead rather than burst to catch up, s
MAX_BEHIND_S = 1.0


class TickTiming:
    """Pacing and lateness of one trial's control ticks."""

    def __init__(self, period_s: float, clock: Callable[[], float] = time.monotonic) -> None:
        if not period_s > 0:
            raise ValueError(f"period_s must be > 0, got {period_s!r}")
        self.period_s = period_s
        self._clock = clock
        self._due = clock()
        self.lateness_s: list[float] = []
        self.missed = 0
        self.skipped = 0

    def pace(self, wait: Callable[[float], Any]) -> None:
        """After a tick: wait until the next one is due, and record how late it starts."""
        self._due += self.period_s
        delay = self._due - self._clock()
        if delay > 0:
            wait(delay)
        elif delay < -MAX_BEHIND_S:
            periods = int(-delay // self.period_s)
            self.skipped += periods
            self.missed += periods
            self._due += periods * self.period_s
        late = max(0.0, self._clock() - self._due)
        self.lateness_s.append(late)
        observe_tick_lateness(late)
        if late > self.period_s:
            self.missed += 1

    def summary(self) -> dict[str, float]:
        """``ticks``, lateness p50 / p99 / max in ms, ``missed_deadlines``, ``skipped_periods``."""
        late = np.asarray(self.lateness_s, dtype=np.float64) * 1000.0
        pct = (lambda q: float(np.percentile(late, q))) if late.size else (lambda q: 0.0)
        return {
            "ticks": float(late.size),
            "lateness_p50_ms": round(pct(50), 3),
            "lateness_p99_ms": round(pct(99), 3),
            "lateness_max_ms": round(float(late.max()) if late.size else 0.0, 3),
            "missed_deadlines": float(self.missed),
            "skipped_periods": float(self.skipped),
        }

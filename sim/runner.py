"""The one session loop: :func:`run_session` runs a station's plan through a sink.

Every way of running a session uses it: the worker's session process (live or
as fast as possible, with pause, e-stop and a lease), ``rehab demo``, the
fidelity benchmarks and each station's ``run_batch``. What differs between them
is the sink's business:

- :meth:`SessionSink.guard`: the lock under which the runner reads the sink's
  state and runs a control tick, so that a command that changes the state (an
  e-stop) never interleaves with a tick;
- :meth:`SessionSink.sink_state`: running, paused, held (e-stopped) or stopping;
- :meth:`SessionSink.on_trip`: what a protective stop by the station's own safety
  supervisor does (a session holds; a batch run lets the trial go on with every
  command zeroed, or ends it there and scores it);
- pacing, telemetry and the 3-D view (:meth:`SessionSink.on_tick`), committing a
  finished trial (:meth:`SessionSink.trial_ended`) and the rest between trials.

The defaults of :class:`SessionSink` run unpaced and never stop; :class:`BatchSink`
keeps the results in memory.
"""

from __future__ import annotations

import contextlib
from contextlib import AbstractContextManager
from typing import Any, Final, Literal

from sim.safety import SafetyEvent
from sim.station import BaseStation, Tick, TrialResult

__all__ = [
    "HELD",
    "PAUSED",
    "RUNNING",
    "STOPPING",
    "BatchSink",
    "SessionSink",
    "run_batch",
    "run_session",
]

SinkState = Literal["running", "paused", "held", "stopping"]
#: one shared no-op guard: a batch run pays no context-manager setup per tick
_NO_LOCK = contextlib.nullcontext()
RUNNING: Final = "running"
PAUSED: Final = "paused"
HELD: Final = "held"
STOPPING: Final = "stopping"
Outcome = Literal["completed", "stopped", "lost"]
TrialOutcome = Literal["done", "aborted", "stopped"]


class SessionSink:
    """What :func:`run_session` asks and tells while it runs a plan (defaults: a batch run)."""

    def guard(self) -> AbstractContextManager[Any]:
        """Held while the state is read and a tick runs (default: no lock)."""
        return _NO_LOCK

    def sink_state(self) -> SinkState:
        """The session's state now (read under :meth:`guard`)."""
        return RUNNING

    def lost(self) -> bool:
        """True once the session must stop without writing anything more (lease lost)."""
        return False

    def wait_to_start(self) -> bool:
        """Before each trial: block while paused or held; False to end the session."""
        return True

    def wait_while_paused(self) -> None:
        """A pause in the middle of a trial: block until it ends."""

    def on_trip(self, station: BaseStation) -> None:
        """The station's supervisor latched during a tick (called under :meth:`guard`)."""

    def trial_started(self, index: int) -> None:
        """A trial has begun."""

    def on_tick(self, index: int, tick: Tick, tripped: bool) -> None:
        """After each control period (telemetry, the 3-D view, pacing)."""

    def trial_ended(
        self, station: BaseStation, result: TrialResult, events: list[SafetyEvent]
    ) -> None:
        """A trial finished and was scored."""

    def trial_aborted(self, index: int) -> None:
        """A trial was discarded (e-stop); the same index runs again after a reset."""

    def rest(self, seconds: float) -> None:
        """The rest between two trials."""


class BatchSink(SessionSink):
    """Run as fast as possible and keep every result and its safety events.

    Parameters
    ----------
    on_trip : {"continue", "finish"}
        After a protective stop, let the trial run to its end with every command
        zeroed (what the station does while latched), or end it at once, score
        it and clear the latch for the next trial.
    """

    def __init__(self, on_trip: Literal["continue", "finish"] = "continue") -> None:
        self.results: list[TrialResult] = []
        self.events: list[list[SafetyEvent]] = []
        self.protective_stops = 0
        self._on_trip = on_trip

    def on_trip(self, station: BaseStation) -> None:
        if self._on_trip == "finish":
            self.protective_stops += 1
            station.finish_early()
            station.reset_estop()

    def trial_ended(
        self, station: BaseStation, result: TrialResult, events: list[SafetyEvent]
    ) -> None:
        self.results.append(result)
        self.events.append(events)


def run_session(
    station: BaseStation, sink: SessionSink, *, start: int = 0, stop: int | None = None
) -> Outcome:
    """Run trials ``start`` .. ``stop - 1`` of the station's plan (default: all of it).

    A trial aborted by an e-stop is run again once the sink lets the session go
    on. Returns ``completed``, ``stopped`` (the sink stopped it) or ``lost``.
    """
    end = station.planned_trials if stop is None else min(stop, station.planned_trials)
    index = start
    while index < end:
        if not sink.wait_to_start():
            return "stopped"
        if sink.lost():
            return "lost"
        outcome = _run_trial(station, sink, index)
        if sink.lost():
            return "lost"
        if outcome == "stopped":
            return "stopped"
        if outcome == "aborted":
            continue
        index += 1
        if index < end:
            sink.rest(float(station.protocol.rest_s))
    return "completed"


def run_batch(station: BaseStation) -> list[TrialResult]:
    """Run the station's whole plan as fast as possible; every trial's result."""
    sink = BatchSink()
    run_session(station, sink)
    return sink.results


def _run_trial(station: BaseStation, sink: SessionSink, index: int) -> TrialOutcome:
    with sink.guard():
        station.begin_trial(index)
    sink.trial_started(index)
    events: list[SafetyEvent] = []
    while True:
        tick: Tick | None = None
        tripped = False
        with sink.guard():
            state = sink.sink_state()
            if state == RUNNING:
                if station.trial_finished:
                    break
                tick = station.tick()
                tripped = station.estopped
                if tripped:
                    sink.on_trip(station)
            elif state in (HELD, STOPPING):
                station.abort_trial()
        if sink.lost() or state == STOPPING:
            return "stopped"
        if state == HELD:
            sink.trial_aborted(index)
            return "aborted"
        if tick is None:  # paused
            sink.wait_while_paused()
            continue
        events.extend(tick.events)
        sink.on_tick(index, tick, tripped)
    with sink.guard():
        result = station.end_trial()
    sink.trial_ended(station, result, events)
    return "done"

"""The session process: one station, its trials, its 3-D view and its control endpoint.

Started by the supervisor (``backend.worker.supervisor``) in its own process. It
holds the session's lease, commits each trial as soon as it ends, and obeys the
control commands that arrive over the bus. The trials run in the one session loop,
``sim.runner.run_session``; :class:`SessionRun` is its sink (pacing, pause, e-stop,
telemetry, commits). Safety lives in the station itself (``sim.safety``); here the
e-stop is latched in the station under the same lock that guards a control tick,
so no tick computed before the e-stop can apply its commands after it. Every
status change goes through ``backend.sessions.lifecycle``.
"""

from __future__ import annotations

import gc
import io
import logging
import os
import signal
import sys
import threading
import time
import traceback
from collections import Counter
from collections.abc import Callable
from concurrent.futures import Future, ThreadPoolExecutor
from multiprocessing.connection import Connection
from multiprocessing.connection import wait as wait_for_connections
from typing import Any, cast, get_args

import numpy as np
from sqlalchemy import select, update
from sqlalchemy.exc import OperationalError

from backend.config import Settings, get_settings
from backend.db import get_sessionmaker, utcnow
from backend.identification import service as identification
from backend.metrics import count_lease, count_safety_trip
from backend.observability import configure_logging, request_note
from backend.patients.models import Patient
from backend.sessions import lifecycle
from backend.sessions.models import RehabSession, SessionEvent, Trial
from backend.sessions.schemas import Command
from backend.worker import lease
from backend.worker.bus import Ack, SessionEndpoint
from backend.worker.bus import new_secret as bus_secret
from backend.worker.timing import TickTiming
from sim import samples as sample_codec
from sim.kinds import get_kind
from sim.patient import ArmAnthropometrics
from sim.runner import HELD, RUNNING, STOPPING, SessionSink, SinkState, run_session
from sim.safety import SafetyEvent
from sim.station import BaseStation, Tick, TrialResult

log = logging.getLogger(__name__)


def encode_state(state: dict[str, Any]) -> bytes:
    """Controller memory (arrays of any shape) as compressed ``.npz`` bytes."""
    buf = io.BytesIO()
    arrays: dict[str, Any] = {k: np.asarray(v) for k, v in state.items()}
    np.savez_compressed(buf, allow_pickle=False, **arrays)
    return buf.getvalue()


def decode_state(blob: bytes) -> dict[str, Any]:
    with np.load(io.BytesIO(blob), allow_pickle=False) as npz:
        return {k: npz[k] for k in npz.files}


TELEMETRY_HZ = 20.0
CONTROL_SWITCH_INTERVAL_S = 0.0005
BATCH_VIEW_HZ = 10.0
# live 3-D view rate: smooth to the eye, and it keeps the GIL free for control commands
LIVE_VIEW_HZ = 20.0

COMMANDS: tuple[str, ...] = get_args(Command)
#: how often the guard checks the three conditions motion depends on, s
GUARD_PERIOD_S = 0.05
#: stop this long before the lease would lapse (the renewal runs every second)
LEASE_MARGIN_S = 1.0
#: causes after which the session ends ``interrupted`` and the process exits
ENDING_CAUSES = ("server shutdown", "worker lost")
#: the process's own state while it holds the session: a live status, or "stopping"
#: once a stop was accepted (the session ends ``stopped`` when the loop returns)
_SINK_STATE: dict[str, SinkState] = {
    "running": RUNNING,
    "paused": "paused",
    "estopped": HELD,
    "stopping": STOPPING,
}


class SessionRun(SessionSink):
    def __init__(
        self,
        session_id: int,
        worker_id: str,
        settings: Settings,
        parent: Connection | None = None,
    ) -> None:
        self.session_id = session_id
        self.parent = parent  # the supervisor's pipe: EOF when the worker is gone
        self._ending: str | None = None  # a cause of ENDING_CAUSES once one happened
        self._bus_down = False
        self._lease_ok_at = time.monotonic()
        self.stop_cause: str | None = None  # the last protective stop's cause
        self.worker_id = worker_id
        self.settings = settings
        self.db = get_sessionmaker()
        self.state = "running"
        self.lock = threading.Lock()  # guards state and every station tick
        self.wake = threading.Event()
        self.done = threading.Event()
        self._lost = threading.Event()
        self.trials_done = 0
        self.trial_index: int | None = None
        self.station: BaseStation
        self.viewer: Any = None
        self.streamer: Any = None
        self.secret = bus_secret()
        self.endpoint = SessionEndpoint(
            session_id, settings.redis_url, settings.viser_bind_host, self.secret
        )
        # status changes reach the database in the order they happened, on one thread,
        # retried while the database is down; an e-stop is acknowledged before its row
        self._recorder = ThreadPoolExecutor(max_workers=1, thread_name_prefix="recorder")

    # ------------------------------------------------------------------ setup / teardown

    def setup(self) -> None:
        with self.db() as db:
            row = db.get(RehabSession, self.session_id)
            assert row is not None, f"session {self.session_id} vanished"
            patient = db.get(Patient, row.patient_id)
            assert patient is not None
            kind = get_kind(row.kind)
            protocol = kind.validate(row.protocol)
            arm = ArmAnthropometrics(
                upper_arm_length_m=patient.upper_arm_length_m,
                forearm_length_m=patient.forearm_length_m,
            )
            self.pacing = row.pacing
            self.trials_total = row.trials_total
            self.trials_done = row.trials_done
            state_blob = row.controller_state
            self.patient_id = row.patient_id
            self.kind = row.kind
            context = identification.station_context(
                db=db,
                patient_id=row.patient_id,
                kind=row.kind,
                session_id=self.session_id,
                warm_start=bool(getattr(protocol, "ilc_warm_start", False)),
            )
        self.station = kind.build(protocol, arm, context=context)
        # a fresh session records what its learning starts from (the ILC warm start); a
        # resumed one takes its own memory back, which replaces whatever the context gave
        warm_start_notes = [] if state_blob else list(self.station.warm_start_notes)
        if state_blob:
            self.station.set_state(decode_state(state_blob))
        planned = self.station.planned_trials
        if planned != self.trials_total:  # e.g. a stored muscle model went out of date
            self.trials_total = planned
            with self.db() as db:
                db.execute(
                    update(RehabSession)
                    .where(RehabSession.id == self.session_id)
                    .values(trials_total=planned)
                )
                db.commit()
        viewer_address = self._start_viewer()
        control_address = self.endpoint.start(self.on_control)
        advertised = None
        if control_address:
            advertised = f"{self.settings.advertised_host}:{control_address.rpartition(':')[2]}"
        with self.db() as db:
            db.execute(
                update(RehabSession)
                .where(RehabSession.id == self.session_id)
                .values(
                    process_pid=os.getpid(),
                    viewer_address=viewer_address,
                    control_address=advertised,
                    control_secret=self.secret,
                    error_unit=self.station.error_unit,
                )
            )
            db.add(
                SessionEvent(
                    session_id=self.session_id,
                    kind="started",
                    detail=(
                        f"worker {self.worker_id}, pid {os.getpid()}, "
                        f"from trial {self.trials_done + 1}"
                    ),
                )
            )
            for note in warm_start_notes:
                db.add(
                    SessionEvent(
                        session_id=self.session_id,
                        kind=identification.WARM_START_EVENT,
                        detail=note,
                    )
                )
            db.commit()
            self._become_ready(db)

    def _become_ready(self, db: Any) -> None:
        """``starting`` -> ``running`` now that commands reach us; honour what came before.

        An e-stop sent while the session was starting made the row ``estopped``: the
        session then begins held, with every command zeroed. A stop ends it unstarted.
        """
        if lifecycle.transition(
            db=db, session_id=self.session_id, event="ready", worker_id=self.worker_id
        ):
            return
        status = db.scalar(select(RehabSession.status).where(RehabSession.id == self.session_id))
        if status == "estopped":
            with self.lock:
                self.station.estop()
                self.state = "estopped"
            log.warning("session %s: e-stopped while starting; begins held", self.session_id)
        elif status == "paused":
            self.state = "paused"
        else:  # stopped, interrupted or taken by another worker: nothing may move
            log.warning("session %s is %s: not starting", self.session_id, status)
            self._lost.set()

    def _start_viewer(self) -> str | None:
        try:
            import viser

            from sim.viz import SceneStreamer, frame_camera

            self.viewer = viser.ViserServer(
                host=self.settings.viser_bind_host, port=0, verbose=False
            )
            self.viewer.gui.configure_theme(
                control_layout="collapsible", show_share_button=False, show_logo=False
            )
            frame_camera(self.viewer, self.station.body_poses())
            self.streamer = SceneStreamer(self.viewer, self.station, self.station.model)
            return f"{self.settings.advertised_host}:{self.viewer.get_port()}"
        except Exception:  # the session runs without its 3-D view rather than not at all
            log.exception("session %s: viewer failed to start", self.session_id)
            self.viewer = self.streamer = None
            return None

    def teardown(self) -> None:
        self.endpoint.close()
        self._recorder.shutdown(wait=False, cancel_futures=False)
        if self.viewer is not None:
            try:
                self.viewer.stop()
            except Exception:
                log.exception("viewer stop failed")

    # ------------------------------------------------------------------ control

    def on_control(self, command: str, user_id: int | None = None) -> Ack:
        """Called from the bus thread for each authenticated command; returns the ack."""
        by = (f" (user {user_id})" if user_id is not None else "") + request_note()
        received_at = time.time()
        if command not in COMMANDS:
            return {"ok": False, "error": f"unknown command {command!r}", "status": self.state}
        event = cast(lifecycle.Event, command)  # every command is a lifecycle event
        with self.lock:
            current = self.state
            allowed = lifecycle.sources(event)
            if current not in allowed:
                live = ", ".join(s for s in allowed if s in lifecycle.LIVE_STATUSES) or "none"
                return {
                    "ok": False,
                    "status": self._public_state(),
                    "error": f"cannot {command} a session that is {current} (allowed from: {live})",
                }
            zeroed_at = None
            read_back: dict[str, float] | None = None
            if command == "estop":
                self.station.estop()  # zeroes every command now; no tick is in flight
                # the evidence: the commands on the plant, read back after zeroing
                read_back = self.station.read_back_commands()
                if all(v == 0.0 for v in read_back.values()):
                    zeroed_at = time.time()
                else:
                    log.error("session %s: commands not zero after e-stop", self.session_id)
            elif command == "reset":
                self.station.reset_estop()
            self.state = "stopping" if command == "stop" else lifecycle.target(event)
        self.wake.set()
        if command == "estop":
            # acknowledged at once with the read-back; the row follows (retried if the
            # database is down), in order before any later command's row
            self._record(event, f"e-stop pressed{by}: stimulation and motors zeroed", wait=False)
        elif command == "stop":
            self._event("stop", f"stop{by}")
            self.done.wait(10.0)
        else:
            self._record(event, f"{command}{by}")
        ack: Ack = {"ok": True, "status": self._public_state()}
        if read_back is not None:
            ack["commands"] = read_back
            ack["received_at"] = received_at
        if zeroed_at is not None:
            ack["zeroed_at"] = zeroed_at
        return ack

    def _public_state(self) -> str:
        return "stopped" if self.state == "stopping" else self.state

    def _record(self, event: lifecycle.Event, detail: str, *, wait: bool = True) -> Future[None]:
        """A status change of a held session (fenced by this worker), and its event.

        Written by the one recorder thread, in order, retried while the database is down
        (and given up when the lease is lost). ``wait`` blocks until it is written.
        """

        def write() -> None:
            with self.db() as db:
                lifecycle.transition(
                    db=db,
                    session_id=self.session_id,
                    event=event,
                    worker_id=self.worker_id,
                    commit=False,
                )
                db.add(SessionEvent(session_id=self.session_id, kind=event, detail=detail))
                db.commit()

        def record() -> None:
            self._retry(f"status {lifecycle.target(event)}", write)
            self.endpoint.publish(
                {
                    "type": "status",
                    "status": lifecycle.target(event),
                    "trials_done": self.trials_done,
                }
            )

        future = self._recorder.submit(record)
        if wait:
            future.result()
        return future

    def _records_written(self) -> None:
        """Wait until every status change submitted so far is in the database."""
        self._recorder.submit(lambda: None).result()

    # ------------------------------------------------------------------ lease

    def _lease_loop(self) -> None:
        while not self.done.is_set():
            started = time.monotonic()
            try:
                with self.db() as db:
                    ok = lease.renew(
                        db=db,
                        session_id=self.session_id,
                        worker_id=self.worker_id,
                        lease_s=self.settings.lease_s,
                    )
            except Exception as exc:  # the guard stops the session before the lease lapses
                log.warning("session %s: lease renewal failed: %s", self.session_id, exc)
                self.done.wait(1.0)
                continue
            if not ok:
                count_lease("lost")
                self.protective_stop("lease lost")
                return
            self._lease_ok_at = started
            count_lease("renewed")
            self.done.wait(1.0)

    # ------------------------------------------------------------------ the guard

    def _guard_loop(self) -> None:
        """Motion and stimulation go on only while the worker, the bus and the lease hold."""
        while not self.done.is_set():
            cause = self._fault()
            if cause is not None:
                self.protective_stop(cause)
                if cause != "bus lost":
                    return
            if self.parent is not None:  # wakes at once on a message or the pipe's EOF
                wait_for_connections([self.parent], timeout=GUARD_PERIOD_S)
            else:
                time.sleep(GUARD_PERIOD_S)

    def _fault(self) -> str | None:
        if self.parent is not None:
            try:
                if self.parent.poll(0):
                    message = self.parent.recv()
                    if isinstance(message, tuple) and message[:1] == ("shutdown",):
                        return str(message[1])
            except (EOFError, OSError):
                return "worker lost"
        if time.monotonic() - self._lease_ok_at > self.settings.lease_s - LEASE_MARGIN_S:
            return "lease lost"
        up = self.endpoint.alive()
        if not up and not self._bus_down:
            self._bus_down = True
            return "bus lost"
        if up and self._bus_down:
            self._bus_down = False
            log.info("session %s: bus back; reset, then resume, to go on", self.session_id)
        return None

    def protective_stop_soon(self, cause: str) -> None:
        """From a signal handler: stop now on a thread of its own (no lock waits here)."""
        threading.Thread(target=self.protective_stop, args=(cause,), daemon=True).start()

    def protective_stop(self, cause: str) -> None:
        """Zero every command and hold; record the cause. Never waits on the database first."""
        with self.lock:
            self.station.estop()
            zeroed_at = utcnow()  # stamped on the event: the bench reads the latency off it
            if cause in ENDING_CAUSES:
                self._ending = self._ending or cause
            if cause == "lease lost":
                self._lost.set()
            if self.state != "stopping":
                self.state = "estopped"
        self.wake.set()
        log.warning("session %s: protective stop: %s", self.session_id, cause)
        count_safety_trip(f"protective_stop_{cause}")
        self.stop_cause = cause
        if cause == "lease lost":
            return  # fencing: another worker may hold the session now; write nothing
        try:
            with self.db() as db:
                lifecycle.transition(
                    db=db,
                    session_id=self.session_id,
                    event="estop",
                    worker_id=self.worker_id,
                    only_from=("running", "paused"),
                    commit=False,
                )
                db.add(
                    SessionEvent(
                        session_id=self.session_id,
                        kind="protective_stop",
                        detail=f"{cause}: stimulation and motors zeroed",
                        at=zeroed_at,
                    )
                )
                db.commit()
        except Exception as exc:  # the stop is made; its record waits for the database
            log.warning("session %s: protective stop not recorded: %s", self.session_id, exc)

    # ------------------------------------------------------------------ the sink

    def guard(self) -> threading.Lock:
        return self.lock  # the lock itself: no generator per control tick

    def sink_state(self) -> SinkState:
        return _SINK_STATE[self.state]

    def lost(self) -> bool:
        return self._lost.is_set()

    def _wait_while(self, states: tuple[str, ...]) -> str:
        """Block while the state is in ``states``; return the state that ended the wait."""
        while True:
            with self.lock:
                state = self.state
            if state not in states or self._lost.is_set() or self._ending:
                return state
            self.wake.wait(0.5)
            self.wake.clear()

    def wait_to_start(self) -> bool:
        state = self._wait_while(("paused", "estopped"))
        return state != "stopping" and self._ending is None

    def wait_while_paused(self) -> None:
        self._wait_while(("paused",))
        self._timing = TickTiming(self.station.control_period_s)  # a pause is not lateness

    def on_trip(self, station: BaseStation) -> None:
        self.state = "estopped"  # under the lock: the runner discards the trial next

    def trial_started(self, index: int) -> None:
        self.trial_index = index
        self._started_at = utcnow()
        self._events: Counter[str] = Counter()

        def write() -> None:
            with self.db() as db:
                db.execute(
                    update(RehabSession)
                    .where(RehabSession.id == self.session_id)
                    .values(current_trial=index)
                )
                db.commit()

        self._retry(f"trial {index + 1} start", write)
        self._timing = TickTiming(self.station.control_period_s)
        self._last_frame = 0.0

    def on_tick(self, index: int, tick: Tick, tripped: bool) -> None:
        for ev in tick.events:
            self._events[ev.cause] += 1
            if self._events[ev.cause] == 1:
                self._event(ev.cause, f"trial {index + 1} at {ev.t:.2f} s: {ev.detail}")
        if tripped:
            count_safety_trip(tick.events[-1].cause if tick.events else "station")
            self._record(
                "protective_stop", f"trial {index + 1}: protective stop; reset to continue"
            )
            return
        live = self.pacing == "live"
        now = time.monotonic()
        if now - self._last_frame >= 1.0 / TELEMETRY_HZ:
            self._last_frame = now
            self.endpoint.publish(
                self._frame(
                    phase=tick.phase,
                    t=tick.t,
                    error=tick.error,
                    commands=tick.commands,
                    telemetry=tick.telemetry,
                )
            )
        if live:
            self._timing.pace(self._sleep)

    def _sleep(self, seconds: float) -> None:
        self.wake.wait(seconds)
        self.wake.clear()

    def _view_loop(self) -> None:
        """The 3-D view, off the control thread: poses copied under the lock, sent outside."""
        view_hz = LIVE_VIEW_HZ if self.pacing == "live" else BATCH_VIEW_HZ
        while not self.done.wait(1.0 / view_hz):
            if self.streamer is None:
                return
            with self.lock:
                poses = self.station.body_poses()
                ref = self.station.reference_position()
                score = self.station.score_text()
            try:
                self.streamer.show(poses, ref)
                self.streamer.show_score(score)
            except Exception:  # the view never stops the session
                log.exception("session %s: view update failed", self.session_id)

    def trial_ended(
        self, station: BaseStation, result: TrialResult, events: list[SafetyEvent]
    ) -> None:
        with self.lock:
            state_blob = encode_state(station.get_state())
        timing = self._timing.summary() if self.pacing == "live" else None
        self._commit_trial(result, self._started_at, state_blob, self._events, timing)

    def rest(self, seconds: float) -> None:
        if self.pacing != "live" or seconds <= 0:
            return
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            with self.lock:
                if self.state != "running":
                    return
            self.endpoint.publish(
                self._frame(phase="rest", t=0.0, error=0.0, commands={}, telemetry={})
            )
            self.wake.wait(min(0.2, max(0.0, end - time.monotonic())))
            self.wake.clear()

    # ------------------------------------------------------------------ the trials

    def run(self) -> None:
        # the lease clock starts from a renewal now, not from before the (slow) setup
        with self.db() as db:
            if lease.renew(
                db=db,
                session_id=self.session_id,
                worker_id=self.worker_id,
                lease_s=self.settings.lease_s,
            ):
                self._lease_ok_at = time.monotonic()
            elif not self._lost.is_set():
                self.protective_stop("lease lost")
        threading.Thread(target=self._lease_loop, name="lease", daemon=True).start()
        threading.Thread(target=self._guard_loop, name="guard", daemon=True).start()
        threading.Thread(target=self._view_loop, name="view", daemon=True).start()
        outcome = run_session(self.station, self, start=self.trials_done, stop=self.trials_total)
        self._finish(outcome)

    def _frame(
        self,
        *,
        phase: str,
        t: float,
        error: float,
        commands: dict[str, float],
        telemetry: dict[str, float],
    ) -> dict[str, Any]:
        return {
            "type": "frame",
            "trial": self.trial_index,
            "phase": phase,
            "t": round(t, 4),
            "error": error,
            "commands": commands,
            "telemetry": telemetry,
            "status": self._public_state(),
            "trials_done": self.trials_done,
        }

    def _event(self, kind: str, detail: str) -> None:
        def write() -> None:
            with self.db() as db:
                db.add(SessionEvent(session_id=self.session_id, kind=kind, detail=detail))
                db.commit()

        self._retry(f"event {kind}", write)

    def _retry(self, what: str, write: Callable[[], None]) -> None:
        """Run a database ``write``; while the database is down, retry it with back-off.

        What is being written stays in memory meanwhile. The session goes on only while
        its lease holds: when the lease would lapse, the guard stops it (rule 1) and
        this gives up, so the trial is not committed and ``resume`` runs it again.
        """
        delay = 0.1
        while True:
            try:
                write()
                return
            except OperationalError as exc:
                if self._lost.is_set():
                    raise
                log.warning(
                    "session %s: %s not written yet (%s); retrying", self.session_id, what, exc.orig
                )
                self.done.wait(delay)
                delay = min(1.0, 2 * delay)

    def _commit_trial(
        self,
        result: TrialResult,
        started_at: Any,
        state_blob: bytes,
        events: Counter[str],
        timing: dict[str, float] | None,
    ) -> None:
        ended_at = utcnow()
        self._retry(
            f"trial {result.index + 1}",
            lambda: self._write_trial(result, started_at, ended_at, state_blob, events, timing),
        )
        self.trials_done = result.index + 1
        self.endpoint.publish(
            {"type": "status", "status": self._public_state(), "trials_done": self.trials_done}
        )

    def _write_trial(
        self,
        result: TrialResult,
        started_at: Any,
        ended_at: Any,
        state_blob: bytes,
        events: Counter[str],
        timing: dict[str, float] | None,
    ) -> None:
        with self.db() as db:
            row = trial_row(self.session_id, self.station, result, started_at, ended_at)
            row.timing = timing
            db.add(row)
            if timing is not None and timing["missed_deadlines"] > 0:
                db.add(
                    SessionEvent(
                        session_id=self.session_id,
                        kind="missed_deadlines",
                        detail=(
                            f"trial {result.index + 1}: {timing['missed_deadlines']:.0f} control "
                            f"ticks later than one period (lateness p99 "
                            f"{timing['lateness_p99_ms']:.1f} ms, max "
                            f"{timing['lateness_max_ms']:.1f} ms)"
                        ),
                    )
                )
            for cause, n in events.items():
                if n > 1:
                    db.add(
                        SessionEvent(
                            session_id=self.session_id,
                            kind=cause,
                            detail=f"trial {result.index + 1}: {n} control periods",
                        )
                    )
            db.execute(
                update(RehabSession)
                .where(RehabSession.id == self.session_id)
                .values(trials_done=result.index + 1, controller_state=state_blob)
            )
            store_patient_outputs(
                db=db,
                station=self.station,
                result=result,
                patient_id=self.patient_id,
                kind=self.kind,
                session_id=self.session_id,
            )
            db.commit()

    def _finish(self, outcome: str) -> None:
        if outcome == "lost" or self._lost.is_set():
            self.done.set()
            return
        if self._ending is not None:
            self._interrupt(self._ending)
            return
        event: lifecycle.Event = "complete" if outcome == "completed" else "stop"
        status = lifecycle.target(event)
        self._records_written()

        def write() -> None:
            with self.db() as db:
                self._end_transition(db, event, status)

        self._retry(f"status {status}", write)
        self.endpoint.publish({"type": "status", "status": status, "trials_done": self.trials_done})
        self.done.set()

    def _end_transition(self, db: Any, event: lifecycle.Event, status: str) -> None:
        lifecycle.transition(
            db=db,
            session_id=self.session_id,
            event=event,
            worker_id=self.worker_id,
            values={
                "finished_at": utcnow(),
                "lease_until": None,
                "current_trial": None,
                "viewer_address": None,
                "control_address": None,
            },
            note=f"{self.trials_done} of {self.trials_total} trials",
            event_kind=status,
        )

    def _interrupt(self, cause: str) -> None:
        """End the session ``interrupted`` with ``cause``; ``resume`` continues it later."""
        with self.db() as db:
            lifecycle.transition(
                db=db,
                session_id=self.session_id,
                event="interrupt",
                worker_id=self.worker_id,
                values={
                    "detail": cause,
                    "lease_until": None,
                    "current_trial": None,
                    "viewer_address": None,
                    "control_address": None,
                },
                note=f"{cause}; {self.trials_done} of {self.trials_total} trials kept",
                event_kind="interrupted",
            )
        self.endpoint.publish(
            {"type": "status", "status": "interrupted", "trials_done": self.trials_done}
        )
        self.done.set()


def trial_row(
    session_id: int, station: BaseStation, result: TrialResult, started_at: Any, ended_at: Any
) -> Trial:
    """The database row of a finished trial."""
    return Trial(
        session_id=session_id,
        index=result.index,
        label=result.label,
        block=result.block,
        task=result.task,
        rms_error=float(result.rms_error),
        error_unit=station.error_unit,
        joint_rms_error={k: float(v) for k, v in result.joint_rms_error.items()},
        metrics={k: float(v) for k, v in result.metrics.items()},
        duration_s=float(result.duration_s),
        started_at=started_at,
        ended_at=ended_at,
        sample_schema={k: list(v) for k, v in station.sample_schema.items()},
        samples=sample_codec.encode(cast(Any, result.samples)),
    )


def store_patient_outputs(
    *,
    db: Any,
    station: BaseStation,
    result: TrialResult,
    patient_id: int,
    kind: str,
    session_id: int,
) -> None:
    """What a trial leaves the patient: a fitted muscle model and the recovery state."""
    model = station.identified_model
    if result.label == "identification" and model is not None:
        identification.record(db=db, patient_id=patient_id, session_id=session_id, model=model)
    recovery = station.recovery_state
    if recovery is not None:
        identification.save_recovery(
            db=db, patient_id=patient_id, kind=kind, session_id=session_id, state=recovery
        )


def main(session_id: int, worker_id: str, parent: Connection | None = None) -> None:
    # The control listener must get the GIL at once when an e-stop arrives, not after
    # the default 5 ms switch interval of whichever thread (loop, viser) holds it.
    sys.setswitchinterval(CONTROL_SWITCH_INTERVAL_S)
    configure_logging("session")
    settings = get_settings()
    run = SessionRun(session_id, worker_id, settings, parent)
    # Ctrl+C reaches the whole process group: the worker stops this session through the
    # pipe, with its cause. SIGTERM sent to this process alone is a shutdown too.
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, lambda _sig, _frame: run.protective_stop_soon("server shutdown"))
    try:
        run.setup()
        # Freeze what setup loaded (MuJoCo, viser, the station) so the collector's
        # occasional full passes stay short: a pause here would delay an e-stop.
        gc.collect()
        gc.freeze()
        run.run()
    except Exception as exc:
        log.exception("session %s failed", session_id)
        with get_sessionmaker()() as db:
            lifecycle.transition(
                db=db,
                session_id=session_id,
                event="fail",
                values={
                    "finished_at": utcnow(),
                    "lease_until": None,
                    "detail": f"{type(exc).__name__}: {exc}"[:2000],
                },
                note=traceback.format_exc()[-4000:],
                event_kind="failed",
            )
    finally:
        run.done.set()
        run.teardown()

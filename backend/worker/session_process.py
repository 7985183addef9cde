"""The session process: one station, its trials, its 3-D view and its control endpoint.

Started by the supervisor (``backend.worker.supervisor``) in its own process. It
holds the session's lease, commits each trial as soon as it ends, and obeys the
control commands that arrive over the bus. Safety lives in the station itself
(``sim.safety``); here the e-stop is latched in the station under the same lock
that guards a control tick, so no tick computed before the e-stop can apply its
commands after it.
"""

from __future__ import annotations

import gc
import io
import logging
import os
import sys
import threading
import time
import traceback
from collections import Counter
from typing import Any

import numpy as np
from sqlalchemy import update

from backend.config import Settings, get_settings
from backend.db import get_sessionmaker, utcnow
from backend.identification import service as identification
from backend.patients.models import Patient
from backend.sessions.models import RehabSession, SessionEvent, Trial
from backend.worker import lease
from backend.worker.bus import Ack, SessionEndpoint
from sim import samples as sample_codec
from sim.patient import ArmAnthropometrics
from sim.station import Station
from sim.stations import PROTOCOLS, make_station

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

# which command fits which state, and where it leads
TRANSITIONS: dict[str, dict[str, str]] = {
    "pause": {"running": "paused"},
    "resume": {"paused": "running"},
    "stop": {"running": "stopping", "paused": "stopping", "estopped": "stopping"},
    "estop": {"running": "estopped", "paused": "estopped", "estopped": "estopped"},
    "reset": {"estopped": "paused"},
}


class SessionRun:
    def __init__(self, session_id: int, worker_id: str, settings: Settings) -> None:
        self.session_id = session_id
        self.worker_id = worker_id
        self.settings = settings
        self.db = get_sessionmaker()
        self.state = "running"
        self.lock = threading.Lock()  # guards state and every station tick
        self.wake = threading.Event()
        self.done = threading.Event()
        self.lost = threading.Event()
        self.trials_done = 0
        self.trial_index: int | None = None
        self.station: Station
        self.viewer: Any = None
        self.streamer: Any = None
        self.endpoint = SessionEndpoint(session_id, settings.redis_url, settings.viser_bind_host)

    # ------------------------------------------------------------------ setup / teardown

    def setup(self) -> None:
        with self.db() as db:
            row = db.get(RehabSession, self.session_id)
            assert row is not None, f"session {self.session_id} vanished"
            patient = db.get(Patient, row.patient_id)
            assert patient is not None
            protocol = PROTOCOLS[row.kind].model_validate(row.protocol)
            arm = ArmAnthropometrics(
                upper_arm_length_m=patient.upper_arm_length_m,
                forearm_length_m=patient.forearm_length_m,
            )
            self.pacing = row.pacing
            self.trials_total = row.trials_total
            self.trials_done = row.trials_done
            self.rest_s = float(getattr(protocol, "rest_s", 0.0))
            state_blob = row.controller_state
            self.patient_id = row.patient_id
            self.kind = row.kind
            context = identification.station_context(
                db=db, patient_id=row.patient_id, kind=row.kind
            )
        self.station = make_station(
            row.kind, protocol, arm, seed=int(getattr(protocol, "seed", 0)), context=context
        )
        if state_blob:
            self.station.set_state(decode_state(state_blob))
        planned = self.station.planned_trials  # optional hook: identification, unassisted trials
        if planned is not None and planned != self.trials_total:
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
            db.commit()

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
            self.streamer = SceneStreamer(self.viewer, self.station, self.station.model)  # type: ignore[attr-defined]
            return f"{self.settings.advertised_host}:{self.viewer.get_port()}"
        except Exception:  # the session runs without its 3-D view rather than not at all
            log.exception("session %s: viewer failed to start", self.session_id)
            self.viewer = self.streamer = None
            return None

    def teardown(self) -> None:
        self.endpoint.close()
        if self.viewer is not None:
            try:
                self.viewer.stop()
            except Exception:
                log.exception("viewer stop failed")

    # ------------------------------------------------------------------ control

    def on_control(self, command: str) -> Ack:
        """Called from the bus thread for each command; returns the ack."""
        received_at = time.time()
        if command not in TRANSITIONS:
            return {"ok": False, "error": f"unknown command {command!r}", "status": self.state}
        with self.lock:
            current = self.state
            target = TRANSITIONS[command].get(current)
            if target is None:
                allowed = ", ".join(sorted(TRANSITIONS[command])) or "none"
                return {
                    "ok": False,
                    "status": current,
                    "error": (
                        f"cannot {command} a session that is {current} (allowed from: {allowed})"
                    ),
                }
            zeroed_at = None
            if command == "estop":
                self.station.estop()  # zeroes every command now; no tick is in flight
                zeroed_at = time.time()
                if not self.station.commands_zeroed():
                    log.error("session %s: commands not zero after e-stop", self.session_id)
            elif command == "reset":
                self.station.reset_estop()
            self.state = target
        self.wake.set()
        if command == "estop":
            self._record_status(
                "estopped", "estop", "e-stop pressed: stimulation and motors zeroed"
            )
        elif command == "stop":
            self.done.wait(10.0)
        elif target in ("paused", "running"):
            self._record_status(target, command, "")
        ack: Ack = {"ok": True, "status": self._public_state()}
        if zeroed_at is not None:
            ack["zeroed_at"] = zeroed_at
            ack["received_at"] = received_at
        return ack

    def _public_state(self) -> str:
        return "stopped" if self.state == "stopping" else self.state

    def _record_status(self, status: str, kind: str, detail: str) -> None:
        with self.db() as db:
            db.execute(
                update(RehabSession)
                .where(RehabSession.id == self.session_id, RehabSession.worker_id == self.worker_id)
                .values(status=status)
            )
            db.add(SessionEvent(session_id=self.session_id, kind=kind, detail=detail))
            db.commit()
        self.endpoint.publish({"type": "status", "status": status, "trials_done": self.trials_done})

    # ------------------------------------------------------------------ lease

    def _lease_loop(self) -> None:
        while not self.done.wait(1.0):
            try:
                with self.db() as db:
                    ok = lease.renew(
                        db=db,
                        session_id=self.session_id,
                        worker_id=self.worker_id,
                        lease_s=self.settings.lease_s,
                    )
            except Exception:
                log.exception("lease renewal failed")
                continue
            if not ok:
                log.warning("session %s: lease lost; stopping without writing", self.session_id)
                self.lost.set()
                with self.lock:
                    self.station.estop()
                self.wake.set()
                return

    # ------------------------------------------------------------------ the trials

    def _wait_while(self, states: tuple[str, ...]) -> str:
        """Block while the state is in ``states``; return the state that ended the wait."""
        while True:
            with self.lock:
                state = self.state
            if state not in states or self.lost.is_set():
                return state
            self.wake.wait(0.5)
            self.wake.clear()

    def run(self) -> None:
        threading.Thread(target=self._lease_loop, name="lease", daemon=True).start()
        period = self.station.control_period_s
        index = self.trials_done
        while index < self.trials_total:
            if self._wait_while(("paused", "estopped")) == "stopping" or self.lost.is_set():
                break
            result = self._run_trial(index, period)
            if result == "stop" or self.lost.is_set():
                break
            if result == "aborted":
                continue
            index += 1
            if index < self.trials_total and self.pacing == "live" and self.rest_s > 0:
                self._rest(self.rest_s)
        self._finish()

    def _rest(self, seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            with self.lock:
                if self.state != "running":
                    return
            self.endpoint.publish(self._frame(phase="rest", t=0.0, error=0.0, commands={}))
            self.wake.wait(min(0.2, max(0.0, end - time.monotonic())))
            self.wake.clear()

    def _frame(
        self, *, phase: str, t: float, error: float, commands: dict[str, float]
    ) -> dict[str, Any]:
        return {
            "type": "frame",
            "trial": self.trial_index,
            "phase": phase,
            "t": round(t, 4),
            "error": error,
            "commands": commands,
            "status": self._public_state(),
            "trials_done": self.trials_done,
        }

    def _run_trial(self, index: int, period: float) -> str:
        station = self.station
        self.trial_index = index
        with self.lock:
            station.begin_trial(index)
        started_at = utcnow()
        with self.db() as db:
            db.execute(
                update(RehabSession)
                .where(RehabSession.id == self.session_id)
                .values(current_trial=index)
            )
            db.commit()
        live = self.pacing == "live"
        events: Counter[str] = Counter()
        next_tick = time.monotonic()
        last_frame = last_view = 0.0
        while True:
            with self.lock:
                state = self.state
                if state == "running":
                    if station.trial_finished:
                        break
                    tick = station.tick()
                    tripped = station.estopped
                    if tripped:
                        self.state = "estopped"
                elif state in ("estopped", "stopping"):
                    station.abort_trial()
            if self.lost.is_set():
                return "stop"
            if state == "stopping":
                return "stop"
            if state == "estopped":
                return "aborted"
            if state == "paused":
                self._wait_while(("paused",))
                next_tick = time.monotonic()
                continue
            for ev in tick.events:
                events[ev.cause] += 1
                if events[ev.cause] == 1:
                    self._event(ev.cause, f"trial {index + 1} at {ev.t:.2f} s: {ev.detail}")
            if tripped:
                self._record_status(
                    "estopped",
                    "protective_stop",
                    f"trial {index + 1}: protective stop; reset to continue",
                )
                continue
            now = time.monotonic()
            if now - last_frame >= 1.0 / TELEMETRY_HZ:
                last_frame = now
                self.endpoint.publish(
                    self._frame(
                        phase=tick.phase, t=tick.t, error=tick.error, commands=tick.commands
                    )
                )
            view_hz = LIVE_VIEW_HZ if live else BATCH_VIEW_HZ
            if self.streamer is not None and now - last_view >= 1.0 / view_hz:
                last_view = now
                self.streamer.update()
            if live:
                next_tick += period
                delay = next_tick - time.monotonic()
                if delay > 0:
                    self.wake.wait(delay)
                    self.wake.clear()
                elif delay < -1.0:
                    next_tick = time.monotonic()  # fell far behind; do not burst
        with self.lock:
            result = station.end_trial()
            state_blob = encode_state(station.get_state())
        self._commit_trial(result, started_at, state_blob, events)
        return "done"

    def _event(self, kind: str, detail: str) -> None:
        with self.db() as db:
            db.add(SessionEvent(session_id=self.session_id, kind=kind, detail=detail))
            db.commit()

    def _commit_trial(
        self, result: Any, started_at: Any, state_blob: bytes, events: Counter[str]
    ) -> None:
        with self.db() as db:
            db.add(
                Trial(
                    session_id=self.session_id,
                    index=result.index,
                    label=result.label,
                    rms_error=float(result.rms_error),
                    error_unit=self.station.error_unit,
                    joint_rms_error={k: float(v) for k, v in result.joint_rms_error.items()},
                    metrics={k: float(v) for k, v in result.metrics.items()},
                    duration_s=float(result.duration_s),
                    started_at=started_at,
                    ended_at=utcnow(),
                    sample_schema={k: list(v) for k, v in self.station.sample_schema.items()},
                    samples=sample_codec.encode(result.samples),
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
            self._store_patient_outputs(db, result)
            db.commit()
        self.trials_done = result.index + 1
        self.endpoint.publish(
            {"type": "status", "status": self._public_state(), "trials_done": self.trials_done}
        )

    def _store_patient_outputs(self, db: Any, result: Any) -> None:
        """Optional station hooks: a fitted muscle model and the patient's recovery state."""
        model = self.station.identified_model
        if result.label == "identification" and model is not None:
            identification.record(
                db=db, patient_id=self.patient_id, session_id=self.session_id, model=model
            )
        recovery = self.station.recovery_state
        if recovery is not None:
            identification.save_recovery(
                db=db,
                patient_id=self.patient_id,
                kind=self.kind,
                session_id=self.session_id,
                state=recovery,
            )

    def _finish(self) -> None:
        if self.lost.is_set():
            self.done.set()
            return
        with self.lock:
            status = "stopped" if self.state == "stopping" else "completed"
        with self.db() as db:
            db.execute(
                update(RehabSession)
                .where(RehabSession.id == self.session_id)
                .values(
                    status=status,
                    finished_at=utcnow(),
                    lease_until=None,
                    current_trial=None,
                    viewer_address=None,
                    control_address=None,
                )
            )
            db.add(
                SessionEvent(
                    session_id=self.session_id,
                    kind=status,
                    detail=f"{self.trials_done} of {self.trials_total} trials",
                )
            )
            db.commit()
        self.endpoint.publish({"type": "status", "status": status, "trials_done": self.trials_done})
        self.done.set()


def main(session_id: int, worker_id: str) -> None:
    # The control listener must get the GIL at once when an e-stop arrives, not after
    # the default 5 ms switch interval of whichever thread (loop, viser) holds it.
    sys.setswitchinterval(CONTROL_SWITCH_INTERVAL_S)
    logging.basicConfig(level=logging.INFO, format="%(asctime)s session-%(process)d %(message)s")
    settings = get_settings()
    run = SessionRun(session_id, worker_id, settings)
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
            db.execute(
                update(RehabSession)
                .where(RehabSession.id == session_id)
                .values(
                    status="failed",
                    finished_at=utcnow(),
                    lease_until=None,
                    detail=f"{type(exc).__name__}: {exc}"[:2000],
                )
            )
            db.add(
                SessionEvent(
                    session_id=session_id, kind="failed", detail=traceback.format_exc()[-4000:]
                )
            )
            db.commit()
    finally:
        run.done.set()
        run.teardown()

"""`rehab demo`: a demo site with five virtual chronic stroke patients and a full programme.

What it builds (printed as it goes, with a progress bar):

- site ``DEMO`` with a therapist and a researcher account (passwords printed once);
- five virtual chronic stroke patients of varied impairment (FMA-UE at baseline from
  about 12 to 45 of 66, like the seed's clinical trial of chronic patients), each drawn
  from the ``chronic_stroke`` population of :mod:`sim.population` (preset, seed and the
  overrides below stored on the patient record): DEMO-01 and DEMO-04 with a good
  prognosis (they recover well), DEMO-02 slow, DEMO-03 and DEMO-05 poor (they do not);
- baseline FMA-UE and ARAT, a programme of 18 sessions each run in batch pacing
  through the real station code in this process (``make_station``, then
  ``begin_trial`` / ``tick`` / ``end_trial`` as ``backend.worker.session_process``
  does, trials committed with the same models), and interim (after session 9) and
  discharge (after session 18) FMA-UE and ARAT derived from the virtual patient's
  recovered capacity. Every assessment is marked simulated (assessor
  ``simulated (rehab demo)``, ``[simulated]`` in its notes), and the reports and
  FHIR export say so.

Recovery: every station models recovery itself (``Station.recovery_state``:
``planar_fes``, ``exo3d_fes`` and ``planar_hybrid``, with ``sim.patient.RecoveryState``
whose recoverable share and slacking come from the patient's draw). It gets its stored
state and muscle model back through ``backend.identification.service.station_context``
each session, with the patient's virtual-patient record, and they are stored after each
trial, as the worker does; its reported ``voluntary_capacity`` drives the assessments. A
kind without ``recovery_state`` (a plug-in) falls back on the demo's own model (stated
here so nobody mistakes it for data): the voluntary capacity of patient p after session
k is ``c_k = c_0 + r_p (1 - c_0) (1 - exp(-k / 8))`` with ``c_0 = 1 - impairment`` and
``r_p`` the draw's recoverable share; the station of session k runs with
``impairment = 1 - c_k`` where its protocol has that field. Assessment totals:
``FMA-UE = 4 + 60 c^1.2`` and ``ARAT = 57 c^2`` (rounded, +-1 seeded noise).

Learning: each session's ILC starts from zero (the protocol's ``ilc_warm_start`` is off by
default; the sink stores the controllers' memory after every trial as the worker does, so
with it on ``station_context`` hands it to the next session, and an ``ilc_warm_start``
session event says per task what carried over and why; measured with it on, the
exoskeleton patients' assisted error rose, README).

Sessions are dated on a simulated schedule (three a week, ending today); trial
counts and durations are chosen so that the whole demo takes a few minutes on two
cores (see ``DEMO_PROTOCOL``).
"""

from __future__ import annotations

import math
import secrets
import sys
import time
import zlib
from collections import Counter
from dataclasses import dataclass
from datetime import UTC, date, datetime, timedelta
from typing import Any, TextIO

import numpy as np
from sqlalchemy import update
from sqlalchemy.orm import Session

from backend.audit import service as audit
from backend.auth.models import User
from backend.db import utcnow
from backend.sessions import lifecycle
from backend.sessions.models import RehabSession, SessionEvent
from backend.worker.session_process import encode_state, store_patient_outputs, trial_row
from sim.kinds import get_kind, kinds
from sim.patient import ArmAnthropometrics
from sim.population import PatientDraw, draw
from sim.runner import SessionSink
from sim.runner import run_session as run_session_loop
from sim.safety import SafetyEvent
from sim.station import BaseStation, Tick, TrialResult

SITE_CODE = "DEMO"
SESSIONS = 18
#: planar_hybrid: a patient whose baseline FMA-UE total is at most this (of 66) trains with
#: the robot assisting along the path, a patient above it actively against the load. 28 is
#: the top of the "severe" level of chronic stroke in Woytowicz et al. (2017, Arch Phys Med
#: Rehabil 98:456-462; three levels: severe 0-28, moderate 29-42, mild 43-66): a patient
#: there has little active movement out of synergy, and the demo's DEMO-03 (baseline 23)
#: against 10 N left the workspace or the path in every trial (no trial of 180 completed).
#: A therapist knows the score the baseline assessment recorded, not the drawn impairment.
ASSIST_AT_OR_BELOW_FMA_UE = 28
INTERIM_AFTER = 9
SIMULATED = "simulated (rehab demo)"
#: protocol values for every kind that has the field: 10 trials of ~8 s each per session,
#: with the unassisted tracking tests at its start and end (the recovery the reports show)
DEMO_PROTOCOL: dict[str, Any] = {
    "trials": 10,
    "movement_s": 6.0,
    "padding_s": 1.0,
    "rest_s": 0.0,
    "unassisted_tracking": True,
}


@dataclass(frozen=True)
class VirtualPatient:
    code: str
    impairment: float
    prognosis: str  # sim.population prognosis: good, slow, poor
    affected_side: str
    sex: str
    birth_year: int
    months_since_stroke: int
    stroke_type: str
    height_m: float
    max_pulse_width_us: int
    seed: int

    @property
    def population(self) -> dict[str, Any]:
        """The record of the patient's draw (sim.population): preset, seed, overrides."""
        return {
            "preset": "chronic_stroke",
            "seed": self.seed,
            "overrides": {
                "impairment": self.impairment,
                "height_m": self.height_m,
                "prognosis": self.prognosis,
                "recoverable": PROGNOSIS_RECOVERABLE[self.prognosis],
                # everyone in the demo tries: their effort is what recovery needs
                "participation_mode": "full",
                "participation": 0.9,
            },
        }

    def draw(self) -> PatientDraw:
        return draw(**self.population)

    @property
    def responsiveness(self) -> float:
        return self.draw().recoverable


#: recoverable share of the lost capacity per prognosis, within sim.population's ranges
PROGNOSIS_RECOVERABLE = {"good": 0.85, "slow": 0.3, "poor": 0.0}

PATIENTS = (
    VirtualPatient("DEMO-01", 0.35, "good", "right", "male", 1958, 14, "ischemic", 1.78, 300, 1),
    VirtualPatient("DEMO-02", 0.50, "slow", "left", "female", 1963, 22, "ischemic", 1.64, 250, 2),
    VirtualPatient(
        "DEMO-03", 0.60, "poor", "right", "female", 1971, 9, "hemorrhagic", 1.69, 300, 3
    ),
    VirtualPatient("DEMO-04", 0.70, "good", "left", "male", 1949, 38, "ischemic", 1.73, 220, 4),
    VirtualPatient("DEMO-05", 0.82, "poor", "right", "male", 1955, 60, "ischemic", 1.81, 280, 5),
)


def capacity(p: VirtualPatient, sessions_done: int) -> float:
    c0 = 1.0 - p.impairment
    return c0 + p.responsiveness * (1.0 - c0) * (1.0 - math.exp(-sessions_done / 8.0))


def totals_for(c: float, seed: int) -> tuple[int, int]:
    """(FMA-UE, ARAT) totals for a voluntary capacity ``c`` in 0-1."""
    rng = np.random.default_rng(seed)
    fma = round(4 + 60 * c**1.2 + rng.integers(-1, 2))
    arat = round(57 * c**2 + rng.integers(-1, 2))
    return int(min(66, max(0, fma))), int(min(57, max(0, arat)))


def _progress(out: TextIO, done: int, total: int, what: str, started: float) -> None:
    if not out.isatty():  # a pipe or a file: no bar and no \r, one line at the end
        if done == total:
            out.write(f"{done}/{total} sessions in {time.monotonic() - started:.0f} s")
        return
    from tqdm import tqdm

    bar = tqdm.format_meter(
        done, total, time.monotonic() - started, ncols=100, prefix=what, unit="session"
    )
    out.write(f"\r{bar:<100}")
    out.flush()


def baseline_fma_ue(*, db: Session, patient_id: int) -> int | None:
    """The patient's baseline FMA-UE total as recorded (the latest baseline one), if any."""
    from backend.assessments import service as assessments

    rows = assessments.list_for_patient(
        db=db, patient_id=patient_id, instrument="fmaue", phase="baseline"
    )
    return int(rows[-1][1].total) if rows else None


def _protocol_for(
    kind: str, p: VirtualPatient, impairment: float, seed: int, baseline_fma: int | None
) -> dict[str, Any]:
    declared = get_kind(kind)
    fields = declared.protocol.model_fields
    proto = {key: v for key, v in DEMO_PROTOCOL.items() if key in fields}
    if not declared.unassisted_tasks:  # e.g. planar_hybrid: no unassisted tracking tests
        proto.pop("unassisted_tracking", None)
    if "impairment" in fields:
        proto["impairment"] = round(impairment, 4)
    if "seed" in fields:
        proto["seed"] = seed
    if "max_pulse_width_us" in fields and declared.muscles:  # a kind that stimulates
        proto["max_pulse_width_us"] = float(p.max_pulse_width_us)
    if "load_kind" in fields and "mode" in fields:
        # the robot's load as a therapist would set it (the demo's choice, not a paper's),
        # from the baseline FMA-UE the therapist recorded: active against the load above
        # ASSIST_AT_OR_BELOW_FMA_UE, active with the robot assisting along the path at or
        # below it (and when no baseline score was recorded: nothing says the patient can
        # move against the load)
        proto["mode"] = "active"
        resist = baseline_fma is not None and baseline_fma > ASSIST_AT_OR_BELOW_FMA_UE
        proto["load_kind"] = "resist" if resist else "assist"
    return proto


class _DemoSink(SessionSink):
    """``rehab demo``'s sink: unpaced, every trial committed as the worker commits it."""

    def __init__(self, *, db: Session, row: RehabSession, offset: timedelta) -> None:
        self.db, self.row, self.offset = db, row, offset
        self.last: TrialResult | None = None

    def trial_started(self, index: int) -> None:
        self.started_at = utcnow() - self.offset
        self.counts: Counter[str] = Counter()

    def on_tick(self, index: int, tick: Tick, tripped: bool) -> None:
        for ev in tick.events:
            self.counts[ev.cause] += 1
            if self.counts[ev.cause] == 1:
                self.db.add(
                    SessionEvent(
                        session_id=self.row.id,
                        kind=ev.cause,
                        detail=f"trial {index + 1} at {ev.t:.2f} s: {ev.detail}",
                        at=self.started_at,
                    )
                )

    def trial_ended(
        self, station: BaseStation, result: TrialResult, events: list[SafetyEvent]
    ) -> None:
        row = self.row
        ended = utcnow() - self.offset
        self.db.add(trial_row(row.id, station, result, self.started_at, ended))
        store_patient_outputs(
            db=self.db,
            station=station,
            result=result,
            patient_id=row.patient_id,
            kind=row.kind,
            session_id=row.id,
        )
        row.trials_done = result.index + 1
        # the controllers' memory after the trial, as the worker stores it: the next
        # session's ILC warm start (station_context) starts from it
        row.controller_state = encode_state(station.get_state())
        self.db.commit()
        self.last = result


def run_session(
    *, db: Session, row: RehabSession, arm: ArmAnthropometrics, day: datetime
) -> tuple[bool, float | None]:
    """Run every trial of a queued session here, committing each one as the worker does.

    The station's context is what the worker gives it (stored muscle models, recovery)
    plus the patient's virtual-patient record when the patient is simulated.
    Returns whether the station models recovery itself and the voluntary capacity it
    reported last (None when it reports none).
    """
    from backend.identification import service as identification
    from backend.patients import service as patients_service

    kind = get_kind(row.kind)
    context = identification.station_context(
        db=db,
        patient_id=row.patient_id,
        kind=row.kind,
        session_id=row.id,
        warm_start=bool(getattr(kind.validate(row.protocol), "ilc_warm_start", False)),
    )
    patient = patients_service.get(db=db, patient_id=row.patient_id)
    record = patients_service.virtual_patient(patient) if patient is not None else None
    if record is not None:
        context["virtual_patient"] = record
    station = kind.build(row.protocol, arm, context=context)
    offset = utcnow() - day  # shift wall-clock times onto the simulated schedule
    lifecycle.transition(
        db=db,
        session_id=row.id,
        event="claim",
        values={
            "started_at": day,
            "error_unit": station.error_unit,
            "worker_id": "rehab-demo",
            "trials_total": station.planned_trials,
        },
        note="rehab demo, in-process",
        event_kind="started",
        at=day,
    )
    for note in station.warm_start_notes:  # what its learning starts from, as the worker says
        db.add(
            SessionEvent(
                session_id=row.id, kind=identification.WARM_START_EVENT, detail=note, at=day
            )
        )
    lifecycle.transition(db=db, session_id=row.id, event="ready")  # nothing to wait for here
    db.refresh(row)
    sink = _DemoSink(db=db, row=row, offset=offset)
    run_session_loop(station, sink)
    finished = utcnow() - offset
    lifecycle.transition(
        db=db,
        session_id=row.id,
        event="complete",
        values={"finished_at": finished, "lease_until": None},
        note=f"{row.trials_done} of {row.trials_total} trials",
        event_kind="completed",
        at=finished,
    )
    db.refresh(row)
    capacity_now = sink.last.metrics.get("voluntary_capacity") if sink.last else None
    return station.recovery_state is not None, capacity_now


def _assess(
    *,
    db: Session,
    patient: Any,
    by: User,
    p: VirtualPatient,
    k: int,
    on: date,
    phase: str,
    measured: float | None = None,
) -> None:
    from backend.assessments import service as assessments
    from backend.assessments.schemas import AssessmentCreate
    from backend.reports.synthetic import items_for_total

    c = measured if measured is not None else capacity(p, k)
    fma, arat = totals_for(c, seed=zlib.crc32(f"{p.code}/{k}".encode()))
    for instrument, total in (("fmaue", fma), ("arat", arat)):
        scored = items_for_total(instrument, total, seed=k)
        assessments.create(
            db=db,
            patient=patient,
            body=AssessmentCreate(
                instrument=instrument,  # type: ignore[arg-type]
                assessed_on=on,
                assessor=SIMULATED,
                phase=phase,  # type: ignore[arg-type]
                arm=p.affected_side,  # type: ignore[arg-type]
                items=dict(scored.items),
                notes=(
                    f"[simulated] derived by rehab demo from the virtual patient's voluntary "
                    f"capacity {c:.3f} after {k} sessions; not a clinical measurement"
                ),
            ),
            by=by,
        )


def run_demo(*, db: Session, out: TextIO = sys.stdout, patients: int = 5) -> dict[str, str]:
    """Build the demo site; returns the accounts' credentials."""
    from backend.auth.schemas import UserCreate
    from backend.auth.service import create_user_audited, site_by_code
    from backend.patients import service as patients_service
    from backend.patients.schemas import PatientCreate
    from backend.sessions import service as sessions_service
    from backend.sessions.schemas import SessionCreate
    from backend.sites.models import Site

    if site_by_code(db=db, code=SITE_CODE) is not None:
        raise ValueError(f"site {SITE_CODE} exists already: the demo was built in this database")
    site = Site(code=SITE_CODE, name="Demo site (virtual patients)")
    db.add(site)
    db.flush()
    audit.commit_with(
        db=db,
        action="create",
        object_type="site",
        object_id=site.id,
        user_email="rehab demo",
        site_id=site.id,
        new={"code": site.code, "name": site.name},
    )
    creds: dict[str, str] = {}
    users: dict[str, User] = {}
    for role in ("therapist", "researcher"):
        email = f"{role}@demo.example.org"
        password = secrets.token_urlsafe(12)
        users[role] = create_user_audited(
            db=db,
            body=UserCreate(email=email, password=password, role=role, site_id=site.id),  # type: ignore[arg-type]
            by=None,
        )
        creds[email] = password
    therapist = users["therapist"]
    kind_names = sorted(kinds())
    today = datetime.now(UTC).replace(hour=10, minute=0, second=0, microsecond=0)
    first_day = today - timedelta(days=(SESSIONS - 1) * 7 // 3)
    chosen = PATIENTS[:patients]
    total = len(chosen) * SESSIONS
    started = time.monotonic()
    done = 0
    out.write(f"rehab demo: {len(chosen)} virtual patients x {SESSIONS} sessions on {kind_names}\n")
    for n, p in enumerate(chosen):
        kind = kind_names[n % len(kind_names)]
        patient = patients_service.create(
            db=db,
            body=PatientCreate(
                code=p.code,
                affected_side=p.affected_side,  # type: ignore[arg-type]
                sex=p.sex,  # type: ignore[arg-type]
                birth_year=p.birth_year,
                stroke_type=p.stroke_type,  # type: ignore[arg-type]
                stroke_date=(first_day - timedelta(days=30 * p.months_since_stroke)).date(),
                height_m=p.height_m,
                mass_kg=round(p.draw().mass_kg, 1),
                max_pulse_width_us=p.max_pulse_width_us,
                notes=(
                    f"Virtual patient of rehab demo (impairment {p.impairment}, "
                    f"{p.prognosis} prognosis)."
                ),
                population_preset=p.population["preset"],
                population_seed=p.population["seed"],
                population_overrides=p.population["overrides"],
            ),
            site_id=site.id,
            by=therapist,
        )
        arm = ArmAnthropometrics(
            upper_arm_length_m=patient.upper_arm_length_m,
            forearm_length_m=patient.forearm_length_m,
            hand_length_m=patient.hand_length_m,
            mass_kg=patient.mass_kg or 75.0,
        )
        _assess(
            db=db,
            patient=patient,
            by=therapist,
            p=p,
            k=0,
            on=(first_day - timedelta(days=1)).date(),
            phase="baseline",
        )
        baseline_fma = baseline_fma_ue(db=db, patient_id=patient.id)
        self_recovering = False  # the station models recovery itself (RecoveryState)
        measured: float | None = None
        for k in range(SESSIONS):
            impairment = p.impairment if self_recovering else 1.0 - capacity(p, k)
            day = first_day + timedelta(days=k * 7 // 3, minutes=15 * n)
            row = sessions_service.create(
                db=db,
                body=SessionCreate(
                    patient_id=patient.id,
                    kind=kind,
                    pacing="batch",
                    protocol=_protocol_for(kind, p, impairment, 100 * n + k, baseline_fma),
                ),
                created_by_id=therapist.id,
            )
            db.execute(
                update(SessionEvent)
                .where(SessionEvent.session_id == row.id)
                .values(at=day - timedelta(minutes=5))
            )
            row.created_at = day - timedelta(minutes=5)
            _progress(out, done, total, f"{p.code} session {k + 1} ({kind})", started)
            try:
                recovers, measured_now = run_session(db=db, row=row, arm=arm, day=day)
                self_recovering = self_recovering or recovers
                if measured_now is not None:
                    measured = float(measured_now)
            except Exception as exc:  # a station under development must not stop the demo
                db.rollback()
                detail = f"{type(exc).__name__}: {exc}"[:2000]
                lifecycle.transition(
                    db=db,
                    session_id=row.id,
                    event="fail",
                    values={"detail": detail, "finished_at": day},
                    note=detail,
                    event_kind="failed",
                    at=day,
                )
                db.refresh(row)
            done += 1
            if k + 1 == INTERIM_AFTER:
                _assess(
                    db=db,
                    patient=patient,
                    by=therapist,
                    p=p,
                    k=k + 1,
                    on=day.date(),
                    phase="interim",
                    measured=measured,
                )
        _assess(
            db=db,
            patient=patient,
            by=therapist,
            p=p,
            k=SESSIONS,
            on=min(today.date(), date.today()),
            phase="discharge",
            measured=measured,
        )
    _progress(out, done, total, "done", started)
    out.write(f"\nrehab demo: finished in {time.monotonic() - started:.0f} s\n")
    return creds

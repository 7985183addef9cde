"""A patient's history as the reports read it: programme, sessions, trials, assessments.

Every export (PDF, CSV, FHIR) is built from ``history()`` so they all show the same
numbers. Trials are loaded without their sample blobs (the report needs only the
scalar metrics), which keeps an 18-session, 540-trial history to one fast query.
"""

from __future__ import annotations

import math
import statistics
from dataclasses import dataclass, field
from datetime import UTC, date, datetime
from typing import Any

from sqlalchemy import select
from sqlalchemy.orm import Session, defer

from backend.assessments.instruments import CATALOGS
from backend.assessments.models import Assessment, AssessmentVersion
from backend.patients.models import Patient
from backend.sessions.models import RehabSession, SessionEvent, Trial
from backend.sites.time_zones import DEFAULT_TIME_ZONE, day_end, day_start, local_day
from sim.kinds import get_kind

#: session events that are part of running a session, not a safety matter
ROUTINE_EVENTS = frozenset(
    {
        "created",
        "started",
        "completed",
        "stopped",
        "stop",
        "pause",
        "resume",
        "reset",
        "failed",
        "interrupted",
        "rest",
    }
)
#: trial labels that measure or identify rather than train
NOT_TRAINING = frozenset({"unassisted", "identification"})
#: demo and other generated assessments carry this assessor prefix (shown wherever exported)
SIMULATED_ASSESSOR = "simulated"


def _role_metrics(kind: str, role: str) -> frozenset[str]:
    """The metrics kind ``kind`` declares in ``role``; none for a kind not installed."""
    try:
        return frozenset(get_kind(kind).metrics_with_role(role))
    except KeyError:
        return frozenset()


@dataclass(frozen=True)
class TrialRow:
    id: int
    index: int
    label: str
    block: str
    task: str
    rms_error: float
    error_unit: str
    joint_rms_error: dict[str, float]
    metrics: dict[str, float]
    duration_s: float
    started_at: datetime
    ended_at: datetime


@dataclass(frozen=True)
class SessionSummary:
    number: int  # 1-based position in the programme
    id: int
    kind: str
    status: str
    protocol: dict[str, Any]
    created_at: datetime
    started_at: datetime | None
    finished_at: datetime | None
    trials_total: int
    error_unit: str
    trials: list[TrialRow]
    safety_events: list[tuple[str, str]]
    time_zone: str = DEFAULT_TIME_ZONE  # the site's: what ``day`` is in

    @property
    def assisted(self) -> list[TrialRow]:
        """The training trials (assisted, or resisted on a robot that loads the arm)."""
        return [t for t in self.trials if t.label not in NOT_TRAINING]

    @property
    def unassisted(self) -> list[TrialRow]:
        return [t for t in self.trials if t.label == "unassisted"]

    def _unassisted_mean(self, block: str) -> float | None:
        errors = [t.rms_error for t in self.unassisted if t.block == block]
        return statistics.fmean(errors) if errors else None

    @property
    def unassisted_start(self) -> float | None:
        """Mean RMS error of the unassisted tracking tests at the start of the session."""
        return self._unassisted_mean("start")

    @property
    def unassisted_end(self) -> float | None:
        """Mean RMS error of the unassisted tracking tests at the end of the session."""
        return self._unassisted_mean("end")

    @property
    def assisted_first(self) -> float | None:
        return self.assisted[0].rms_error if self.assisted else None

    @property
    def assisted_last(self) -> float | None:
        return self.assisted[-1].rms_error if self.assisted else None

    @property
    def assisted_best(self) -> float | None:
        return min(t.rms_error for t in self.assisted) if self.assisted else None

    def _role(self, role: str, reduce: Any) -> float | None:
        """``reduce`` over the trials of the metrics the kind declares in ``role``."""
        names = _role_metrics(self.kind, role)
        values = [v for t in self.trials for k, v in t.metrics.items() if k in names]
        values = [v for v in values if math.isfinite(v)]
        return float(reduce(values)) if values else None

    @property
    def mean_pulse_width_us(self) -> float | None:
        """Mean over trials and stimulated muscles of the mean pulse width."""
        return self._role("mean_pulse_width", statistics.fmean)

    @property
    def peak_pulse_width_us(self) -> float | None:
        return self._role("peak_pulse_width", max)

    @property
    def robot_assistance(self) -> str:
        """What the robot or exoskeleton contributed, as the protocol and metrics say."""
        p = self.protocol
        parts: list[str] = []
        support = p.get("support_fraction")
        if isinstance(support, int | float) and not isinstance(support, bool):
            parts.append(f"gravity support {100 * support:.0f} %")
        if p.get("assist_as_needed") is True:
            parts.append("assist-as-needed")
        if isinstance(p.get("mode"), str):
            load = p.get("load_n")
            kind = p.get("load_kind")
            parts.append(
                f"{p['mode']} mode"
                + (f", {kind} {load:g} N" if isinstance(load, int | float) else "")
            )
        robot = self._role("assistance", statistics.fmean)
        if robot is not None:
            names = _role_metrics(self.kind, "assistance")
            name = next(k for t in self.trials for k in t.metrics if k in names)
            parts.append(f"{name} {robot:.3g}")
        return ", ".join(parts) or "none recorded"

    @property
    def fatigue(self) -> float | None:
        """The station's fatigue indicator: mean end-of-trial muscle fitness (1 = rested)."""
        return self._role("fitness", statistics.fmean)

    @property
    def duration_min(self) -> float | None:
        if self.started_at and self.finished_at:
            return (self.finished_at - self.started_at).total_seconds() / 60.0
        return None

    @property
    def trial_time_min(self) -> float:
        return sum(t.duration_s for t in self.trials) / 60.0

    @property
    def day(self) -> date:
        """The session's calendar day in its site's time zone (stored times are UTC)."""
        return local_day(self.started_at or self.created_at, self.time_zone)


@dataclass(frozen=True)
class AssessmentRow:
    id: int
    instrument: str
    version: int
    assessed_on: date
    phase: str
    arm: str
    items: dict[str, int]
    subtotals: dict[str, int]
    total: int
    assessor: str
    notes: str

    @property
    def simulated(self) -> bool:
        return self.assessor.lower().startswith(SIMULATED_ASSESSOR) or "[simulated]" in self.notes

    @property
    def max_total(self) -> int:
        return CATALOGS[self.instrument].max_total


@dataclass(frozen=True)
class History:
    patient: Patient
    site_code: str
    sessions: list[SessionSummary]
    assessments: list[AssessmentRow]
    since: date | None
    until: date | None
    pseudonymised: bool
    planned_sessions: int
    generated_at: datetime = field(default_factory=lambda: datetime.now(UTC))
    time_zone: str = DEFAULT_TIME_ZONE  # the site's: session days, since/until, dates

    @property
    def completed(self) -> list[SessionSummary]:
        return [s for s in self.sessions if s.status == "completed"]

    @property
    def adherence(self) -> float | None:
        if self.planned_sessions <= 0:
            return None
        return len(self.completed) / self.planned_sessions

    @property
    def error_unit(self) -> str:
        return next((s.error_unit for s in self.sessions if s.error_unit), "")

    def by_instrument(self, instrument: str) -> list[AssessmentRow]:
        return [a for a in self.assessments if a.instrument == instrument]

    def baseline(self, instrument: str) -> AssessmentRow | None:
        rows = self.by_instrument(instrument)
        return next((a for a in rows if a.phase == "baseline"), rows[0] if rows else None)


def trial_rows(*, db: Session, session_ids: list[int]) -> dict[int, list[TrialRow]]:
    """Trials of the given sessions without their sample blobs, in order."""
    out: dict[int, list[TrialRow]] = {sid: [] for sid in session_ids}
    if not session_ids:
        return out
    stmt = (
        select(Trial)
        .options(defer(Trial.samples), defer(Trial.sample_schema))
        .where(Trial.session_id.in_(session_ids))
        .order_by(Trial.session_id, Trial.index)
    )
    for t in db.scalars(stmt):
        out[t.session_id].append(
            TrialRow(
                id=t.id,
                index=t.index,
                label=t.label,
                block=t.block,
                task=t.task,
                rms_error=float(t.rms_error),
                error_unit=t.error_unit,
                joint_rms_error=dict(t.joint_rms_error),
                metrics=dict(t.metrics),
                duration_s=float(t.duration_s),
                started_at=t.started_at,
                ended_at=t.ended_at,
            )
        )
    return out


def history(
    *,
    db: Session,
    patient: Patient,
    pseudonymised: bool,
    since: date | None = None,
    until: date | None = None,
    planned_sessions: int | None = None,
    session_id: int | None = None,
) -> History:
    """Sessions (oldest first) and current assessment versions, within the date range.

    ``session_id`` keeps only that session (numbered as in the whole history)
    and loads the trials and events of that one alone.
    """
    from backend.sites.models import Site

    site = db.get(Site, patient.site_id)
    tz = site.time_zone if site is not None else DEFAULT_TIME_ZONE
    stmt = select(RehabSession).where(RehabSession.patient_id == patient.id)
    # since/until are days in the site's zone
    if since is not None:
        stmt = stmt.where(RehabSession.created_at >= day_start(since, tz))
    if until is not None:
        stmt = stmt.where(RehabSession.created_at <= day_end(until, tz))
    rows = list(db.scalars(stmt.order_by(RehabSession.created_at, RehabSession.id)))
    numbered = list(enumerate(rows, start=1))
    if session_id is not None:
        numbered = [(n, r) for n, r in numbered if r.id == session_id]
    ids = [r.id for _, r in numbered]
    trials = trial_rows(db=db, session_ids=ids)
    safety: dict[int, list[tuple[str, str]]] = {sid: [] for sid in ids}
    if ids:
        for ev in db.scalars(
            select(SessionEvent)
            .where(SessionEvent.session_id.in_(ids), SessionEvent.kind.not_in(ROUTINE_EVENTS))
            .order_by(SessionEvent.id)
        ):
            safety[ev.session_id].append((ev.kind, ev.detail))
    sessions = [
        SessionSummary(
            number=n,
            id=r.id,
            kind=r.kind,
            status=r.status,
            protocol=dict(r.protocol),
            created_at=r.created_at,
            started_at=r.started_at,
            finished_at=r.finished_at,
            trials_total=r.trials_total,
            error_unit=r.error_unit,
            trials=trials[r.id],
            safety_events=safety[r.id],
            time_zone=tz,
        )
        for n, r in numbered
    ]
    astmt = (
        select(Assessment, AssessmentVersion)
        .join(
            AssessmentVersion,
            (AssessmentVersion.assessment_id == Assessment.id)
            & (AssessmentVersion.version == Assessment.current_version),
        )
        .where(Assessment.patient_id == patient.id)
    )
    if since is not None:
        astmt = astmt.where(AssessmentVersion.assessed_on >= since)
    if until is not None:
        astmt = astmt.where(AssessmentVersion.assessed_on <= until)
    assessments = [
        AssessmentRow(
            id=a.id,
            instrument=a.instrument,
            version=v.version,
            assessed_on=v.assessed_on,
            phase=v.phase,
            arm=v.arm,
            items=dict(v.items),
            subtotals=dict(v.subtotals),
            total=int(v.total),
            assessor=v.assessor,
            notes=v.notes or "",
        )
        for a, v in db.execute(astmt.order_by(AssessmentVersion.assessed_on, Assessment.id))
    ]
    return History(
        patient=patient,
        site_code=site.code if site is not None else str(patient.site_id),
        sessions=sessions,
        assessments=assessments,
        since=since,
        until=until,
        pseudonymised=pseudonymised,
        planned_sessions=planned_sessions if planned_sessions is not None else len(rows),
        time_zone=tz,
    )


def age_band(birth_year: int | None, today: date) -> str | None:
    """Five-year age band, what a pseudonymised export shows instead of a birth year."""
    if birth_year is None:
        return None
    age = today.year - birth_year
    low = age // 5 * 5
    return f"{low}-{low + 4}"


def months_since(d: date | None, today: date) -> int | None:
    if d is None:
        return None
    return (today.year - d.year) * 12 + today.month - d.month - (today.day < d.day)

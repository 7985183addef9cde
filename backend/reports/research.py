"""Research exports: one zip of tidy CSVs with a REDCap data dictionary, and time series as .mat.

The archive of a selection of patients (one patient, or every patient of a site) holds

- ``patients.csv``, ``sessions.csv``, ``trials.csv`` (one row per trial, one column per
  declared metric), ``assessments.csv`` (one row per assessment, totals, subtotals and
  every FMA-UE and ARAT item score) and ``events.csv`` (session events);
- ``data_dictionary.csv``: every column of those files once, in the REDCap data
  dictionary layout (variable, form = the file, field type, label, choices, units in
  the field note, validation type and range), so that R, Stata, SPSS, pandas or a
  REDCap project read the files with the right types and no manual fix;
- ``README.txt``: what the files are, and whether the dates are shifted.

Column names match ``^[a-z][a-z0-9_]*$`` and have at most 32 characters
(:func:`safe_name`). Units come from the station kinds' declarations
(``sim.kinds.Quantity``), never from the metric names.
Datetimes are UTC, written ``YYYY-MM-DD HH:MM:SS`` (REDCap's ``datetime_seconds_ymd``).

Time series (:func:`timeseries_mat`): a MATLAB v5 file (``scipy.io.savemat``) with one
struct per trial in the cell array ``trials``: its keys (patient, session, trial) and
``samples.<column>`` (column vectors) with ``units.<column>``.

Pseudonymised exports (a researcher, or ``rehab export --pseudonymise``) shift every
date and time of a patient by the patient's own random whole-day offset
(:func:`date_shift_days`, drawn once and stored with the patient, migration 0009), so
intervals within a patient stay exact and two exports of the same patient line up;
the birth year becomes a five-year age band and free-text notes and event details are
left out. The offset itself is never exported.
"""

from __future__ import annotations

import csv
import hashlib
import io
import math
import re
import secrets
import zipfile
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from datetime import UTC, date, datetime, timedelta
from typing import Any

import numpy as np
from sqlalchemy import select
from sqlalchemy.orm import Session

from backend.assessments.instruments import CATALOGS
from backend.patients.models import Patient
from backend.reports import service
from backend.reports.csv_export import escape_cell
from backend.sessions.models import SessionEvent, Trial
from sim import samples as sample_codec
from sim.kinds import Quantity, get_kind

#: largest shift of a pseudonymised export, days (either way)
MAX_SHIFT_DAYS = 365
SAFE_NAME = re.compile(r"^[a-z][a-z0-9_]*$")
#: longest variable name (Stata's limit; SPSS takes 64, R and MATLAB more)
MAX_NAME = 32
DATETIME_FORMAT = "%Y-%m-%d %H:%M:%S"

#: the REDCap data dictionary's columns, in REDCap's order
REDCAP_COLUMNS = (
    "Variable / Field Name",
    "Form Name",
    "Section Header",
    "Field Type",
    "Field Label",
    "Choices, Calculations, OR Slider Labels",
    "Field Note",
    "Text Validation Type OR Show Slider Number",
    "Text Validation Min",
    "Text Validation Max",
    "Identifier?",
    "Branching Logic (Show field only if...)",
    "Required Field?",
    "Custom Alignment",
    "Question Number (surveys only)",
    "Matrix Group Name",
    "Matrix Ranking?",
    "Field Annotation",
)


def safe_name(name: str, max_len: int = MAX_NAME) -> str:
    """A variable name R, Stata, SPSS, MATLAB and REDCap accept: ``^[a-z][a-z0-9_]*$``,
    at most ``max_len`` characters (Stata's 32).

    A longer name keeps its start and ends in 4 hex digits of a hash of the whole name,
    so it stays unique and the same in every export (the label says what it is).
    """
    out = re.sub(r"[^a-z0-9]+", "_", name.lower()).strip("_")
    out = re.sub(r"_+", "_", out)
    if not out or not out[0].isalpha():
        out = "v_" + out
    if len(out) > max_len:
        digest = hashlib.sha1(out.encode()).hexdigest()[:4]
        out = out[: max_len - 5].rstrip("_") + "_" + digest
    return out


def date_shift_days(db: Session, patient: Patient) -> int:
    """The patient's export offset in days (nonzero, within +-MAX_SHIFT_DAYS); drawn once.

    The caller commits (the export's audit row commits it with the new offset).
    """
    if patient.export_date_shift_days is None:
        magnitude = secrets.randbelow(MAX_SHIFT_DAYS) + 1
        patient.export_date_shift_days = magnitude if secrets.randbelow(2) else -magnitude
        db.flush()
    return int(patient.export_date_shift_days)


# -- variables -------------------------------------------------------------------------


@dataclass(frozen=True)
class Variable:
    """One column: its REDCap field type and validation, label, unit and choices."""

    name: str
    form: str
    label: str
    kind: str  # integer, number, text, date, datetime, choice
    unit: str = ""
    choices: tuple[tuple[str, str], ...] = ()
    minimum: float | None = None
    maximum: float | None = None
    note: str = ""

    def redcap_row(self) -> list[str]:
        field_type, validation = {
            "integer": ("text", "integer"),
            "number": ("text", "number"),
            "text": ("text", ""),
            "date": ("text", "date_ymd"),
            "datetime": ("text", "datetime_seconds_ymd"),
            "choice": ("dropdown", ""),
        }[self.kind]
        note = "; ".join(p for p in (f"unit: {self.unit}" if self.unit else "", self.note) if p)
        return [
            self.name,
            self.form,
            "",
            field_type,
            self.label,
            " | ".join(f"{code}, {label}" for code, label in self.choices),
            note,
            validation,
            "" if self.minimum is None else _text(self.minimum),
            "" if self.maximum is None else _text(self.maximum),
            "",
            "",
            "",
            "",
            "",
            "",
            "",
            "",
        ]


def _text(v: float) -> str:
    return str(int(v)) if float(v).is_integer() else repr(float(v))


def _choices(values: Iterable[object]) -> tuple[tuple[str, str], ...]:
    return tuple((str(v), str(v)) for v in values)


@dataclass
class Table:
    """One CSV: its variables (in order) and rows (dicts by variable name)."""

    form: str
    variables: list[Variable] = field(default_factory=list)
    rows: list[dict[str, object]] = field(default_factory=list)

    def var(self, v: Variable) -> None:
        if all(x.name != v.name for x in self.variables):
            self.variables.append(v)

    def csv(self) -> str:
        buf = io.StringIO()
        writer = csv.writer(buf, lineterminator="\n")
        writer.writerow([v.name for v in self.variables])
        for row in self.rows:
            writer.writerow([_cell(row.get(v.name)) for v in self.variables])
        return buf.getvalue()


def _cell(value: object) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "1" if value else "0"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float | np.floating):
        f = float(value)
        return repr(f) if math.isfinite(f) else ""
    if isinstance(value, datetime):
        return value.astimezone(UTC).strftime(DATETIME_FORMAT)
    if isinstance(value, date):
        return value.isoformat()
    return escape_cell(str(value))


def _kind_metrics(kind: str) -> tuple[Quantity, ...]:
    try:
        return get_kind(kind).metrics
    except KeyError:
        return ()


# -- the export ------------------------------------------------------------------------


@dataclass(frozen=True)
class Selection:
    """Patients to export; ``shift`` maps a patient id to its date offset (days)."""

    patients: list[Patient]
    pseudonymised: bool
    shift: dict[int, int]


def select_patients(db: Session, patients: Sequence[Patient], *, pseudonymised: bool) -> Selection:
    shift = {p.id: date_shift_days(db, p) if pseudonymised else 0 for p in patients}
    return Selection(list(patients), pseudonymised, shift)


def _shift_dt(t: datetime | None, days: int) -> datetime | None:
    if t is None:
        return None
    if t.tzinfo is None:
        t = t.replace(tzinfo=UTC)
    return t + timedelta(days=days)


def _shift_d(d: date | None, days: int) -> date | None:
    return None if d is None else d + timedelta(days=days)


KEY_VARS = (
    Variable("patient_code", "patients", "Patient code (the site's pseudonym)", "text"),
    Variable("site_code", "patients", "Site code", "text"),
)


def tables(db: Session, sel: Selection) -> list[Table]:
    """The five tidy tables of the selection."""
    today = datetime.now(UTC).date()
    patients = Table("patients")
    sessions = Table("sessions")
    trials = Table("trials")
    assessments = Table("assessments")
    events = Table("events")
    for v in KEY_VARS:
        patients.var(v)
    patients.var(Variable("sex", "patients", "Sex", "choice", choices=_choices(_SEXES)))
    if sel.pseudonymised:
        patients.var(Variable("age_band", "patients", "Age band at export (years)", "text"))
    else:
        patients.var(Variable("birth_year", "patients", "Birth year", "integer"))
    patients.var(
        Variable(
            "affected_side",
            "patients",
            "Affected (trained) side",
            "choice",
            choices=_choices(("left", "right")),
        )
    )
    patients.var(Variable("stroke_type", "patients", "Stroke type", "text"))
    patients.var(Variable("stroke_date", "patients", "Date of the stroke", "date"))
    for tab in (sessions, trials, assessments, events):
        for v in KEY_VARS:
            tab.var(v)
    sessions.var(Variable("session_id", "sessions", "Session id", "integer"))
    sessions.var(
        Variable("session_number", "sessions", "Session number in the programme", "integer")
    )
    sessions.var(Variable("station_kind", "sessions", "Station kind", "text"))
    sessions.var(Variable("status", "sessions", "Final status", "text"))
    sessions.var(Variable("created_at", "sessions", "Created (UTC)", "datetime"))
    sessions.var(Variable("started_at", "sessions", "Started (UTC)", "datetime"))
    sessions.var(Variable("finished_at", "sessions", "Finished (UTC)", "datetime"))
    sessions.var(Variable("trials_planned", "sessions", "Trials planned", "integer"))
    sessions.var(Variable("trials_done", "sessions", "Trials recorded", "integer"))
    sessions.var(
        Variable("error_unit", "sessions", "Unit of the session's RMS tracking errors", "text")
    )
    trials.var(Variable("session_id", "sessions", "Session id", "integer"))
    trials.var(Variable("trial_index", "trials", "Trial index in the session (0-based)", "integer"))
    trials.var(Variable("trial_label", "trials", "Trial label (assisted, unassisted...)", "text"))
    trials.var(Variable("trial_block", "trials", "Block of the session plan", "text"))
    trials.var(Variable("trial_task", "trials", "Task key", "text"))
    trials.var(Variable("trial_started_at", "trials", "Trial start (UTC)", "datetime"))
    trials.var(Variable("trial_ended_at", "trials", "Trial end (UTC)", "datetime"))
    trials.var(Variable("duration_s", "trials", "Trial duration", "number", unit="s"))
    trials.var(
        Variable(
            "rms_error",
            "trials",
            "RMS tracking error of the trial",
            "number",
            note="unit in error_unit",
        )
    )
    trials.var(Variable("error_unit", "sessions", "Unit of the RMS tracking errors", "text"))
    events.var(Variable("session_id", "sessions", "Session id", "integer"))
    events.var(Variable("event_at", "events", "Time of the event (UTC)", "datetime"))
    events.var(Variable("event_kind", "events", "Event kind", "text"))
    if not sel.pseudonymised:
        events.var(Variable("event_detail", "events", "Event detail", "text"))
    _assessment_vars(assessments)

    metric_vars: dict[str, Variable] = {}
    joint_names: set[str] = set()
    for p in sel.patients:
        days = sel.shift[p.id]
        h = service.history(db=db, patient=p, pseudonymised=sel.pseudonymised)
        key = {"patient_code": p.code, "site_code": h.site_code}
        patients.rows.append(
            {
                **key,
                "sex": p.sex,
                "age_band": service.age_band(p.birth_year, today),
                "birth_year": p.birth_year,
                "affected_side": p.affected_side,
                "stroke_type": p.stroke_type,
                "stroke_date": _shift_d(p.stroke_date, days),
            }
        )
        for s in h.sessions:
            sessions.rows.append(
                {
                    **key,
                    "session_id": s.id,
                    "session_number": s.number,
                    "station_kind": s.kind,
                    "status": s.status,
                    "created_at": _shift_dt(s.created_at, days),
                    "started_at": _shift_dt(s.started_at, days),
                    "finished_at": _shift_dt(s.finished_at, days),
                    "trials_planned": s.trials_total,
                    "trials_done": len(s.trials),
                    "error_unit": s.error_unit,
                }
            )
            declared = {q.name: q for q in _kind_metrics(s.kind)}
            for t in s.trials:
                row: dict[str, object] = {
                    **key,
                    "session_id": s.id,
                    "trial_index": t.index,
                    "trial_label": t.label,
                    "trial_block": t.block,
                    "trial_task": t.task,
                    "trial_started_at": _shift_dt(t.started_at, days),
                    "trial_ended_at": _shift_dt(t.ended_at, days),
                    "duration_s": t.duration_s,
                    "rms_error": t.rms_error,
                    "error_unit": t.error_unit or s.error_unit,
                }
                for j, x in t.joint_rms_error.items():
                    name = safe_name(f"joint_rms_error_{j}")
                    joint_names.add(name)
                    row[name] = x
                for m, x in t.metrics.items():
                    name = safe_name(f"m_{m}")
                    q = declared.get(m)
                    if name not in metric_vars:
                        metric_vars[name] = Variable(
                            name,
                            "trials",
                            q.label if q is not None else m,
                            "number",
                            unit=q.unit if q is not None else "",
                            note=(
                                f"metric {m} of {s.kind}"
                                if q is not None
                                else f"metric {m}: not declared by {s.kind}, unit unknown"
                            ),
                        )
                    row[name] = x
                trials.rows.append(row)
        for a in h.assessments:
            row = {
                **key,
                "assessment_id": a.id,
                "assessment_version": a.version,
                "instrument": a.instrument,
                "assessed_on": _shift_d(a.assessed_on, days),
                "phase": a.phase,
                "arm": a.arm,
                "simulated": a.simulated,
                "total": a.total,
            }
            for g, n in a.subtotals.items():
                row[safe_name(f"{a.instrument}_sub_{g}")] = n
            for k, n in a.items.items():
                row[safe_name(f"{a.instrument}_{k}")] = n
            assessments.rows.append(row)
        ids = [s.id for s in h.sessions]
        if ids:
            for ev in db.scalars(
                select(SessionEvent)
                .where(SessionEvent.session_id.in_(ids))
                .order_by(SessionEvent.session_id, SessionEvent.id)
            ):
                events.rows.append(
                    {
                        **key,
                        "session_id": ev.session_id,
                        "event_at": _shift_dt(ev.at, days),
                        "event_kind": ev.kind,
                        "event_detail": ev.detail,
                    }
                )
    for name in sorted(joint_names):
        trials.var(
            Variable(
                name,
                "trials",
                f"RMS tracking error of joint {name.removeprefix('joint_rms_error_')}",
                "number",
                note="unit in error_unit",
            )
        )
    for name in sorted(metric_vars):
        trials.var(metric_vars[name])
    return [patients, sessions, trials, assessments, events]


_SEXES = ("female", "male", "other", "unknown")


def _assessment_vars(t: Table) -> None:
    form = "assessments"
    t.var(Variable("assessment_id", form, "Assessment id", "integer"))
    t.var(Variable("assessment_version", form, "Version of the assessment record", "integer"))
    t.var(
        Variable(
            "instrument",
            form,
            "Instrument",
            "choice",
            choices=(("fmaue", "FMA-UE"), ("arat", "ARAT")),
        )
    )
    t.var(Variable("assessed_on", form, "Date of the assessment", "date"))
    t.var(Variable("phase", form, "Phase (baseline, interim, discharge...)", "text"))
    t.var(Variable("arm", form, "Arm assessed", "choice", choices=_choices(("left", "right"))))
    t.var(
        Variable(
            "simulated",
            form,
            "Simulated by rehab demo (not a real assessment)",
            "choice",
            choices=(("0", "no"), ("1", "yes")),
        )
    )
    t.var(
        Variable("total", form, "Total score of the instrument", "integer", minimum=0, maximum=66)
    )
    for instrument, cat in CATALOGS.items():
        for g, label in cat.groups.items():
            items = [i for i in cat.items if i.group == g]
            t.var(
                Variable(
                    safe_name(f"{instrument}_sub_{g}"),
                    form,
                    f"{cat.title}: subtotal {label}",
                    "integer",
                    minimum=0,
                    maximum=sum(max(i.allowed) for i in items),
                )
            )
        for item in cat.items:
            t.var(
                Variable(
                    safe_name(f"{instrument}_{item.key}"),
                    form,
                    f"{cat.title}: {item.label}",
                    "choice",
                    choices=_choices(item.allowed),
                    note=f"item {item.key}",
                )
            )


def dictionary_csv(tabs: Sequence[Table]) -> str:
    """Every variable once (its first file is its form), REDCap layout."""
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(REDCAP_COLUMNS)
    seen: set[str] = set()
    for t in tabs:
        for v in t.variables:
            if v.name in seen:
                continue
            seen.add(v.name)
            writer.writerow([escape_cell(c) for c in v.redcap_row()])
    return buf.getvalue()


def _readme(sel: Selection) -> str:
    shifted = (
        "Dates and times are SHIFTED: every date of a patient is moved by that patient's own "
        "random number of whole days (at most 365 either way); intervals within a patient are "
        "exact. Birth years are five-year age bands; notes and event details are left out."
        if sel.pseudonymised
        else "Dates and times are exact (UTC)."
    )
    return (
        "Research export of the rehab station platform.\n\n"
        "patients.csv, sessions.csv, trials.csv, assessments.csv, events.csv: one row per "
        "patient, session, trial, assessment (current version) and session event.\n"
        "data_dictionary.csv: every column (REDCap data dictionary layout): type, label, "
        "choices, unit (Field Note), range.\n"
        "Datetimes are UTC, YYYY-MM-DD HH:MM:SS. Empty cell: no value.\n"
        f"{shifted}\n"
    )


def archive(db: Session, sel: Selection) -> bytes:
    """The zip: the five CSVs, the data dictionary and a README."""
    tabs = tables(db, sel)
    buf = io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as z:
        for t in tabs:
            z.writestr(f"{t.form}.csv", t.csv())
        z.writestr("data_dictionary.csv", dictionary_csv(tabs))
        z.writestr("README.txt", _readme(sel))
    return buf.getvalue()


# -- time series -----------------------------------------------------------------------


def _mat_name(name: str) -> str:
    """A MATLAB struct field name (an identifier of at most 63 characters)."""
    return safe_name(name, 63)


def timeseries_mat(db: Session, sel: Selection) -> bytes:
    """Every trial's stored samples as a MATLAB v5 file (``trials``: a cell array of structs)."""
    from scipy.io import savemat

    structs: list[dict[str, Any]] = []
    for p in sel.patients:
        days = sel.shift[p.id]
        h = service.history(db=db, patient=p, pseudonymised=sel.pseudonymised)
        for s in h.sessions:
            for trial in db.scalars(
                select(Trial).where(Trial.session_id == s.id).order_by(Trial.index)
            ):
                columns = sample_codec.decode(trial.samples)
                schema = trial.sample_schema or {}
                started = _shift_dt(trial.started_at, days)
                structs.append(
                    {
                        "patient_code": p.code,
                        "site_code": h.site_code,
                        "session_id": s.id,
                        "session_number": s.number,
                        "station_kind": s.kind,
                        "trial_index": trial.index,
                        "trial_label": trial.label,
                        "trial_started_at": _cell(started),
                        "rms_error": float(trial.rms_error),
                        "error_unit": trial.error_unit,
                        "samples": {
                            _mat_name(n): np.asarray(c, dtype=np.float64).reshape(-1, 1)
                            for n, c in columns.items()
                        },
                        "units": {
                            _mat_name(n): str(schema[n][0]) if n in schema else "" for n in columns
                        },
                        "descriptions": {
                            _mat_name(n): str(schema[n][1]) if n in schema else "" for n in columns
                        },
                    }
                )
    cell = np.empty((len(structs), 1), dtype=object)
    for i, st in enumerate(structs):
        cell[i, 0] = st
    buf = io.BytesIO()
    savemat(
        buf,
        {
            "trials": cell,
            "date_shifted": np.array([[1 if sel.pseudonymised else 0]], dtype=np.int8),
            "readme": "trials{k}.samples.<column> (column vectors) in trials{k}.units.<column>; "
            "datetimes UTC" + ("; dates shifted per patient" if sel.pseudonymised else ""),
        },
        do_compression=True,
        oned_as="column",
    )
    return buf.getvalue()

"""A study's outcome table and its statistics.

Outcome of patient p at session k (k = 0 is the baseline, before any training):

- ``unassisted_error``: mean RMS error of the session's unassisted tracking tests at its
  end (``block == "end"``); baseline: the start tests of session 1;
- a metric the arms' kinds declare: mean over the session's assisted trials; baseline:
  the first assisted trial of session 1;
- ``fmaue`` / ``arat``: simulated FMA-UE (0-66) and ARAT (0-57) totals from the virtual
  patient's ``voluntary_capacity`` after the session's last trial (baseline: its first
  trial of session 1), with the demo's model ``FMA-UE = 4 + 60 c^1.2``, ``ARAT = 57 c^2``
  and +-1 point of noise seeded by (study seed, patient number, session): simulated, never
  an assessment.

Only completed sessions count. Per arm, outcome and session: n, mean, sd and the 95 %
t-interval over patients. Between arms (each arm against the first, the reference): the
difference in means at the last session and in the change from baseline, each with the
Welch 95 % interval and Welch's t-test (``scipy.stats.ttest_ind(equal_var=False)``).
"""

from __future__ import annotations

import csv
import io
import math
import zlib
from collections import defaultdict
from dataclasses import dataclass

import numpy as np
from scipy import stats
from sqlalchemy import select
from sqlalchemy.orm import Session

from backend.sessions.models import RehabSession, Trial
from backend.studies.models import Study, StudyPatient, StudySession
from backend.studies.schemas import Comparison, OutcomeSummary, StudyResults
from sim.kinds import kinds

TEST_NAME = "Welch's t-test (scipy.stats.ttest_ind, equal_var=False)"
UNITS = {"fmaue": "points (0-66)", "arat": "points (0-57)"}
MEANINGS = {
    "unassisted_error": "mean RMS error of the unassisted tracking tests at the session's end "
    "(baseline: the start tests of session 1)",
    "fmaue": "simulated FMA-UE motor total from the virtual patient's voluntary capacity "
    "(4 + 60 c^1.2, +-1 seeded noise); not an assessment",
    "arat": "simulated ARAT total from the virtual patient's voluntary capacity "
    "(57 c^2, +-1 seeded noise); not an assessment",
}


@dataclass(frozen=True)
class Row:
    patient_number: int
    patient_id: int
    arm: str
    session: int
    outcome: str
    value: float
    unit: str


def _totals(c: float, seed: int) -> tuple[int, int]:
    from backend.reports.demo import totals_for

    return totals_for(c, seed=seed)


def _unit(study: Study, outcome: str, error_unit: str) -> str:
    if outcome in UNITS:
        return UNITS[outcome]
    if outcome == "unassisted_error":
        return error_unit
    for arm in study.arms:
        kind = kinds().get(arm["kind"])
        q = kind.metric(outcome) if kind is not None else None
        if q is not None:
            return q.unit
    return ""


def _mean(xs: list[float]) -> float | None:
    return float(np.mean(xs)) if xs else None


def table(*, db: Session, study: Study) -> list[Row]:
    """One row per patient x session (0 = baseline) x outcome, in that order."""
    arm_of = {
        sp.patient_id: (sp.number, study.arms[sp.arm]["name"])
        for sp in db.scalars(select(StudyPatient).where(StudyPatient.study_id == study.id))
    }
    links = db.execute(
        select(StudySession.patient_id, StudySession.number, StudySession.session_id)
        .join(RehabSession, RehabSession.id == StudySession.session_id)
        .where(StudySession.study_id == study.id, RehabSession.status == "completed")
    ).all()
    session_of = {int(sid): (int(pid), int(n)) for pid, n, sid in links}
    trials: dict[tuple[int, int], list[Trial]] = defaultdict(list)
    if session_of:
        stmt = (
            select(Trial)
            .where(Trial.session_id.in_(list(session_of)))
            .order_by(Trial.session_id, Trial.index)
        )
        for t in db.scalars(stmt.execution_options(yield_per=200)):
            trials[session_of[t.session_id]].append(t)
    rows: list[Row] = []
    for pid, (number, arm) in sorted(arm_of.items(), key=lambda kv: kv[1][0]):
        for k in range(study.sessions_per_patient + 1):
            source = trials.get((pid, max(k, 1)))
            if not source:
                continue
            for outcome in study.outcomes:
                value = _value(study, outcome, source, k, number)
                if value is not None and math.isfinite(value):
                    unit = _unit(study, outcome, source[0].error_unit)
                    rows.append(Row(number, pid, arm, k, outcome, value, unit))
    return rows


def _value(study: Study, outcome: str, ts: list[Trial], k: int, number: int) -> float | None:
    if outcome == "unassisted_error":
        block = "start" if k == 0 else "end"
        return _mean([t.rms_error for t in ts if t.label == "unassisted" and t.block == block])
    if outcome in ("fmaue", "arat"):
        trial = ts[0] if k == 0 else ts[-1]
        c = trial.metrics.get("voluntary_capacity")
        if c is None:
            return None
        seed = zlib.crc32(f"study/{study.seed}/{number}/{k}".encode())
        fma, arat = _totals(float(c), seed)
        return float(fma if outcome == "fmaue" else arat)
    assisted = [t for t in ts if t.label == "assisted" and outcome in t.metrics]
    if k == 0:
        assisted = assisted[:1]
    return _mean([float(t.metrics[outcome]) for t in assisted])


def _describe(
    xs: list[float],
) -> tuple[int, float | None, float | None, float | None, float | None]:
    n = len(xs)
    if n == 0:
        return 0, None, None, None, None
    mean = float(np.mean(xs))
    if n < 2:
        return n, mean, None, None, None
    sd = float(np.std(xs, ddof=1))
    half = float(stats.t.ppf(0.975, n - 1)) * sd / math.sqrt(n)
    return n, mean, sd, mean - half, mean + half


def welch(a: list[float], b: list[float]) -> dict[str, float | None]:
    """a - b: difference in means, Welch 95 % CI, t and two-sided p."""
    na, nb = len(a), len(b)
    if na < 2 or nb < 2:
        diff = float(np.mean(a) - np.mean(b)) if na and nb else None
        return {"difference": diff, "ci_low": None, "ci_high": None, "statistic": None, "p": None}
    va, vb = float(np.var(a, ddof=1)), float(np.var(b, ddof=1))
    diff = float(np.mean(a) - np.mean(b))
    se2 = va / na + vb / nb
    if se2 == 0.0:
        return {"difference": diff, "ci_low": diff, "ci_high": diff, "statistic": None, "p": None}
    df = se2**2 / ((va / na) ** 2 / (na - 1) + (vb / nb) ** 2 / (nb - 1))
    half = float(stats.t.ppf(0.975, df)) * math.sqrt(se2)
    test = stats.ttest_ind(a, b, equal_var=False)
    return {
        "difference": diff,
        "ci_low": diff - half,
        "ci_high": diff + half,
        "statistic": float(test.statistic),
        "p": float(test.pvalue),
    }


def results(*, db: Session, study: Study) -> StudyResults:
    rows = table(db=db, study=study)
    arms = [a["name"] for a in study.arms]
    last = study.sessions_per_patient
    by: dict[tuple[str, str, int], dict[int, float]] = defaultdict(dict)
    units: dict[str, str] = {}
    for r in rows:
        by[(r.arm, r.outcome, r.session)][r.patient_number] = r.value
        units[r.outcome] = r.unit
    summaries = []
    for outcome in study.outcomes:
        for arm in arms:
            for k in range(last + 1):
                n, mean, sd, lo, hi = _describe(list(by[(arm, outcome, k)].values()))
                summaries.append(
                    OutcomeSummary(
                        arm=arm,
                        outcome=outcome,
                        unit=units.get(outcome, ""),
                        session=k,
                        n=n,
                        mean=mean,
                        sd=sd,
                        ci_low=lo,
                        ci_high=hi,
                    )
                )
    comparisons = []
    ref = arms[0]
    for outcome in study.outcomes:
        for arm in arms[1:]:
            for measure in ("last_session", "change_from_baseline"):
                values = []
                for a in (arm, ref):
                    end = by[(a, outcome, last)]
                    if measure == "last_session":
                        values.append(list(end.values()))
                    else:
                        base = by[(a, outcome, 0)]
                        values.append([end[p] - base[p] for p in end if p in base])
                w = welch(values[0], values[1])
                comparisons.append(
                    Comparison(
                        outcome=outcome,
                        unit=units.get(outcome, ""),
                        measure=measure,  # type: ignore[arg-type]
                        arm=arm,
                        reference=ref,
                        difference=w["difference"],
                        ci_low=w["ci_low"],
                        ci_high=w["ci_high"],
                        statistic=w["statistic"],
                        p_value=w["p"],
                        test=TEST_NAME,
                        n_arm=len(values[0]),
                        n_reference=len(values[1]),
                    )
                )
    return StudyResults(
        study_id=study.id,
        status=study.status,  # type: ignore[arg-type]
        complete=study.status == "completed",
        sessions_per_patient=last,
        summaries=summaries,
        comparisons=comparisons,
    )


CSV_COLUMNS = ("patient", "patient_id", "arm", "session", "outcome", "value", "unit")


def to_csv(rows: list[Row]) -> str:
    out = io.StringIO()
    w = csv.writer(out, lineterminator="\n")
    w.writerow(CSV_COLUMNS)
    for r in rows:
        w.writerow(
            (r.patient_number, r.patient_id, r.arm, r.session, r.outcome, repr(r.value), r.unit)
        )
    return out.getvalue()


def data_dictionary(study: Study, rows: list[Row]) -> str:
    units = {r.outcome: r.unit for r in rows}
    out = io.StringIO()
    w = csv.writer(out, lineterminator="\n")
    w.writerow(("column_or_outcome", "unit", "meaning"))
    w.writerow(("patient", "1", "the patient's number in the study (1..n), randomised to arm"))
    w.writerow(("patient_id", "1", "the simulated patient's record id (patient.study_id set)"))
    w.writerow(
        ("arm", "", "arm name: " + "; ".join(f"{a['name']} = {a['kind']}" for a in study.arms))
    )
    w.writerow(("session", "1", "0 = baseline (before any training), k = after session k"))
    w.writerow(("outcome", "", "the outcome measure of the row (listed below)"))
    w.writerow(("value", "", "the outcome's value, in the row's unit"))
    w.writerow(("unit", "", "the value's unit"))
    for outcome in study.outcomes:
        meaning = MEANINGS.get(outcome)
        if meaning is None:
            meaning = (
                "station metric, mean over the session's assisted trials "
                "(baseline: the first assisted trial of session 1)"
            )
            for arm in study.arms:
                kind = kinds().get(arm["kind"])
                q = kind.metric(outcome) if kind is not None else None
                if q is not None:
                    meaning = f"{q.label}: {q.meaning}; {meaning}"
                    break
        w.writerow((outcome, units.get(outcome, ""), meaning))
    return out.getvalue()

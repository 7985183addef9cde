"""Generated records: item scores for a wanted total, and a known patient history.

``items_for_total`` is used by ``rehab demo`` for its simulated assessments;
``make_history`` writes a patient with sessions, trials and assessments of known
values straight into the database, for the report tests and the ``report_pdf_s``
benchmark (it does not run a station: it is test data, not a demo).
"""

from __future__ import annotations

from datetime import UTC, date, datetime, timedelta

import numpy as np
from sqlalchemy.orm import Session

from backend.assessments.instruments import CATALOGS, Scored, score
from backend.assessments.models import Assessment, AssessmentVersion
from backend.patients.models import Patient
from backend.reports.service import SIMULATED_ASSESSOR
from backend.sessions.models import RehabSession, SessionEvent, Trial
from sim import samples as sample_codec

#: FMA-UE sections in the order motor recovery usually returns them (proximal first)
_FMA_ORDER = ("A.I.", "A.II.", "A.III.", "B.", "A.IV.", "C.", "D.", "A.V.")
#: ARAT subtests from the easiest to the hardest
_ARAT_ORDER = ("gross.", "grasp.", "grip.", "pinch.")


def items_for_total(instrument: str, total: int, seed: int = 0) -> Scored:
    """Item scores that add up to ``total`` and pass the instrument's scoring rules.

    Points go to items in the order recovery returns them (FMA-UE: proximal before
    distal; ARAT: gross movement before pinch), with a seeded shuffle within a group.
    """
    catalog = CATALOGS[instrument]
    if not 0 <= total <= catalog.max_total:
        raise ValueError(f"{instrument} total must lie in 0..{catalog.max_total}")
    rng = np.random.default_rng(seed)
    order = _FMA_ORDER if instrument == "fmaue" else _ARAT_ORDER
    keys: list[str] = []
    for prefix in order:
        group = [i.key for i in catalog.items if i.key.startswith(prefix)]
        keys += [group[k] for k in rng.permutation(len(group))]
    allowed = {i.key: i.allowed for i in catalog.items}
    items = dict.fromkeys(keys, 0)
    left = total
    # two passes: first everything to its middle value, then to its maximum
    for level in ("mid", "max"):
        for key in keys:
            if left <= 0:
                break
            if key == "A.V.normal_reflex_activity" and any(
                items[k] < 2 for k in keys if k.startswith("A.IV.")
            ):
                continue
            values = allowed[key]
            target = values[len(values) // 2] if level == "mid" else values[-1]
            step = min(target - items[key], left)
            if step <= 0:
                continue
            fits = [v for v in values if v <= items[key] + step]
            new = max(fits)
            left -= new - items[key]
            items[key] = new
    result = score(instrument, dict(items))
    if isinstance(result, list) or result.total != total:
        raise AssertionError(f"could not reach {instrument} total {total}: {result}")
    return result


def _add_assessment(
    db: Session,
    patient: Patient,
    instrument: str,
    total: int,
    on: date,
    phase: str,
    seed: int,
    simulated: bool,
) -> None:
    scored = items_for_total(instrument, total, seed)
    a = Assessment(patient_id=patient.id, instrument=instrument)
    db.add(a)
    db.flush()
    db.add(
        AssessmentVersion(
            assessment_id=a.id,
            version=1,
            assessed_on=on,
            assessor=f"{SIMULATED_ASSESSOR} (generated)" if simulated else "AB",
            phase=phase,
            arm=patient.affected_side,
            items=scored.items,
            implied_items=scored.implied,
            subtotals=scored.subtotals,
            total=scored.total,
            notes="[simulated] generated record" if simulated else "",
        )
    )


def make_history(
    db: Session,
    *,
    site_id: int,
    code: str = "SYN-001",
    sessions: int = 18,
    trials: int = 30,
    samples_per_trial: int = 200,
    start: date = date(2026, 9, 1),
) -> Patient:
    """A patient with ``sessions`` completed sessions of ``trials`` trials and known values.

    Assisted error of trial k of session s: ``0.05 * 0.97**s * (0.4 + 0.6 * 0.85**k)``
    rad; FMA-UE 20 -> 26 -> 32 and ARAT 10 -> 14 -> 19 (baseline, interim, discharge).
    """
    patient = Patient(
        site_id=site_id,
        code=code,
        sex="female",
        birth_year=1961,
        affected_side="right",
        stroke_type="ischemic",
        stroke_date=start - timedelta(days=400),
        max_pulse_width_us=250,
    )
    db.add(patient)
    db.flush()
    schema = {"t": ["s", "time"], "q_b": ["rad", "angle b"], "q_ref_b": ["rad", "reference b"]}
    t = np.linspace(0.0, 5.0, samples_per_trial)
    blob = sample_codec.encode({"t": t, "q_b": np.sin(t), "q_ref_b": np.sin(t) + 0.01})
    for s in range(sessions):
        day = datetime.combine(start + timedelta(days=2 * s), datetime.min.time(), tzinfo=UTC)
        began = day + timedelta(hours=10)
        row = RehabSession(
            patient_id=patient.id,
            kind="exo3d_fes",
            pacing="batch",
            protocol={"trials": trials, "support_fraction": 0.5, "max_pulse_width_us": 250},
            status="completed",
            error_unit="rad",
            trials_total=trials,
            trials_done=trials,
            created_at=began,
            started_at=began,
            finished_at=began + timedelta(minutes=25),
        )
        db.add(row)
        db.flush()
        db.add(SessionEvent(session_id=row.id, kind="completed", detail="", at=began))
        if s == 3:
            db.add(
                SessionEvent(
                    session_id=row.id,
                    kind="pulse_width_clipped",
                    detail="trial 2 at 3.10 s: pulse width clipped to 250 us",
                    at=began,
                )
            )
        for k in range(trials):
            err = known_error(s, k)
            db.add(
                Trial(
                    session_id=row.id,
                    index=k,
                    label="assisted",
                    rms_error=err,
                    error_unit="rad",
                    joint_rms_error={"b": err * 1.1, "e": err * 0.9},
                    metrics={
                        "mean_pulse_width_deltoid_us": 100.0 + s,
                        "mean_pulse_width_triceps_us": 80.0 + s,
                        "peak_pulse_width_us": 200.0 + s,
                        "hand_rms_error_m": err / 2,
                        "ilc_updated": 1.0,
                        # the identified arm's error against the hidden truth (known value)
                        "id_arm_gravity_error_percent": 2.5 + s,
                    },
                    duration_s=14.0,
                    started_at=began + timedelta(seconds=20 * k),
                    ended_at=began + timedelta(seconds=20 * k + 14),
                    sample_schema=schema,
                    samples=blob,
                )
            )
    for instrument, totals in (("fmaue", (20, 26, 32)), ("arat", (10, 14, 19))):
        for n, (total, phase, day_no) in enumerate(
            zip(
                totals,
                ("baseline", "interim", "discharge"),
                (0, sessions, 2 * sessions),
                strict=True,
            )
        ):
            _add_assessment(
                db,
                patient,
                instrument,
                total,
                start + timedelta(days=day_no - 1),
                phase,
                seed=n,
                simulated=n > 0,
            )
    db.commit()
    return patient


def known_error(session: int, trial: int) -> float:
    """The assisted error ``make_history`` stores for trial ``trial`` of session ``session``."""
    return 0.05 * 0.97**session * (0.4 + 0.6 * 0.85**trial)

"""Programme outcomes of simulated patients: does the measured recovery follow the drawn one?

For each virtual patient of a site (``rehab demo``'s ``DEMO``, or a study's patients) this
reads the stored sessions and assessments through :func:`backend.reports.service.history`,
the same rows the progress report shows, and computes, by these definitions (fixed before
any run; ``rehab demo`` prints them at its end and ``rehab outcomes SITE`` any time):

- **unassisted error**: per session, the mean RMS error of its unassisted tracking tests
  (start and end blocks together, every task); the programme's change is the mean of the
  last :data:`WINDOW` completed sessions against the mean of the first :data:`WINDOW`, in
  per cent of the first (negative = better);
- **stimulation**: per session, the mean pulse width over its assisted trials and
  stimulated muscles (the kind's ``mean_pulse_width`` metrics); change as above;
- **assisted error**: the mean RMS error of the assisted trials of the last
  :data:`WINDOW` sessions, in mm where the unit is a length (exo3d_fes: its declared hand
  error ``hand_rms_error_m``, the distance of the hand from the sphere, because its trial
  error is in joint radians);
- **FMA-UE change**: discharge total minus baseline total (the last assessment minus the
  baseline one).

Criteria (from the virtual-patients issue's clinical claims of paper 003): a patient drawn
to recover (prognosis ``good`` or ``slow``) has its unassisted error fall by at least 10 %,
its stimulation fall, and its assisted error stay under 15 mm; a patient drawn not to
recover (``poor``) keeps its unassisted error within +-10 %. Across patients, the Pearson
correlation of the FMA-UE change with the fall of the unassisted error (``-change``) says
whether the measured error and the simulated score move together (FMA-UE comes from the
capacity, the error from the simulation): reported with its n and p (scipy.stats.pearsonr),
never judged on fewer than 3 patients.
"""

from __future__ import annotations

import math
import statistics
from dataclasses import asdict, dataclass
from typing import Any

from sqlalchemy import select
from sqlalchemy.orm import Session

from backend.patients.models import Patient
from backend.reports.service import SessionSummary, history
from backend.sites.models import Site

__all__ = ["WINDOW", "PatientOutcome", "site_outcomes"]

#: sessions averaged at each end of the programme
WINDOW = 3
RECOVERY_FALL_PCT = 10.0
NON_RECOVERY_BAND_PCT = 10.0
ASSISTED_LIMIT_MM = 15.0
_TO_MM = {"m": 1000.0, "cm": 10.0, "mm": 1.0}


@dataclass(frozen=True)
class PatientOutcome:
    code: str
    kind: str
    prognosis: str | None
    sessions: int
    unassisted_first: float | None
    unassisted_last: float | None
    unassisted_unit: str
    unassisted_change_pct: float | None
    stimulation_first_us: float | None
    stimulation_last_us: float | None
    stimulation_change_pct: float | None
    assisted_last_mm: float | None
    fma_baseline: int | None
    fma_discharge: int | None
    verdict: str

    @property
    def fma_change(self) -> int | None:
        if self.fma_baseline is None or self.fma_discharge is None:
            return None
        return self.fma_discharge - self.fma_baseline


def _mean(values: list[float | None]) -> float | None:
    kept = [v for v in values if v is not None and math.isfinite(v)]
    return statistics.fmean(kept) if kept else None


def _change_pct(first: float | None, last: float | None) -> float | None:
    if first is None or last is None or first == 0:
        return None
    return 100.0 * (last - first) / first


def _unassisted(s: SessionSummary) -> float | None:
    return _mean([t.rms_error for t in s.unassisted])


def _assisted_mm(s: SessionSummary) -> float | None:
    values: list[float | None] = []
    for t in s.assisted:
        if "hand_rms_error_m" in t.metrics:
            values.append(1000.0 * t.metrics["hand_rms_error_m"])
        elif t.error_unit in _TO_MM:
            values.append(_TO_MM[t.error_unit] * t.rms_error)
    return _mean(values)


def _verdict(
    prognosis: str | None,
    unassisted: float | None,
    stimulation: float | None,
    assisted_mm: float | None,
) -> str:
    if prognosis in ("good", "slow"):
        failed = []
        if unassisted is None or unassisted > -RECOVERY_FALL_PCT:
            failed.append(f"unassisted error did not fall by {RECOVERY_FALL_PCT:g} %")
        if stimulation is not None and stimulation >= 0:
            failed.append("stimulation did not fall")
        if assisted_mm is not None and assisted_mm >= ASSISTED_LIMIT_MM:
            failed.append(f"assisted error not under {ASSISTED_LIMIT_MM:g} mm")
        return "recovers as drawn" if not failed else "; ".join(failed)
    if prognosis == "poor":
        if unassisted is None:
            return "no unassisted tests"
        if abs(unassisted) <= NON_RECOVERY_BAND_PCT:
            return "stays as drawn"
        return f"unassisted error changed {unassisted:+.1f} % (band +-{NON_RECOVERY_BAND_PCT:g})"
    return "no prognosis drawn"


def patient_outcome(*, db: Session, patient: Patient) -> PatientOutcome:
    h = history(db=db, patient=patient, pseudonymised=True)
    done = h.completed
    head, tail = done[:WINDOW], done[-WINDOW:]
    u_first = _mean([_unassisted(s) for s in head])
    u_last = _mean([_unassisted(s) for s in tail])
    p_first = _mean([s.mean_pulse_width_us for s in head])
    p_last = _mean([s.mean_pulse_width_us for s in tail])
    assisted = _mean([_assisted_mm(s) for s in tail])
    fma = h.by_instrument("fmaue")
    base = h.baseline("fmaue")
    overrides = patient.population_overrides or {}
    prognosis = overrides.get("prognosis")
    u_change = _change_pct(u_first, u_last)
    p_change = _change_pct(p_first, p_last)
    unit = next((t.error_unit for s in done for t in s.unassisted), "")
    return PatientOutcome(
        code=patient.code,
        kind=done[0].kind if done else "",
        prognosis=str(prognosis) if prognosis is not None else None,
        sessions=len(done),
        unassisted_first=u_first,
        unassisted_last=u_last,
        unassisted_unit=unit,
        unassisted_change_pct=u_change,
        stimulation_first_us=p_first,
        stimulation_last_us=p_last,
        stimulation_change_pct=p_change,
        assisted_last_mm=assisted,
        fma_baseline=base.total if base is not None else None,
        fma_discharge=fma[-1].total if fma else None,
        verdict=_verdict(
            str(prognosis) if prognosis is not None else None, u_change, p_change, assisted
        ),
    )


def site_outcomes(*, db: Session, site_code: str) -> dict[str, Any]:
    """Every simulated patient's outcome at site ``site_code``, and the correlation."""
    site = db.scalars(select(Site).where(Site.code == site_code)).one_or_none()
    if site is None:
        raise LookupError(f"no site {site_code!r}")
    patients = db.scalars(
        select(Patient)
        .where(Patient.site_id == site.id, Patient.population_preset.is_not(None))
        .order_by(Patient.code)
    ).all()
    rows = [patient_outcome(db=db, patient=p) for p in patients]
    pairs = [
        (-r.unassisted_change_pct, float(r.fma_change))
        for r in rows
        if r.unassisted_change_pct is not None and r.fma_change is not None
    ]
    correlation: dict[str, Any] = {"n": len(pairs), "r": None, "p": None}
    if len(pairs) >= 3 and len({a for a, _ in pairs}) > 1 and len({b for _, b in pairs}) > 1:
        from scipy.stats import pearsonr

        res = pearsonr([a for a, _ in pairs], [b for _, b in pairs])
        correlation.update(r=float(res.statistic), p=float(res.pvalue))
    return {
        "site": site_code,
        "window_sessions": WINDOW,
        "definitions": __doc__,
        "patients": [{**asdict(r), "fma_change": r.fma_change} for r in rows],
        "correlation_fma_change_vs_unassisted_fall": correlation,
    }


def format_outcomes(result: dict[str, Any]) -> str:
    """Aligned lines for a terminal."""

    def f(v: Any, spec: str) -> str:
        return "-" if v is None else format(v, spec)

    lines = [
        f"{'patient':<8} {'kind':<13} {'prognosis':<9} {'unassisted':>22} {'change':>7} "
        f"{'stim us':>13} {'change':>7} {'assisted':>9} {'FMA-UE':>9}  verdict"
    ]
    for r in result["patients"]:
        lines.append(
            f"{r['code']:<8} {r['kind']:<13} {r['prognosis'] or '-':<9} "
            f"{f(r['unassisted_first'], '.4g'):>9} -> {f(r['unassisted_last'], '.4g'):<6}"
            f"{r['unassisted_unit']:<4} {f(r['unassisted_change_pct'], '+.1f'):>6}% "
            f"{f(r['stimulation_first_us'], '.0f'):>5} -> {f(r['stimulation_last_us'], '.0f'):<4}"
            f"{f(r['stimulation_change_pct'], '+.1f'):>6}% "
            f"{f(r['assisted_last_mm'], '.1f'):>6} mm "
            f"{f(r['fma_baseline'], 'd'):>3}->{f(r['fma_discharge'], 'd'):<3}  {r['verdict']}"
        )
    c = result["correlation_fma_change_vs_unassisted_fall"]
    lines.append(
        f"FMA-UE change vs fall of the unassisted error: r = {f(c['r'], '.2f')}, "
        f"p = {f(c['p'], '.3f')}, n = {c['n']} (first and last {result['window_sessions']} "
        "sessions)"
    )
    return "\n".join(lines)

"""A study's PDF report: design, per outcome the mean over sessions per arm with its 95 %
CI band, the summary table, and a forest plot and table of the differences between arms.
Built with the progress report's own styles and figure helpers (``backend.reports.pdf``)."""

from __future__ import annotations

import io
from typing import Any

from reportlab.lib.pagesizes import A4
from reportlab.lib.units import cm
from reportlab.platypus import Flowable, Paragraph, SimpleDocTemplate, Spacer

from backend.reports.pdf import BODY, H1, H2, SMALL, _figure, _image, _session_axis, _table, fmt
from backend.studies.models import Study
from backend.studies.schemas import StudyResults

COLOURS = ["#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b"]


def _outcome(study: Study, res: StudyResults, outcome: str) -> list[Flowable]:
    rows = [s for s in res.summaries if s.outcome == outcome]
    unit = rows[0].unit if rows else ""
    fig, ax = _figure(16, 6)
    for i, arm in enumerate(a["name"] for a in study.arms):
        pts = sorted(
            (s for s in rows if s.arm == arm and s.mean is not None), key=lambda s: s.session
        )
        if not pts:
            continue
        x = [s.session for s in pts]
        ax.plot(x, [s.mean for s in pts], "-o", color=COLOURS[i % 6], ms=3, lw=1.2, label=arm)
        band = [s for s in pts if s.ci_low is not None and s.ci_high is not None]
        if len(band) > 1:
            ax.fill_between(
                [s.session for s in band],
                [s.ci_low for s in band],
                [s.ci_high for s in band],
                color=COLOURS[i % 6],
                alpha=0.15,
                lw=0,
            )
    _session_axis(ax, list(range(study.sessions_per_patient + 1)))
    ax.set_ylabel(f"{outcome} ({unit})" if unit else outcome, fontsize=7)
    ax.legend(fontsize=7, frameon=False)
    table = [["Arm", "Session", "n", "Mean", "SD", "95 % CI"]]
    table += [
        [
            s.arm,
            "baseline" if s.session == 0 else str(s.session),
            str(s.n),
            fmt(s.mean),
            fmt(s.sd),
            f"{fmt(s.ci_low)} to {fmt(s.ci_high)}",
        ]
        for s in rows
    ]
    return [
        Paragraph(f"{outcome} ({unit})" if unit else outcome, H2),
        _image(fig, 16, 6),
        _table(table, align_right_from=1),
    ]


def _forest(res: StudyResults) -> list[Flowable]:
    shown = [c for c in res.comparisons if c.difference is not None]
    if not shown:
        return [Paragraph("No difference between arms can be computed yet.", BODY)]
    fig, ax = _figure(16, max(3.0, 0.7 * len(shown) + 1.5))
    for y, c in enumerate(reversed(shown)):
        lo = c.ci_low if c.ci_low is not None else c.difference
        hi = c.ci_high if c.ci_high is not None else c.difference
        ax.plot([lo, hi], [y, y], color="#333", lw=1.2)
        ax.plot([c.difference], [y], "s", color="#333", ms=4)
    ax.axvline(0.0, color="#888", lw=0.8, ls="--")
    ax.set_yticks(range(len(shown)))
    ax.set_yticklabels(
        [
            f"{c.outcome} {c.measure.replace('_', ' ')}: {c.arm} - {c.reference}"
            for c in reversed(shown)
        ],
        fontsize=6,
    )
    ax.set_xlabel("difference (arm - reference), each outcome in its unit", fontsize=7)
    fig.subplots_adjust(left=0.45)
    table = [["Outcome", "Measure", "Arm - reference", "Difference", "95 % CI", "t", "p"]]
    table += [
        [
            c.outcome,
            c.measure.replace("_", " "),
            f"{c.arm} - {c.reference}",
            fmt(c.difference),
            f"{fmt(c.ci_low)} to {fmt(c.ci_high)}",
            fmt(c.statistic),
            fmt(c.p_value, 2),
        ]
        for c in shown
    ]
    return [
        Paragraph("Differences between arms", H2),
        _image(fig, 16, max(3.0, 0.7 * len(shown) + 1.5)),
        _table(table, align_right_from=3),
        Paragraph(f"Test: {shown[0].test}; 95 % Welch intervals.", SMALL),
    ]


def build_study_pdf(study: Study, res: StudyResults) -> bytes:
    buf = io.BytesIO()
    doc = SimpleDocTemplate(
        buf,
        pagesize=A4,
        leftMargin=1.8 * cm,
        rightMargin=1.8 * cm,
        topMargin=1.5 * cm,
        bottomMargin=1.5 * cm,
        title=f"In-silico study {study.id}",
        author="rehab-station",
        subject="In-silico study report (simulated patients)",
        invariant=1,
    )
    arms = "; ".join(f"{a['name']}: {a['kind']}" for a in study.arms)
    story: list[Any] = [
        Paragraph(f"In-silico study {study.id}: {study.name}", H1),
        Paragraph(
            f"Simulated patients only ({study.population_preset}, seed {study.seed}, "
            f"{study.n_patients} patients randomised to {len(study.arms)} arms: {arms}); "
            f"{study.sessions_per_patient} sessions per patient. Status: {study.status}.",
            BODY,
        ),
        Spacer(1, 6),
    ]
    for outcome in study.outcomes:
        story += _outcome(study, res, outcome)
    story += _forest(res)
    doc.build(story)
    return buf.getvalue()

"""The patient progress report as a PDF (reportlab layout, matplotlib Agg plots).

What it shows follows ``docs/CLINICAL.md`` ("What a progress report shows"): the
pseudonymised patient and programme, FMA-UE and ARAT with change from baseline and
the clinically important difference, per-session errors, stimulation, assistance and
safety events, trends as plots with their numbers in a table beside each plot, and
adherence. Every number comes from ``backend.reports.service.History``.
"""

from __future__ import annotations

import io
from collections.abc import Sequence
from datetime import date
from typing import Any

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt
from matplotlib.figure import Figure
from reportlab.lib import colors
from reportlab.lib.pagesizes import A4
from reportlab.lib.styles import ParagraphStyle, getSampleStyleSheet
from reportlab.lib.units import cm
from reportlab.platypus import (
    Flowable,
    Image,
    KeepTogether,
    PageBreak,
    Paragraph,
    SimpleDocTemplate,
    Spacer,
    Table,
    TableStyle,
)

from backend.assessments.instruments import CATALOGS
from backend.reports.service import AssessmentRow, History, age_band, months_since
from backend.sites.time_zones import local_day, zone

PAGE_W, PAGE_H = A4
MARGIN = 1.6 * cm
CONTENT_W = PAGE_W - 2 * MARGIN
INK = colors.HexColor("#1f2933")
MUTED = colors.HexColor("#616e7c")
RULE = colors.HexColor("#cbd2d9")
HEAD_BG = colors.HexColor("#e4e7eb")
ACCENT = "#1f6feb"
ACCENT2 = "#d9480f"
DPI = 130

_styles = getSampleStyleSheet()
H1 = ParagraphStyle("h1", parent=_styles["Heading1"], fontSize=16, spaceAfter=4, textColor=INK)
H2 = ParagraphStyle(
    "h2", parent=_styles["Heading2"], fontSize=12, spaceBefore=10, spaceAfter=4, textColor=INK
)
BODY = ParagraphStyle("body", parent=_styles["BodyText"], fontSize=9, leading=12, textColor=INK)
SMALL = ParagraphStyle("small", parent=BODY, fontSize=7.5, leading=9.5, textColor=MUTED)
CELL = ParagraphStyle("cell", parent=BODY, fontSize=7.5, leading=9)


def fmt(value: float | None, digits: int = 3) -> str:
    """Numbers as the tables print them (3 significant digits; '-' when absent)."""
    if value is None:
        return "-"
    return f"{value:#.{digits}g}".rstrip(".")


def fmt_pw(value: float | None) -> str:
    return "-" if value is None else f"{value:.0f}"


def _table(
    rows: Sequence[Sequence[Any]],
    widths: Sequence[float] | None = None,
    *,
    font_size: float = 7.5,
    align_right_from: int = 1,
    align_right_to: int = -1,
) -> Table:
    """A report table; columns ``align_right_from`` to ``align_right_to`` (numbers) right."""
    table = Table([list(r) for r in rows], colWidths=widths, repeatRows=1, hAlign="LEFT")
    table.setStyle(
        TableStyle(
            [
                ("FONT", (0, 0), (-1, -1), "Helvetica", font_size),
                ("FONT", (0, 0), (-1, 0), "Helvetica-Bold", font_size),
                ("TEXTCOLOR", (0, 0), (-1, -1), INK),
                ("BACKGROUND", (0, 0), (-1, 0), HEAD_BG),
                ("LINEBELOW", (0, 0), (-1, 0), 0.6, RULE),
                ("LINEBELOW", (0, -1), (-1, -1), 0.6, RULE),
                ("ALIGN", (align_right_from, 0), (align_right_to, -1), "RIGHT"),
                ("VALIGN", (0, 0), (-1, -1), "TOP"),
                ("TOPPADDING", (0, 0), (-1, -1), 1.5),
                ("BOTTOMPADDING", (0, 0), (-1, -1), 1.5),
                ("LEFTPADDING", (0, 0), (-1, -1), 3),
                ("RIGHTPADDING", (0, 0), (-1, -1), 3),
                *[
                    ("BACKGROUND", (0, i), (-1, i), colors.HexColor("#f5f7fa"))
                    for i in range(2, len(rows), 2)
                ],
            ]
        )
    )
    return table


def _figure(width_cm: float, height_cm: float) -> tuple[Figure, Any]:
    fig = plt.figure(figsize=(width_cm / 2.54, height_cm / 2.54), dpi=DPI)
    ax = fig.add_subplot(1, 1, 1)
    ax.tick_params(labelsize=7)
    ax.grid(True, color="#e4e7eb", linewidth=0.6)
    for side in ("top", "right"):
        ax.spines[side].set_visible(False)
    return fig, ax


def _integer_ticks(axis: Any) -> None:
    """Whole-number ticks only, even when the data span a single number."""
    from matplotlib.ticker import MaxNLocator

    axis.set_major_locator(MaxNLocator(integer=True, nbins=9, min_n_ticks=1))


def _session_axis(ax: Any, numbers: Sequence[int]) -> None:
    _integer_ticks(ax.xaxis)
    ax.set_xlim(min(numbers) - 0.5, max(numbers) + 0.5)
    ax.set_xlabel("session", fontsize=7)


def _image(fig: Figure, width_cm: float, height_cm: float, bottom: float = 0.15) -> Image:
    buf = io.BytesIO()
    # fixed margins: tight_layout() measured every label and cost a quarter of the report
    fig.subplots_adjust(left=0.15, right=0.97, top=0.96, bottom=bottom)
    fig.savefig(buf, format="png", dpi=DPI)
    plt.close(fig)
    buf.seek(0)
    return Image(buf, width=width_cm * cm, height=height_cm * cm)


def _side_by_side(left: Flowable, right: Flowable, left_w: float) -> Table:
    t = Table([[left, right]], colWidths=[left_w, CONTENT_W - left_w], hAlign="LEFT")
    t.setStyle(
        TableStyle(
            [
                ("VALIGN", (0, 0), (-1, -1), "TOP"),
                ("LEFTPADDING", (0, 0), (-1, -1), 0),
                ("RIGHTPADDING", (0, 0), (0, 0), 6),
            ]
        )
    )
    return t


# --------------------------------------------------------------------------- sections


def _patient_section(h: History, today: date) -> list[Flowable]:
    p = h.patient
    done = h.completed
    kinds = sorted({s.kind for s in h.sessions})
    first = min((s.day for s in h.sessions), default=None)
    last = max((s.day for s in h.sessions), default=None)
    trials = sum(len(s.trials) for s in h.sessions)
    minutes = sum(s.trial_time_min for s in h.sessions)
    age = (
        f"{age_band(p.birth_year, today)} years"
        if h.pseudonymised
        else (f"{today.year - p.birth_year} years" if p.birth_year else "-")
    )
    since = months_since(p.stroke_date, today)
    adherence = h.adherence
    left = [
        ["Patient", ""],
        ["Code", p.code],
        ["Site", h.site_code],
        ["Sex", p.sex or "-"],
        ["Age", age if p.birth_year else "-"],
        ["Affected side", p.affected_side],
        ["Stroke", p.stroke_type or "-"],
        ["Time since stroke", f"{since} months" if since is not None else "-"],
        ["Max pulse width", f"{p.max_pulse_width_us} us"],
    ]
    right = [
        ["Programme", ""],
        ["Station", ", ".join(kinds) or "-"],
        ["Period", f"{first} to {last} ({h.time_zone})" if first else "-"],
        ["Sessions planned", str(h.planned_sessions)],
        ["Sessions completed", str(len(done))],
        [
            "Adherence",
            f"{100 * adherence:.0f} % ({len(done)} of {h.planned_sessions})"
            if adherence is not None
            else "-",
        ],
        ["Trials", str(trials)],
        ["Time in trials", f"{minutes:.0f} min"],
        [
            "Trial time per session",
            fmt(_mean([s.trial_time_min for s in done]), 3) + " min (mean)",
        ],
    ]
    w = CONTENT_W / 2 - 4
    lt = _table(left, [3.2 * cm, w - 3.2 * cm], align_right_from=99, font_size=8.5)
    rt = _table(right, [3.6 * cm, w - 3.6 * cm], align_right_from=99, font_size=8.5)
    return [_side_by_side(lt, rt, CONTENT_W / 2)]


def _mean(values: Sequence[float]) -> float | None:
    return sum(values) / len(values) if values else None


def change_rows(rows: Sequence[AssessmentRow], baseline: AssessmentRow | None) -> list[list[str]]:
    """Table rows: date, phase, total/max, change from baseline, passes the MCID, source."""
    out = [["Date", "Phase", "Total", "Change", ">= MCID", "Source"]]
    for a in rows:
        mcid = CATALOGS[a.instrument].mcid
        change = a.total - baseline.total if baseline is not None else None
        is_base = baseline is not None and a.id == baseline.id
        out.append(
            [
                a.assessed_on.isoformat(),
                a.phase.replace("_", "-"),
                f"{a.total} / {a.max_total}",
                "baseline" if is_base or change is None else f"{change:+d}",
                "-" if is_base or change is None else ("yes" if change >= mcid else "no"),
                "simulated" if a.simulated else "assessed",
            ]
        )
    return out


def _assessment_section(h: History) -> list[Flowable]:
    out: list[Flowable] = [Paragraph("Clinical assessments", H2)]
    if not h.assessments:
        out.append(Paragraph("No FMA-UE or ARAT assessment in this period.", BODY))
        return out
    any_sim = any(a.simulated for a in h.assessments)
    for instrument in ("fmaue", "arat"):
        rows = h.by_instrument(instrument)
        if not rows:
            continue
        cat = CATALOGS[instrument]
        base = h.baseline(instrument)
        fig, ax = _figure(8.0, 5.2)
        days = [a.assessed_on for a in rows]
        totals = [a.total for a in rows]
        ax.plot(days, totals, "o-", color=ACCENT, linewidth=1.5, markersize=4)
        for a in rows:
            if a.simulated:
                ax.plot([a.assessed_on], [a.total], "o", mfc="white", mec=ACCENT, markersize=5)
        if base is not None:
            ax.axhline(base.total + cat.mcid, color=ACCENT2, linestyle="--", linewidth=1)
            ax.text(
                days[0],
                base.total + cat.mcid,
                f" baseline + MCID ({cat.mcid:g})",
                fontsize=6.5,
                color=ACCENT2,
                va="bottom",
            )
        ax.set_ylim(0, cat.max_total)
        ax.set_ylabel(f"{'FMA-UE' if instrument == 'fmaue' else 'ARAT'} total", fontsize=7)
        import matplotlib.dates as mdates

        locator = mdates.AutoDateLocator(minticks=3, maxticks=5)
        ax.xaxis.set_major_locator(locator)
        ax.xaxis.set_major_formatter(mdates.ConciseDateFormatter(locator))
        ax.tick_params(axis="x", labelsize=6)
        ax.xaxis.get_offset_text().set_fontsize(6)
        title = "FMA-UE motor (0-66)" if instrument == "fmaue" else "ARAT (0-57)"
        table = _table(
            change_rows(rows, base),
            [1.7 * cm, 1.5 * cm, 1.5 * cm, 1.3 * cm, 1.2 * cm, 1.5 * cm],
            align_right_from=2,
        )
        groups = list(cat.groups)
        sub = [["Date", *[g if instrument == "arat" else f"{g}" for g in groups]]]
        for a in rows:
            sub.append([a.assessed_on.isoformat(), *[str(a.subtotals.get(g, "-")) for g in groups]])
        gmax = {g: sum(max(i.allowed) for i in cat.items if i.group == g) for g in groups}
        sub[0] = ["Subtotals", *[f"{g} (/{gmax[g]})" for g in groups]]
        right: list[Flowable] = [
            Paragraph(f"<b>{title}</b>, MCID {cat.mcid:g} points", BODY),
            Spacer(1, 2),
            table,
            Spacer(1, 4),
            _table(sub, [1.7 * cm] + [(8.7 * cm - 1.7 * cm) / len(groups)] * len(groups)),
        ]
        out.append(
            KeepTogether([_side_by_side(_image(fig, 8.0, 5.2), right, 8.2 * cm), Spacer(1, 6)])
        )
    note = (
        "Change is from the baseline assessment; '>= MCID' says whether it reaches the minimal "
        "clinically important difference (FMA-UE 10 points, ARAT 5.7 points)."
    )
    if any_sim:
        note += (
            " <b>Simulated</b> assessments were derived by the demo from the virtual patient's "
            "recovered capacity; they are not clinical measurements (open markers in the plot)."
        )
    out.append(Paragraph(note, SMALL))
    return out


def _error_trend(h: History) -> list[Flowable]:
    s = [x for x in h.sessions if x.trials]
    unit = h.error_unit or "1"
    heading = Paragraph("Tracking error across sessions", H2)
    if not s:
        return [heading, Paragraph("No trials in this period.", BODY)]
    nums = [x.number for x in s]
    fig, ax = _figure(8.5, 7.0)
    ax.plot(nums, [x.assisted_first for x in s], "o-", color=ACCENT2, ms=3, lw=1.2)
    ax.plot(nums, [x.assisted_last for x in s], "s-", color=ACCENT, ms=3, lw=1.2)
    labels = ["assisted, first trial", "assisted, last trial"]
    has_unassisted = any(x.unassisted for x in s)
    if has_unassisted:
        ax.plot(nums, [x.unassisted_start for x in s], "^--", color="#7048e8", ms=3, lw=1)
        ax.plot(nums, [x.unassisted_end for x in s], "v--", color="#2b8a3e", ms=3, lw=1)
        labels += ["unassisted, start", "unassisted, end"]
    ax.legend(
        labels, fontsize=6.5, frameon=False, loc="upper center", bbox_to_anchor=(0.5, -0.2), ncol=2
    )
    _session_axis(ax, nums)
    ax.set_ylabel(f"RMS tracking error ({unit})", fontsize=7)
    ax.set_ylim(bottom=0)
    rows = [["#", "Unassist. start", "Unassist. end", "Assist. first", "Assist. last"]]
    for x in s:
        rows.append(
            [
                str(x.number),
                fmt(x.unassisted_start),
                fmt(x.unassisted_end),
                fmt(x.assisted_first),
                fmt(x.assisted_last),
            ]
        )
    table = _table(rows, [0.7 * cm, 2.0 * cm, 2.0 * cm, 1.8 * cm, 1.8 * cm])
    plot = _side_by_side(_image(fig, 8.5, 7.0, bottom=0.27), table, 8.7 * cm)
    note = f"RMS error in {unit}, as the station defines it."
    if not has_unassisted:
        note += (
            " The station kinds used recorded no unassisted trials, so the unassisted error at "
            "the start and end of a session is not available ('-')."
        )
    return [KeepTogether([heading, plot, Paragraph(note, SMALL)])]


def _stimulation_trend(h: History) -> list[Flowable]:
    s = [x for x in h.sessions if x.trials]
    if not s:
        return []
    if all(x.peak_pulse_width_us is None for x in s):
        kinds = ", ".join(sorted({x.kind for x in s}))
        return [
            Paragraph("Stimulation across sessions", H2),
            Paragraph(f"No stimulation recorded: the station ({kinds}) applies none.", BODY),
        ]
    nums = [x.number for x in s]
    fig, ax = _figure(8.5, 6.0)
    ax.plot(nums, [x.mean_pulse_width_us for x in s], "o-", color=ACCENT, ms=3, lw=1.2)
    ax.plot(nums, [x.peak_pulse_width_us for x in s], "^-", color=ACCENT2, ms=3, lw=1.2)
    ax.axhline(h.patient.max_pulse_width_us, color="#616e7c", ls=":")
    ax.legend(["mean", "peak", "patient limit"], fontsize=6.5, frameon=False)
    _session_axis(ax, nums)
    ax.set_ylabel("pulse width (us)", fontsize=7)
    ax.set_ylim(0, max(310, h.patient.max_pulse_width_us + 10))
    rows = [["#", "Mean PW (us)", "Peak PW (us)", "End fitness"]]
    for x in s:
        rows.append(
            [
                str(x.number),
                fmt_pw(x.mean_pulse_width_us),
                fmt_pw(x.peak_pulse_width_us),
                fmt(x.fatigue),
            ]
        )
    table = _table(rows, [0.7 * cm, 2.3 * cm, 2.3 * cm, 1.6 * cm])
    return [
        KeepTogether(
            [
                Paragraph("Stimulation across sessions", H2),
                _side_by_side(_image(fig, 8.5, 6.0), table, 8.7 * cm),
                Paragraph(
                    "Mean: the mean pulse width over the trials and stimulated muscles of a "
                    "session; peak: the largest pulse width applied in the session. End fitness: "
                    "the stimulated muscle's fitness at the end of the trials (1 rested, lower "
                    "is fatigued), where the station models fatigue.",
                    SMALL,
                ),
            ]
        )
    ]


def _convergence(h: History) -> list[Flowable]:
    s = [x for x in h.sessions if x.assisted]
    if not s:
        return []
    unit = h.error_unit or "1"
    fig, ax = _figure(8.5, 6.5)
    cmap = plt.get_cmap("viridis")
    # half a session either side, so one session (or two) still gets a readable bar
    norm = plt.Normalize(s[0].number - 0.5, s[-1].number + 0.5)
    for x in s:
        ax.plot(
            [t.index + 1 for t in x.assisted],
            [t.rms_error for t in x.assisted],
            color=cmap(norm(x.number)),
            lw=1,
        )
    cb = fig.colorbar(plt.cm.ScalarMappable(cmap=cmap, norm=norm), ax=ax, pad=0.02)
    _integer_ticks(cb.ax.yaxis)
    cb.set_label("session", fontsize=7)
    cb.ax.tick_params(labelsize=6)
    _integer_ticks(ax.xaxis)
    ax.set_xlabel("trial", fontsize=7)
    ax.set_ylabel(f"RMS error ({unit})", fontsize=7)
    ax.set_ylim(bottom=0)
    rows = [["#", "Trials", "First", "Best", "Last", "Last/first"]]
    for x in s:
        first, last = x.assisted_first, x.assisted_last
        ratio = last / first if first and last is not None else None
        rows.append(
            [
                str(x.number),
                str(len(x.assisted)),
                fmt(first),
                fmt(x.assisted_best),
                fmt(last),
                f"{100 * ratio:.0f} %" if ratio is not None else "-",
            ]
        )
    table = _table(rows, [0.7 * cm, 1.1 * cm, 1.5 * cm, 1.5 * cm, 1.5 * cm, 1.6 * cm])
    learns = any(k.startswith("ilc") or k == "algorithm" for x in s for k in x.protocol)
    note = (
        "Each line is one session's assisted trials: the iterative learning controller "
        "lowers the error from trial to trial."
        if learns
        else "Each line is one session's training trials (this station has no learning "
        "controller: changes come from the patient)."
    )
    title = "Assisted error by trial (ILC convergence)" if learns else "Error by trial"
    return [
        KeepTogether(
            [
                Paragraph(title, H2),
                _side_by_side(_image(fig, 8.5, 6.5), table, 8.7 * cm),
                Paragraph(note + " Every trial's value is in the appendix.", SMALL),
            ]
        )
    ]


def _identification(h: History) -> list[Flowable]:
    """Per session, how far the controller's identified model is from the virtual patient.

    The stations identify the model their controllers use from the session's own tests
    and report the error against the simulated patient's hidden truth as ``id_*``
    metrics (declared with labels and units by the kind); the first trial of a session
    that carries them stands for the session (the model is identified once per session).
    """
    from sim.kinds import get_kind

    by_kind: dict[str, list[tuple[int, dict[str, float]]]] = {}
    for x in h.completed:
        t = next((t for t in x.trials if any(k.startswith("id_") for k in t.metrics)), None)
        if t is not None:
            ids = {k: v for k, v in t.metrics.items() if k.startswith("id_")}
            by_kind.setdefault(x.kind, []).append((x.number, ids))
    if not by_kind:
        return []
    out: list[Flowable] = [
        Paragraph("Model identification", H2),
        Paragraph(
            "The controllers use only the model identified from each session's own tests. "
            "For a simulated patient each value is the identified model's error against "
            "the virtual patient's hidden parameters (per cent unless a unit is given); "
            "'failed' counts a test whose fit was refused (the station then keeps its "
            "defaults and says so in its events).",
            SMALL,
        ),
    ]
    for kind, sessions in by_kind.items():
        names = sorted({k for _, ids in sessions for k in ids})
        try:
            declared = get_kind(kind)
        except KeyError:
            declared = None

        def label(name: str, declared: Any = declared) -> str:
            q = declared.metric(name) if declared is not None else None
            text = q.label if q is not None else name
            unit = q.unit if q is not None else ""
            return f"{text} ({unit})" if unit and unit not in ("%", "1") else text

        head = ["#", *[Paragraph(label(n), CELL) for n in names]]
        rows: list[list[Any]] = [head]
        for number, ids in sessions:
            rows.append([str(number), *[fmt(ids.get(n)) for n in names]])
        width = (CONTENT_W - 0.7 * cm) / max(1, len(names))
        out += [
            Paragraph(f"<b>{kind}</b>", BODY),
            _table(rows, [0.7 * cm, *[width] * len(names)], font_size=7),
            Spacer(1, 4),
        ]
    return out


def _sessions_table(h: History) -> list[Flowable]:
    out: list[Flowable] = [Paragraph("Sessions", H2)]
    if not h.sessions:
        out.append(Paragraph("No session in this period.", BODY))
        return out
    out.append(Paragraph(f"Dates are the site's days ({h.time_zone}).", SMALL))
    rows: list[list[Any]] = [
        ["#", "Date", "Station", "Status", "Trials", "Trial min", "Robot assistance", "Safety"]
    ]
    for x in h.sessions:
        kinds: dict[str, int] = {}
        for kind, _ in x.safety_events:
            kinds[kind] = kinds.get(kind, 0) + 1
        safety = ", ".join(f"{k} x{n}" if n > 1 else k for k, n in kinds.items()) or "none"
        rows.append(
            [
                str(x.number),
                x.day.isoformat(),
                x.kind,
                x.status,
                f"{len(x.trials)}/{x.trials_total}",
                fmt(x.trial_time_min, 2),
                Paragraph(x.robot_assistance, CELL),
                Paragraph(safety, CELL),
            ]
        )
    widths = [0.7, 1.8, 2.1, 1.8, 1.2, 1.4, 4.0, 5.0]
    out.append(
        _table(
            rows,
            [w * cm for w in widths[:-1]] + [CONTENT_W - sum(widths[:-1]) * cm],
            align_right_from=4,
            align_right_to=5,  # the last two are text, left as their paragraphs are
        )
    )
    events = [(x.number, k, d) for x in h.sessions for k, d in x.safety_events]
    if events:
        out.append(Spacer(1, 6))
        out.append(Paragraph("<b>Safety events</b>", BODY))
        ev_rows: list[list[Any]] = [["#", "Event", "Detail"]]
        ev_rows += [[str(n), k, Paragraph(d, CELL)] for n, k, d in events[:200]]
        out.append(_table(ev_rows, [0.7 * cm, 3.5 * cm, CONTENT_W - 4.2 * cm], align_right_from=99))
        if len(events) > 200:
            out.append(Paragraph(f"... and {len(events) - 200} more (see the CSV export).", SMALL))
    return out


def _appendix(h: History) -> list[Flowable]:
    s = [x for x in h.sessions if x.trials]
    if not s:
        return []
    unit = h.error_unit or "1"
    n_max = max(max(t.index for t in x.trials) + 1 for x in s)
    out: list[Flowable] = [
        PageBreak(),
        Paragraph(f"Appendix: RMS tracking error of every trial ({unit})", H2),
        Paragraph(
            "Rows are sessions, columns trials; a trial that was not assisted carries its "
            "label's initial (u: unassisted, i: identification).",
            SMALL,
        ),
    ]
    per_block = 15
    for start in range(0, n_max, per_block):
        cols = list(range(start, min(start + per_block, n_max)))
        rows: list[list[str]] = [["#", *[str(c + 1) for c in cols]]]
        for x in s:
            by_index = {t.index: t for t in x.trials}
            cells = []
            for c in cols:
                t = by_index.get(c)
                if t is None:
                    cells.append("")
                else:
                    tag = "" if t.label in ("assisted", "resisted") else t.label[:1]
                    cells.append(fmt(t.rms_error, 2) + tag)
            rows.append([str(x.number), *cells])
        width = (CONTENT_W - 0.7 * cm) / per_block
        out += [Spacer(1, 4), _table(rows, [0.7 * cm] + [width] * len(cols), font_size=6.5)]
    return out


def build_pdf(h: History, *, today: date | None = None) -> bytes:
    """Render the report; deterministic for a given history and date."""
    today = today or local_day(h.generated_at, h.time_zone)
    buf = io.BytesIO()
    code = h.patient.code
    days = [s.day for s in h.sessions] + [a.assessed_on for a in h.assessments]
    start = h.since or (min(days) if days else None)
    end = h.until or (max(days) if days else today)
    period = f"{start.isoformat() if start else '-'} to {end.isoformat()} ({h.time_zone})"
    generated = h.generated_at.astimezone(zone(h.time_zone))

    def decorate(canvas: Any, doc: Any) -> None:
        canvas.saveState()
        canvas.setFont("Helvetica", 7)
        canvas.setFillColor(MUTED)
        canvas.drawString(MARGIN, PAGE_H - 1.0 * cm, f"Progress report - patient {code}")
        canvas.drawRightString(
            PAGE_W - MARGIN, PAGE_H - 1.0 * cm, "Rehab station - simulated stations"
        )
        canvas.drawString(
            MARGIN,
            0.9 * cm,
            f"Generated {generated:%Y-%m-%d %H:%M} ({h.time_zone})"
            + (" - pseudonymised export" if h.pseudonymised else ""),
        )
        canvas.drawRightString(PAGE_W - MARGIN, 0.9 * cm, f"page {doc.page}")
        canvas.restoreState()

    doc = SimpleDocTemplate(
        buf,
        pagesize=A4,
        leftMargin=MARGIN,
        rightMargin=MARGIN,
        topMargin=1.5 * cm,
        bottomMargin=1.5 * cm,
        title=f"Progress report {code}",
        author="rehab-station",
        subject="Upper-limb rehabilitation progress report",
        invariant=1,
    )
    story: list[Flowable] = [
        Paragraph(f"Progress report: patient {code}", H1),
        Paragraph(
            f"Robot- and FES-assisted upper-limb rehabilitation. Period: {period}.",
            BODY,
        ),
        Spacer(1, 6),
        *_patient_section(h, today),
        *_assessment_section(h),
        *_error_trend(h),
        *_stimulation_trend(h),
        *_convergence(h),
        *_identification(h),
        *_sessions_table(h),
        *_appendix(h),
    ]
    doc.build(story, onFirstPage=decorate, onLaterPages=decorate)
    return buf.getvalue()

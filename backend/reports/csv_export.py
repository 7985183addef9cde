"""CSV exports: one row per trial (every metric, units in the header), or one trial's samples.

The units of the metric columns are the station kinds' declarations (``sim.kinds``); a
metric no installed kind declares gets ``[?]``. These files are for reading in a
spreadsheet; the research archive (``backend.reports.research``) has safe variable names
and a data dictionary instead.

Numbers are written with ``repr`` (shortest text that reads back to the same float).
Text cells that a spreadsheet would run as a formula (starting with ``= + - @``, tab
or carriage return) are prefixed with a single quote (OWASP "CSV injection").
"""

from __future__ import annotations

import csv
import io
import math
from collections.abc import Iterable, Sequence

import numpy as np

from backend.reports.service import SessionSummary, TrialRow
from sim import samples as sample_codec
from sim.kinds import get_kind

FORMULA_START = ("=", "+", "-", "@", "\t", "\r")


def escape_cell(value: str) -> str:
    """Make a text cell inert in spreadsheets."""
    return "'" + value if value.startswith(FORMULA_START) else value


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
    if hasattr(value, "isoformat"):
        return str(value.isoformat())
    return escape_cell(str(value))


def metric_unit(kinds: Iterable[str], name: str) -> str:
    """The unit the station kinds declare for metric ``name`` (``sim.kinds``), "?" if none."""
    for kind in kinds:
        try:
            q = get_kind(kind).metric(name)
        except KeyError:
            continue
        if q is not None:
            return q.unit
    return "?"


def _header(name: str, unit: str) -> str:
    return escape_cell(f"{name} [{unit}]")


def _write(header: Sequence[str], rows: Iterable[Sequence[object]]) -> str:
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(header)
    for row in rows:
        writer.writerow([_cell(v) for v in row])
    return buf.getvalue()


def trials_csv(*, patient_code: str, sessions: Sequence[SessionSummary]) -> str:
    """One row per trial of the given sessions, every metric as its own column."""
    trials: list[tuple[SessionSummary, TrialRow]] = [(s, t) for s in sessions for t in s.trials]
    joints = sorted({j for _, t in trials for j in t.joint_rms_error})
    metrics = sorted({m for _, t in trials for m in t.metrics})
    unit = next((t.error_unit for _, t in trials if t.error_unit), "1")
    kinds = sorted({s.kind for s in sessions})
    header = [
        "patient_code",
        "session_id",
        "session_number",
        "station_kind",
        "trial_index",
        "label",
        "started_at",
        "ended_at",
        _header("duration_s", "s"),
        _header("rms_error", unit),
        *[_header(f"joint_rms_error_{j}", unit) for j in joints],
        *[_header(m, metric_unit(kinds, m)) for m in metrics],
    ]
    rows = (
        [
            patient_code,
            s.id,
            s.number,
            s.kind,
            t.index,
            t.label,
            t.started_at,
            t.ended_at,
            t.duration_s,
            t.rms_error,
            *[t.joint_rms_error.get(j) for j in joints],
            *[t.metrics.get(m) for m in metrics],
        ]
        for s, t in trials
    )
    return _write(header, rows)


def samples_csv(*, schema: dict[str, list[str]], blob: bytes) -> str:
    """A trial's stored time series, one row per sample, columns as the station documents."""
    columns = sample_codec.decode(blob)
    names = [n for n in schema if n in columns] + sorted(set(columns) - set(schema))
    header = [_header(n, schema[n][0] if n in schema else "1") for n in names]
    if not names:
        return _write(header, [])
    data = np.column_stack([columns[n].astype(np.float64) for n in names])
    return _write(header, (list(r) for r in data))

"""The `rehab demo`, `rehab report` and `rehab export` commands (registered by ``backend.cli``)."""

from __future__ import annotations

import argparse
import sys
from datetime import date
from pathlib import Path
from typing import Any


def cmd_demo(args: argparse.Namespace) -> int:
    from backend.cli import migrate
    from backend.db import get_sessionmaker
    from backend.reports.demo import SITE_CODE, run_demo

    migrate()
    try:
        with get_sessionmaker()() as db:
            creds = run_demo(db=db, patients=args.patients)
    except ValueError as exc:
        print(f"rehab demo: {exc}", file=sys.stderr)
        return 2
    print("=" * 64)
    print(f"Demo site {SITE_CODE} ready (passwords shown once, keep them):")
    for email, password in creds.items():
        print(f"  {email:<32} {password}")
    from backend.reports.outcomes import format_outcomes, site_outcomes

    with get_sessionmaker()() as db:
        print(format_outcomes(site_outcomes(db=db, site_code=SITE_CODE)))
    print("Open the dashboard (`rehab serve`), log in, pick patient DEMO-01 and press")
    print("'Progress report (PDF)'; or: rehab report DEMO-01 -o DEMO-01.pdf")
    print("=" * 64)
    return 0


def cmd_outcomes(args: argparse.Namespace) -> int:
    """``rehab outcomes SITE``: the simulated patients' programme outcomes and criteria."""
    import json

    from backend.db import get_sessionmaker
    from backend.reports.outcomes import format_outcomes, site_outcomes

    with get_sessionmaker()() as db:
        try:
            result = site_outcomes(db=db, site_code=args.site)
        except LookupError as exc:
            print(f"rehab outcomes: {exc}", file=sys.stderr)
            return 2
    print(json.dumps(result, indent=2) if args.json else format_outcomes(result))
    return 0


def cmd_report(args: argparse.Namespace) -> int:
    from sqlalchemy import select

    from backend.audit import service as audit
    from backend.db import get_sessionmaker
    from backend.patients.models import Patient
    from backend.reports import pdf, service
    from backend.sites.models import Site

    with get_sessionmaker()() as db:
        stmt = select(Patient).where(Patient.code == args.patient_code)
        if args.site:
            stmt = stmt.join(Site, Site.id == Patient.site_id).where(Site.code == args.site)
        found = list(db.scalars(stmt))
        if not found:
            print(f"rehab report: no patient with code {args.patient_code}", file=sys.stderr)
            return 2
        if len(found) > 1:
            print("rehab report: that code exists in several sites; give --site", file=sys.stderr)
            return 2
        patient = found[0]
        history = service.history(
            db=db,
            patient=patient,
            pseudonymised=args.pseudonymised,
            since=args.since,
            until=args.until,
            planned_sessions=args.planned,
        )
        data = pdf.build_pdf(history)
        Path(args.output).write_bytes(data)
        audit.commit_with(
            db=db,
            action="export",
            object_type="patient",
            object_id=patient.id,
            user_email="rehab report (command line)",
            site_id=patient.site_id,
            new=_export_detail("report.pdf", history),
        )
    print(f"wrote {args.output} ({len(data) // 1024} KB, {len(history.sessions)} sessions)")
    return 0


def cmd_export(args: argparse.Namespace) -> int:
    """``rehab export``: FHIR Bundles, the research archive or the time series to a folder."""
    import json

    from sqlalchemy import select

    from backend.audit import service as audit
    from backend.db import get_sessionmaker
    from backend.patients.models import Patient
    from backend.reports import fhir, research, service
    from backend.sites.models import Site

    if not args.patient and not args.site:
        print("rehab export: give --patient CODE or --site CODE", file=sys.stderr)
        return 2
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        print(f"rehab export: --out {out} is not a folder", file=sys.stderr)
        return 2
    with get_sessionmaker()() as db:
        stmt = select(Patient).join(Site, Site.id == Patient.site_id)
        if args.site:
            stmt = stmt.where(Site.code == args.site)
        if args.patient:
            stmt = stmt.where(Patient.code == args.patient)
        found = list(db.scalars(stmt.order_by(Site.code, Patient.code)))
        what = " ".join(
            f"{flag} {value}"
            for flag, value in (("--patient", args.patient), ("--site", args.site))
            if value
        )
        if not found:
            print(f"rehab export: no patient for {what}", file=sys.stderr)
            return 2
        if args.patient and len({p.site_id for p in found}) > 1:
            print("rehab export: that code exists in several sites; give --site", file=sys.stderr)
            return 2
        sel = research.select_patients(db, found, pseudonymised=args.pseudonymise)
        out.mkdir(parents=True, exist_ok=True)
        label = _safe(args.patient or args.site)
        written: list[Path] = []
        try:
            if args.format == "fhir":
                for p in found:
                    h = service.history(db=db, patient=p, pseudonymised=args.pseudonymise)
                    body = fhir.bundle(h, shift_days=sel.shift[p.id])
                    path = out / f"fhir-{_safe(h.site_code)}-{_safe(p.code)}.json"
                    path.write_text(json.dumps(body, indent=1))
                    written.append(path)
            elif args.format == "csv":
                path = out / f"research-{label}.zip"
                path.write_bytes(research.archive(db, sel))
                written.append(path)
            else:
                path = out / f"timeseries-{label}.mat"
                path.write_bytes(research.timeseries_mat(db, sel))
                written.append(path)
        except fhir.InvalidFhirResource as exc:
            print(f"rehab export: refused, {exc}", file=sys.stderr)
            return 1
        for p in found:
            audit.commit_with(
                db=db,
                action="export",
                object_type="patient",
                object_id=p.id,
                user_email="rehab export (command line)",
                site_id=p.site_id,
                new={"format": f"export.{args.format}", "pseudonymised": args.pseudonymise},
            )
    for path in written:
        print(f"wrote {path} ({max(1, path.stat().st_size // 1024)} KB)")
    print(
        f"{len(found)} patient(s); dates {'shifted per patient' if args.pseudonymise else 'exact'}"
    )
    return 0


def _safe(code: str) -> str:
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in code)


def _export_detail(fmt: str, history: Any) -> dict[str, Any]:
    return {
        "format": fmt,
        "since": history.since,
        "until": history.until,
        "pseudonymised": history.pseudonymised,
    }


def add_parsers(sub: Any) -> None:
    d = sub.add_parser("demo", help="build a demo site: accounts, 5 virtual patients, programmes")
    d.add_argument("--patients", type=int, default=5, choices=range(1, 6), metavar="1-5")
    d.set_defaults(func=cmd_demo)

    o = sub.add_parser(
        "outcomes",
        help="simulated patients' programme outcomes: unassisted error, stimulation, FMA-UE",
    )
    o.add_argument("site", nargs="?", default="DEMO", help="site code (default DEMO)")
    o.add_argument("--json", action="store_true", help="one JSON document")
    o.set_defaults(func=cmd_outcomes)

    r = sub.add_parser("report", help="a patient's progress report as PDF")
    r.add_argument("patient_code")
    r.add_argument("-o", "--output", required=True, help="PDF file to write")
    r.add_argument("--site", default=None, help="site code, when the code is in several sites")
    r.add_argument("--since", type=date.fromisoformat, default=None, help="YYYY-MM-DD")
    r.add_argument("--until", type=date.fromisoformat, default=None, help="YYYY-MM-DD")
    r.add_argument("--planned", type=int, default=None, help="sessions planned (adherence)")
    r.add_argument(
        "--pseudonymised", action="store_true", help="the researcher's view (age band, no notes)"
    )
    r.set_defaults(func=cmd_report)

    x = sub.add_parser(
        "export",
        help="FHIR Bundles, research CSVs (zip + data dictionary) or time series (.mat)",
    )
    x.add_argument("--patient", default=None, help="patient code (with --site if ambiguous)")
    x.add_argument("--site", default=None, help="site code: every patient of the site")
    x.add_argument("--format", required=True, choices=("fhir", "csv", "mat"))
    x.add_argument("--out", required=True, help="folder to write to (created)")
    x.add_argument(
        "--pseudonymise",
        action="store_true",
        help="shift dates per patient (stored random offset), age bands, no free text",
    )
    x.set_defaults(func=cmd_export)

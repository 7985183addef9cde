"""The `rehab demo` and `rehab report` commands (registered by ``backend.cli``)."""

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
    print("Open the dashboard (`rehab serve`), log in, pick patient DEMO-01 and press")
    print("'Progress report (PDF)'; or: rehab report DEMO-01 -o DEMO-01.pdf")
    print("=" * 64)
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

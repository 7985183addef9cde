"""`rehab study run FILE.json`: create a study from a JSON file (the body of
``POST /api/studies``) as a researcher or admin account, then watch it to its end with a
progress bar (one line at the end when stdout is not a terminal) and print its results.

The sessions run on the workers (`rehab serve`, or `rehab worker` processes); this command
only creates the study and reads its progress from the database.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any, TextIO

from pydantic import ValidationError


def add_parsers(sub: Any) -> None:
    st = sub.add_parser("study", help="in-silico studies (a virtual trial on the workers)")
    ssub = st.add_subparsers(dest="study_command", required=True)
    run = ssub.add_parser("run", help="create a study from FILE.json and watch it complete")
    run.add_argument("file", type=Path, help="the study (the body of POST /api/studies)")
    run.add_argument(
        "--user", required=True, help="the researcher (or admin) account the study is run as"
    )
    run.add_argument("--json", action="store_true", help="print the results as JSON")
    run.add_argument("--no-wait", action="store_true", help="create it and return at once")
    run.add_argument(
        "--timeout", type=float, default=24 * 3600.0, help="give up watching after S s"
    )
    run.set_defaults(func=cmd_study_run)


def _fail(msg: str) -> int:
    print(f"rehab study run: {msg}", file=sys.stderr)
    return 2


def _progress(out: TextIO, done: int, total: int, started: float, final: bool) -> None:
    if not out.isatty():  # a pipe or a file: no bar and no \r, one line at the end
        if final:
            out.write(f"{done}/{total} sessions in {time.monotonic() - started:.0f} s\n")
        return
    from tqdm import tqdm

    bar = tqdm.format_meter(
        done, total, time.monotonic() - started, ncols=100, prefix="study", unit="session"
    )
    out.write(f"\r{bar:<100}" + ("\n" if final else ""))
    out.flush()


def cmd_study_run(args: argparse.Namespace) -> int:
    from sqlalchemy import select

    from backend.auth.models import User
    from backend.db import get_sessionmaker
    from backend.deps import Access, may_run_studies
    from backend.errors import DomainError, Invalid
    from backend.studies import results, service
    from backend.studies.schemas import StudyCreate

    try:
        text = args.file.read_text(encoding="utf-8")
    except OSError as exc:
        return _fail(f"cannot read {args.file}: {exc.strerror or exc}")
    try:
        body = StudyCreate.model_validate_json(text)
    except ValidationError as exc:
        first = exc.errors(include_url=False)[:3]
        where = "; ".join(f"{'.'.join(map(str, e['loc']))}: {e['msg']}" for e in first)
        return _fail(f"{args.file} is not a valid study: {where}")
    with get_sessionmaker()() as db:
        user = db.scalar(select(User).where(User.email == args.user))
        if user is None:
            return _fail(f"no account {args.user}")
        site_id = body.site_id if body.site_id is not None else user.site_id
        if not may_run_studies(Access(user=user, granted_site_ids=frozenset()), site_id):
            return _fail(f"a {user.role} cannot run studies at site {site_id}")
        try:
            study = service.create(db=db, body=body, site_id=int(site_id), by=user)
        except Invalid as exc:
            where = "; ".join(f"{'.'.join(map(str, e['loc']))}: {e['msg']}" for e in exc.errors)
            return _fail(where)
        except DomainError as exc:
            return _fail(exc.detail)
        study_id = study.id
        total = study.n_patients * study.sessions_per_patient
    print(f"study {study_id}: {total} sessions queued in order per patient", file=sys.stderr)
    if args.no_wait:
        print(json.dumps({"study_id": study_id}))
        return 0
    started = time.monotonic()
    out = sys.stderr
    while True:
        with get_sessionmaker()() as db:
            row = service.get_or_raise(db=db, study_id=study_id)
            progress = service.progress(db=db, study=row)
            status = row.status
            over = status in ("completed", "cancelled")
            _progress(out, progress.sessions_done, total, started, final=over)
            if over:
                res = results.results(db=db, study=row)
                break
        if time.monotonic() - started > args.timeout:
            _progress(out, progress.sessions_done, total, started, final=True)
            return _fail(f"study {study_id} not over after {args.timeout:.0f} s (still {status})")
        time.sleep(1.0)
    if args.json:
        print(res.model_dump_json(indent=2))
    else:
        _print_table(res.model_dump())
    return 0 if status == "completed" else 1


def _fmt(x: float | None) -> str:
    return "-" if x is None else f"{x:.4g}"


def _print_table(res: dict[str, Any]) -> None:
    last = res["sessions_per_patient"]
    print(f"{'outcome':<22} {'arm':<16} {'session':>7} {'n':>3} {'mean':>10} {'95 % CI':>23}")
    for s in res["summaries"]:
        if s["session"] in (0, last):
            ci = f"[{_fmt(s['ci_low'])}, {_fmt(s['ci_high'])}]"
            print(
                f"{s['outcome']:<22} {s['arm']:<16} {s['session']:>7} {s['n']:>3} "
                f"{_fmt(s['mean']):>10} {ci:>23}"
            )
    for c in res["comparisons"]:
        ci = f"[{_fmt(c['ci_low'])}, {_fmt(c['ci_high'])}]"
        print(
            f"{c['outcome']} {c['measure']}: {c['arm']} - {c['reference']} = "
            f"{_fmt(c['difference'])} {ci}, p = {_fmt(c['p_value'])} ({c['test']})"
        )

"""The `rehab` command."""

from __future__ import annotations

import argparse
import dataclasses
import gc
import json
import os
import secrets
import sys
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent


def _migrations_root() -> Path:
    """Where ``alembic.ini`` and ``migrations/`` are: the source tree (a checkout or an
    editable install), else the working directory (the image's /app, next to a
    non-editable install in its virtual environment)."""
    for root in (ROOT, Path.cwd()):
        if (root / "alembic.ini").is_file() and (root / "migrations" / "env.py").is_file():
            return root
    raise SystemExit(
        "rehab: alembic.ini and migrations/ not found next to the package or in the "
        "working directory; run rehab from the project (or image) directory"
    )


def _alembic_config(url: str | None = None) -> Any:
    from alembic.config import Config

    root = _migrations_root()
    cfg = Config(str(root / "alembic.ini"))
    cfg.set_main_option("script_location", str(root / "migrations"))
    if url:
        cfg.attributes["url"] = url
    return cfg


def migrate(revision: str = "head", *, down: bool = False, url: str | None = None) -> None:
    from alembic import command

    cfg = _alembic_config(url)
    if down:
        command.downgrade(cfg, revision)
    else:
        command.upgrade(cfg, revision)


ADMIN_PASSWORD_FILE = "initial-admin-password"


def _write_secret(path: Path, text: str) -> None:
    """``text`` into ``path``, readable by this user only (mode 0600 from the start)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    try:
        os.fchmod(fd, 0o600)  # an older file of wider mode is narrowed too
        os.write(fd, text.encode())
    finally:
        os.close(fd)


def _bootstrap_admin() -> Path | None:
    """First start: create admin@localhost with a random password, written to a 0600 file
    under the data directory (never to the log); returns that file's path."""
    from backend.auth.service import count_users, create_user
    from backend.config import get_settings
    from backend.db import get_sessionmaker

    with get_sessionmaker()() as db:
        if count_users(db=db) > 0:
            return None
        password = secrets.token_urlsafe(16)
        path = (get_settings().data_dir / ADMIN_PASSWORD_FILE).resolve()
        _write_secret(path, f"admin@localhost\n{password}\n")
        create_user(db=db, email="admin@localhost", password=password, role="admin")
    print("=" * 64, flush=True)
    print("First start: created the admin account admin@localhost.", flush=True)
    print(f"Its password is in {path} (mode 0600, this user only):", flush=True)
    print("log in, change it or create named admins, then delete that file.", flush=True)
    print("=" * 64, flush=True)
    return path


def cmd_serve(args: argparse.Namespace) -> int:
    from backend.config import get_settings
    from backend.worker.serving import Child, serve

    settings = get_settings()  # refuses a weak secret in production before anything starts
    from backend.sites.time_zones import valid_time_zone

    try:
        valid_time_zone(settings.site_time_zone)
    except ValueError as exc:
        print(f"rehab: REHAB_SITE_TIME_ZONE: {exc}", file=sys.stderr)
        return 2
    # short GIL switch interval: a control request is not held up behind other threads
    sys.setswitchinterval(0.0005)
    migrate()
    _bootstrap_admin()
    host, port = args.host or settings.host, args.port or settings.port
    worker: Child | None = None
    gateway: Child | None = None
    if settings.start_worker and not args.no_worker:
        worker = Child([sys.executable, "-m", "backend.cli", "worker"], dict(os.environ))
        worker.start()
    if settings.control_gateway:
        # the API's port and address go along: the gateway admits the dashboard's origin
        env = {**os.environ, "REHAB_HOST": host, "REHAB_PORT": str(port)}
        settings.control_port = settings.control_port or port + 1  # GET /api/control-gateway
        env["REHAB_CONTROL_PORT"] = str(settings.control_port)
        argv = [sys.executable, "-m", "backend.cli", "control-gateway"]
        gateway = Child(argv, env, name="control-gateway")
        gateway.start()
    try:
        from backend.app import create_app

        app = create_app()
        # Move everything loaded so far out of the collector's way: fewer long GC pauses
        # in the middle of a request (an e-stop among them).
        gc.collect()
        gc.freeze()
    except BaseException:
        for child in (worker, gateway):
            if child is not None:
                child.stop()
        raise
    # a signal reaches the worker at once (its sessions stop), then the API drains
    serve(app, host=host, port=port, worker=worker, gateway=gateway)
    return 0


def cmd_control_gateway(args: argparse.Namespace) -> int:
    """Session control in a process of its own (``backend.sessions.gateway``)."""
    import uvicorn

    from backend.config import get_settings

    settings = get_settings()
    sys.setswitchinterval(0.0005)
    from backend.sessions.gateway import create_gateway_app

    app = create_gateway_app()
    gc.collect()
    gc.freeze()
    uvicorn.run(
        app,
        host=args.host or settings.host,
        port=args.port or settings.control_bind_port,
        log_level="info",
        log_config=None,
        timeout_graceful_shutdown=1,
    )
    return 0


def cmd_api(args: argparse.Namespace) -> int:
    """The API alone (scale-out: workers run elsewhere)."""
    args.no_worker = True
    return cmd_serve(args)


def cmd_worker(args: argparse.Namespace) -> int:
    from backend.config import get_settings
    from backend.metrics import start_worker_metrics
    from backend.observability import configure_logging
    from backend.worker import tasks  # noqa: F401  (registers the tasks)
    from backend.worker.queue import huey

    configure_logging("worker")
    start_worker_metrics()  # before any session process: they inherit its directory
    threads = args.threads or get_settings().worker_threads
    from backend.worker.serving import stop_sessions_first

    consumer = huey.create_consumer(
        workers=threads,
        worker_type="thread",
        periodic=False,
        initial_delay=0.05,
        backoff=1.15,
        max_delay=0.5,
    )
    stop_sessions_first(consumer)  # SIGTERM / SIGINT: sessions stop before the queue waits
    from backend.worker.health import Heartbeat

    heartbeat = Heartbeat(get_settings().worker_id)
    heartbeat.start()
    try:
        consumer.run()
    finally:
        heartbeat.stop()
    return 0


def cmd_migrate(args: argparse.Namespace) -> int:
    if args.downgrade:
        migrate(args.downgrade, down=True)
    else:
        migrate(args.revision)
    return 0


def read_password(*, from_stdin: bool, prompt: str = "Password: ") -> str:
    """The new password: one line of standard input with ``--password-stdin``, else typed
    twice at a prompt that does not echo. Never from the command line (``ps`` shows it)."""
    if from_stdin:
        line = sys.stdin.readline()
        if not line:
            raise ValueError("--password-stdin: standard input is empty")
        return line.rstrip("\r\n")
    if not sys.stdin.isatty():
        raise ValueError("no terminal to ask for the password on: pipe it in with --password-stdin")
    import getpass

    first = getpass.getpass(prompt)
    if getpass.getpass("Repeat: ") != first:
        raise ValueError("the two passwords differ")
    return first


def cmd_create_user(args: argparse.Namespace) -> int:
    from pydantic import ValidationError

    from backend.auth.schemas import UserCreate
    from backend.auth.service import create_user_audited, default_site, site_by_code
    from backend.db import get_sessionmaker
    from backend.errors import DomainError

    try:
        password = read_password(from_stdin=args.password_stdin)
        if len(password) < 8:
            raise ValueError("password must be at least 8 characters")
        migrate()
        with get_sessionmaker()() as db:
            site = site_by_code(db=db, code=args.site) if args.site else default_site(db=db)
            if site is None:
                raise ValueError(f"no site with code {args.site}")
            body = UserCreate(email=args.email, password=password, role=args.role, site_id=site.id)
            user = create_user_audited(db=db, body=body, by=None)
            created = {"id": user.id, "email": user.email, "role": user.role, "site": site.code}
    except (ValueError, ValidationError) as exc:
        print(f"rehab create-user: {exc}", file=sys.stderr)
        return 2
    except DomainError as exc:
        print(f"rehab create-user: {exc.detail}", file=sys.stderr)
        return 2
    if args.json:
        print(json.dumps(created))
    else:
        print(
            f"created {created['role']} {created['email']} in site {created['site']} "
            f"(id {created['id']})"
        )
    return 0


def cmd_audit(args: argparse.Namespace) -> int:
    from backend.audit.service import verify
    from backend.db import get_sessionmaker

    with get_sessionmaker()() as db:
        result = verify(db=db)
    if args.json:
        print(json.dumps(dataclasses.asdict(result), default=str))
        return 0 if result.ok else 1
    if result.ok:
        print(f"audit trail intact: {result.rows} rows")
        return 0
    print(
        f"audit trail broken at row seq {result.bad_seq} (id {result.bad_id}): {result.reason}",
        file=sys.stderr,
    )
    return 1


def cmd_openapi(_args: argparse.Namespace) -> int:
    from backend.app import create_app

    print(json.dumps(create_app(start_reaper=False).openapi(), indent=2))
    return 0


def _flatten(doc: Any, prefix: str = "") -> list[tuple[str, str]]:
    """A JSON document as (dotted key, value) lines; a metric's value, unit (and the rest
    of its keys in brackets) on one line."""
    if isinstance(doc, dict):
        if "value" in doc and not isinstance(doc["value"], dict | list):
            text = f"{doc['value']} {doc.get('unit') or ''}".strip()
            rest = {k: v for k, v in doc.items() if k not in ("value", "unit")}
            if rest:
                text += " (" + ", ".join(f"{k} {_scalar(v)}" for k, v in rest.items()) + ")"
            return [(prefix, text)]
        out: list[tuple[str, str]] = []
        for k, v in doc.items():
            out += _flatten(v, f"{prefix}.{k}" if prefix else str(k))
        return out
    if isinstance(doc, list) and len(doc) > 8:
        return [(prefix, f"[{len(doc)} values]")]
    return [(prefix, _scalar(doc))]


def _scalar(v: Any) -> str:
    return v if isinstance(v, str) else json.dumps(v, default=str)


def cmd_bench(args: argparse.Namespace) -> int:
    """JSON with ``--json`` (what scripts read); otherwise the same numbers as aligned lines."""
    import contextlib
    import io

    from backend.bench import run_bench

    if args.json:
        return run_bench(args)
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        code = run_bench(args)
    text = buf.getvalue()
    try:
        lines = _flatten(json.loads(text))
    except ValueError:
        sys.stdout.write(text)
        return code
    width = max((len(k) for k, _ in lines), default=0)
    for k, v in lines:
        print(f"{k:<{width}}  {v}")
    return code


def cmd_fuzzy_surface(args: argparse.Namespace) -> int:
    """The whole 41 x 41 surface as JSON with ``--json``; otherwise a 9 x 9 table of it."""
    from sim.control.fuzzy import position_surface

    surface = position_surface(41)
    if args.json:
        print(json.dumps(surface))
        return 0
    e, ec, u = surface["e"], surface["ec"], surface["u"]
    assert isinstance(u[0], list)
    picks = range(0, 41, 5)
    print("fuzzy position controller output u(e, ec) (rows e, columns ec; --json: 41 x 41)")
    print("   e \\ ec " + " ".join(f"{ec[j]:>6.2f}" for j in picks))
    for i in picks:
        row = u[i]
        assert isinstance(row, list)
        print(f"{e[i]:>9.2f} " + " ".join(f"{row[j]:>6.3f}" for j in picks))
    return 0


class _NoPasswordInArgv(argparse.Action):
    """``--password X`` is refused: every user of the machine sees argv (``ps``)."""

    def __call__(self, parser: argparse.ArgumentParser, *_args: Any, **_kw: Any) -> None:
        parser.error(
            "--password is not accepted: a password on the command line is visible to "
            "other users; type it at the prompt, or pipe it in with --password-stdin"
        )


def _version() -> str:
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("rehab-station")
    except PackageNotFoundError:  # running from a source tree that was never installed
        return "unknown (not installed)"


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="rehab", description=__doc__)
    p.add_argument("--version", action="version", version=f"%(prog)s {_version()}")
    sub = p.add_subparsers(dest="command", required=True)

    s = sub.add_parser("serve", help="API + dashboard + a worker child (embedded default)")
    s.add_argument("--host", default=None)
    s.add_argument("--port", type=int, default=None)
    s.add_argument("--no-worker", action="store_true", help="do not start a worker child")
    s.set_defaults(func=cmd_serve)

    a = sub.add_parser("api", help="the API only (scale-out)")
    a.add_argument("--host", default=None)
    a.add_argument("--port", type=int, default=None)
    a.set_defaults(func=cmd_api)

    g = sub.add_parser(
        "control-gateway",
        help="session control (the e-stop) in a process of its own; "
        "`serve` and `api` start one on REHAB_CONTROL_PORT",
    )
    g.add_argument("--host", default=None)
    g.add_argument("--port", type=int, default=None, help="default REHAB_CONTROL_PORT")
    g.set_defaults(func=cmd_control_gateway)

    w = sub.add_parser("worker", help="a Huey consumer running sessions")
    w.add_argument("--threads", type=int, default=None, help="sessions at once")
    w.set_defaults(func=cmd_worker)

    m = sub.add_parser("migrate", help="apply database migrations")
    m.add_argument("revision", nargs="?", default="head")
    m.add_argument("--downgrade", metavar="REV", default=None, help="e.g. base or -1")
    m.set_defaults(func=cmd_migrate)

    u = sub.add_parser("create-user", help="create an account", allow_abbrev=False)
    u.add_argument("--password", action=_NoPasswordInArgv, nargs="?", help=argparse.SUPPRESS)
    u.add_argument("--email", required=True)
    u.add_argument(
        "--password-stdin",
        action="store_true",
        help="read the password from the first line of standard input "
        "(default: ask for it twice on the terminal; never on the command line)",
    )
    u.add_argument("--role", required=True, choices=["admin", "therapist", "researcher"])
    u.add_argument("--site", default=None, help="site code (default: the default site)")
    u.add_argument("--json", action="store_true", help="print the new account as JSON")
    u.set_defaults(func=cmd_create_user)

    au = sub.add_parser("audit", help="audit trail tools")
    au.add_argument("action", choices=["verify"], help="verify: check the hash chain")
    au.add_argument("--json", action="store_true", help="the result as JSON (same exit code)")
    au.set_defaults(func=cmd_audit)

    o = sub.add_parser("openapi", help="print the OpenAPI schema")
    o.set_defaults(func=cmd_openapi)

    b = sub.add_parser("bench", help="benchmarks, printed as JSON")
    b.add_argument(
        "suite",
        nargs="?",
        default="platform",
        choices=[
            "platform",
            "fidelity",
            "faults",
            "population",
            "sim",
            "api",
            "sensitivity",
            "study",
        ],
        help="platform: speed and e-stop latency; fidelity: a station vs its paper; "
        "faults: how fast a session stops itself when its server, worker or bus goes; "
        "population: every station on N virtual patients, events by kind; "
        "sim: what a simulated trial costs beside MuJoCo's own stepping; "
        "api: authenticated read throughput and latency against a bare endpoint; "
        "sensitivity: Morris screening of a station's figures over its unpublished parameters; "
        "study: an in-silico study on 1 and 2 workers, a live e-stop meanwhile",
    )
    b.add_argument("--station", default=None, help="with `fidelity`: the station kind")
    b.add_argument(
        "--cohort",
        type=int,
        default=None,
        metavar="N",
        help="with `fidelity`: every published figure on N virtual patients of its preset "
        "(mean, 95 %% CI, the paper's value, agree/disagree; the test plan sets N = 30)",
    )
    b.add_argument(
        "--patients", type=int, default=20, help="with `population`: virtual patients (default 20)"
    )
    b.add_argument("--json", action="store_true", help="one JSON document (default: aligned lines)")
    b.add_argument("--estop-samples", type=int, default=100)
    b.add_argument(
        "--programme-sessions",
        type=int,
        default=18,
        help="with `sim`: sessions of the patient programme (30 trials each)",
    )
    b.add_argument(
        "--study-sessions", type=int, default=6, help="with `study`: sessions per patient"
    )
    b.add_argument("--skip-scaled", action="store_true")
    b.add_argument(
        "--skip-capacity",
        action="store_true",
        help="platform: skip live_sessions_capacity (several minutes)",
    )
    b.set_defaults(func=cmd_bench)

    fs = sub.add_parser(
        "fuzzy-surface", help="paper 001's fuzzy position controller on a 41 x 41 grid, JSON"
    )
    fs.add_argument(
        "--json", action="store_true", help="the 41 x 41 grid as JSON (default: 9 x 9 table)"
    )
    fs.set_defaults(func=cmd_fuzzy_surface)

    from backend.reports.cli import add_parsers as add_report_parsers

    add_report_parsers(sub)  # demo, report
    from backend.studies.cli import add_parsers as add_study_parsers

    add_study_parsers(sub)  # study run
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args))
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())

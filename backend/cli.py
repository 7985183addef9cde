"""The `rehab` command."""

from __future__ import annotations

import argparse
import gc
import json
import os
import secrets
import sys
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parent.parent


def _alembic_config(url: str | None = None) -> Any:
    from alembic.config import Config

    cfg = Config(str(ROOT / "alembic.ini"))
    cfg.set_main_option("script_location", str(ROOT / "migrations"))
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


def _bootstrap_admin() -> None:
    from backend.auth.service import count_users, create_user
    from backend.db import get_sessionmaker

    with get_sessionmaker()() as db:
        if count_users(db=db) > 0:
            return
        password = secrets.token_urlsafe(16)
        create_user(db=db, email="admin@localhost", password=password, role="admin")
    print("=" * 64, flush=True)
    print("First start: created the admin account (shown once, keep it):", flush=True)
    print("  email:    admin@localhost", flush=True)
    print(f"  password: {password}", flush=True)
    print("=" * 64, flush=True)


def cmd_serve(args: argparse.Namespace) -> int:
    from backend.config import get_settings
    from backend.worker.serving import WorkerChild, serve

    settings = get_settings()  # refuses a weak secret in production before anything starts
    # short GIL switch interval: a control request is not held up behind other threads
    sys.setswitchinterval(0.0005)
    migrate()
    _bootstrap_admin()
    worker: WorkerChild | None = None
    if settings.start_worker and not args.no_worker:
        worker = WorkerChild([sys.executable, "-m", "backend.cli", "worker"], dict(os.environ))
        worker.start()
    try:
        from backend.app import create_app

        app = create_app()
        # Move everything loaded so far out of the collector's way: fewer long GC pauses
        # in the middle of a request (an e-stop among them).
        gc.collect()
        gc.freeze()
    except BaseException:
        if worker is not None:
            worker.stop()
        raise
    # a signal reaches the worker at once (its sessions stop), then the API drains
    serve(app, host=args.host or settings.host, port=args.port or settings.port, worker=worker)
    return 0


def cmd_api(args: argparse.Namespace) -> int:
    """The API alone (scale-out: workers run elsewhere)."""
    args.no_worker = True
    return cmd_serve(args)


def cmd_worker(args: argparse.Namespace) -> int:
    import logging

    from backend.config import get_settings
    from backend.worker import tasks  # noqa: F401  (registers the tasks)
    from backend.worker.queue import huey

    logging.basicConfig(level=logging.INFO, format="%(asctime)s worker %(message)s")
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


def cmd_create_user(args: argparse.Namespace) -> int:
    from pydantic import ValidationError

    from backend.auth.schemas import UserCreate
    from backend.auth.service import create_user_audited, default_site, site_by_code
    from backend.db import get_sessionmaker
    from backend.errors import DomainError

    migrate()
    try:
        with get_sessionmaker()() as db:
            site = site_by_code(db=db, code=args.site) if args.site else default_site(db=db)
            if site is None:
                raise ValueError(f"no site with code {args.site}")
            if len(args.password) < 8:
                raise ValueError("password must be at least 8 characters")
            body = UserCreate(
                email=args.email, password=args.password, role=args.role, site_id=site.id
            )
            user = create_user_audited(db=db, body=body, by=None)
    except (ValueError, ValidationError) as exc:
        print(f"rehab create-user: {exc}", file=sys.stderr)
        return 2
    except DomainError as exc:
        print(f"rehab create-user: {exc.detail}", file=sys.stderr)
        return 2
    print(f"created {user.role} {user.email} in site {site.code} (id {user.id})")
    return 0


def cmd_audit(args: argparse.Namespace) -> int:
    from backend.audit.service import verify
    from backend.db import get_sessionmaker

    with get_sessionmaker()() as db:
        result = verify(db=db)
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


def cmd_bench(args: argparse.Namespace) -> int:
    from backend.bench import run_bench

    return run_bench(args)


def cmd_fuzzy_surface(_args: argparse.Namespace) -> int:
    from sim.control.fuzzy import position_surface

    print(json.dumps(position_surface(41)))
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="rehab", description=__doc__)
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

    w = sub.add_parser("worker", help="a Huey consumer running sessions")
    w.add_argument("--threads", type=int, default=None, help="sessions at once")
    w.set_defaults(func=cmd_worker)

    m = sub.add_parser("migrate", help="apply database migrations")
    m.add_argument("revision", nargs="?", default="head")
    m.add_argument("--downgrade", metavar="REV", default=None, help="e.g. base or -1")
    m.set_defaults(func=cmd_migrate)

    u = sub.add_parser("create-user", help="create an account")
    u.add_argument("--email", required=True)
    u.add_argument("--password", required=True)
    u.add_argument("--role", required=True, choices=["admin", "therapist", "researcher"])
    u.add_argument("--site", default=None, help="site code (default: the default site)")
    u.set_defaults(func=cmd_create_user)

    au = sub.add_parser("audit", help="audit trail tools")
    au.add_argument("action", choices=["verify"], help="verify: check the hash chain")
    au.set_defaults(func=cmd_audit)

    o = sub.add_parser("openapi", help="print the OpenAPI schema")
    o.set_defaults(func=cmd_openapi)

    b = sub.add_parser("bench", help="benchmarks, printed as JSON")
    b.add_argument(
        "suite",
        nargs="?",
        default="platform",
        choices=["platform", "fidelity", "faults", "sim"],
        help="platform: speed and e-stop latency; fidelity: a station vs its paper; "
        "faults: how fast a session stops itself when its server, worker or bus goes; "
        "sim: what a simulated trial costs beside MuJoCo's own stepping",
    )
    b.add_argument("--station", default=None, help="with `fidelity`: the station kind")
    b.add_argument("--json", action="store_true", help="JSON on stdout (the only format)")
    b.add_argument("--estop-samples", type=int, default=100)
    b.add_argument(
        "--programme-sessions",
        type=int,
        default=18,
        help="with `sim`: sessions of the patient programme (30 trials each)",
    )
    b.add_argument("--skip-scaled", action="store_true")
    b.set_defaults(func=cmd_bench)

    fs = sub.add_parser(
        "fuzzy-surface", help="paper 001's fuzzy position controller on a 41 x 41 grid, JSON"
    )
    fs.add_argument("--json", action="store_true", help="JSON on stdout (the only format)")
    fs.set_defaults(func=cmd_fuzzy_surface)

    from backend.reports.cli import add_parsers as add_report_parsers

    add_report_parsers(sub)  # demo, report
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return int(args.func(args))
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())

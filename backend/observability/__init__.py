"""Structured logs: one JSON object per line, with the request id of the work it belongs to.

- :func:`configure_logging` makes every log record (the application's, uvicorn's,
  Huey's) a JSON line on stderr: ``ts`` (UTC, ISO 8601), ``level``, ``logger``,
  ``msg``, ``process`` (``api``, ``worker``, ``session``...), ``pid``, ``request_id``
  when there is one, ``exc`` with the traceback, and any ``extra={...}`` fields.
  ``REHAB_LOG_FORMAT=text`` gives one readable line instead (development).
- :class:`RequestContext` (ASGI middleware) takes the request id from ``X-Request-ID``
  (when it is a short token: letters, digits, ``.-_:``, at most 128) or makes one,
  keeps it in a context variable for the request's duration (threads the endpoint runs
  in see it too), returns it in the response's ``X-Request-ID``, logs one ``request``
  line per answer (method, route template, status, duration), and times the request
  for ``/metrics`` (``backend.metrics``).
- :func:`current_request_id` reads it anywhere; :func:`request_context` sets it
  elsewhere (a session process handling a control message that carries one).
"""

from __future__ import annotations

import contextlib
import contextvars
import json
import logging
import re
import sys
import time
import traceback
import uuid
from collections.abc import Iterator
from datetime import UTC, datetime
from typing import Any

from starlette.types import ASGIApp, Message, Receive, Scope, Send

__all__ = [
    "REQUEST_ID_HEADER",
    "JsonFormatter",
    "RequestContext",
    "configure_logging",
    "current_request_id",
    "new_request_id",
    "request_context",
    "request_note",
]

REQUEST_ID_HEADER = "X-Request-ID"
_VALID_ID = re.compile(r"^[A-Za-z0-9._:\-]{1,128}$")
_request_id: contextvars.ContextVar[str | None] = contextvars.ContextVar(
    "rehab_request_id", default=None
)

# attributes every LogRecord has: anything else on a record came from ``extra=``
_RECORD_FIELDS = frozenset(
    vars(logging.LogRecord("x", logging.INFO, "x", 0, "x", None, None)).keys()
) | {"message", "asctime", "taskName", "color_message"}  # uvicorn's ANSI copy of msg

log = logging.getLogger("backend.request")


def current_request_id() -> str | None:
    """The id of the request this code runs for, or None outside one."""
    return _request_id.get()


def request_note() -> str:
    """`` [request <id>]`` to append to a record's text, or "" outside a request."""
    rid = _request_id.get()
    return f" [request {rid}]" if rid else ""


def new_request_id() -> str:
    return uuid.uuid4().hex


def valid_request_id(value: str | None) -> str | None:
    """``value`` if it is a usable request id (short, no spaces or quotes), else None."""
    return value if value is not None and _VALID_ID.match(value) else None


@contextlib.contextmanager
def request_context(request_id: str | None) -> Iterator[str | None]:
    """Run a block as part of the request ``request_id`` (None: of no request)."""
    token = _request_id.set(valid_request_id(request_id))
    try:
        yield _request_id.get()
    finally:
        _request_id.reset(token)


class JsonFormatter(logging.Formatter):
    """One JSON object per record (see the module's docstring for the fields)."""

    def __init__(self, process: str = "rehab") -> None:
        super().__init__()
        self.process = process

    def format(self, record: logging.LogRecord) -> str:
        entry: dict[str, Any] = {
            "ts": datetime.fromtimestamp(record.created, UTC).isoformat(timespec="milliseconds"),
            "level": record.levelname.lower(),
            "logger": record.name,
            "msg": record.getMessage(),
            "process": self.process,
            "pid": record.process,
        }
        rid = getattr(record, "request_id", None) or current_request_id()
        if rid:
            entry["request_id"] = rid
        for name, value in vars(record).items():
            if name not in _RECORD_FIELDS and name not in entry and not name.startswith("_"):
                entry[name] = value
        if record.exc_info:
            entry["exc"] = "".join(traceback.format_exception(*record.exc_info)).rstrip()
        if record.stack_info:
            entry["stack"] = record.stack_info
        return json.dumps(entry, default=str, ensure_ascii=False)


class TextFormatter(logging.Formatter):
    """The development format: time, process, level, logger, message, request id."""

    def __init__(self, process: str = "rehab") -> None:
        fmt = "%(asctime)s " + process + "-%(process)d %(levelname)s %(name)s %(message)s"
        super().__init__(fmt)

    def format(self, record: logging.LogRecord) -> str:
        line = super().format(record)
        rid = current_request_id()
        return f"{line} [request {rid}]" if rid else line


def configure_logging(process: str = "api", *, level: str | None = None) -> None:
    """Send every record to stderr as JSON (or text, ``REHAB_LOG_FORMAT``); idempotent."""
    from backend.config import get_settings

    settings = get_settings()
    formatter: logging.Formatter = (
        TextFormatter(process) if settings.log_format == "text" else JsonFormatter(process)
    )
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(formatter)
    handler.set_name("rehab")
    root = logging.getLogger()
    for old in list(root.handlers):
        # ours from before, or a plain stderr handler of basicConfig (never a test
        # runner's capture handlers, which are subclasses)
        if old.get_name() == "rehab" or type(old) is logging.StreamHandler:
            root.removeHandler(old)
    root.addHandler(handler)
    root.setLevel((level or settings.log_level).upper())
    # uvicorn configured its loggers with handlers of their own: route them to ours.
    # Its access log is replaced by the middleware's ``request`` line (with the id).
    for name in ("uvicorn", "uvicorn.error", "uvicorn.access", "huey"):
        lg = logging.getLogger(name)
        lg.handlers.clear()
        lg.propagate = True
    logging.getLogger("uvicorn.access").setLevel(logging.WARNING)


def _route_template(scope: Scope) -> str:
    """The matched route's path template with every router prefix (``/api/x/{id}``)."""
    # FastAPI (>= 0.16x) keeps included routers nested: the full template of the
    # route that answered is on its effective route context; the route itself has
    # only its own router's part
    effective = (scope.get("fastapi") or {}).get("effective_route_context")
    for candidate in (effective, scope.get("route")):
        path = getattr(candidate, "path_format", None) or getattr(candidate, "path", None)
        if isinstance(path, str):
            return path
    if str(scope.get("path", "")).startswith("/assets/"):
        return "/assets"  # the dashboard's static files (a mount, no route)
    return "<unmatched>"


class RequestContext:
    """ASGI middleware: request id in, request id out, one log line, one timing."""

    def __init__(self, app: ASGIApp) -> None:
        self.app = app

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] not in ("http", "websocket"):
            await self.app(scope, receive, send)
            return
        incoming = None
        for name, value in scope.get("headers", ()):
            if name == b"x-request-id":
                incoming = valid_request_id(value.decode("latin-1"))
                break
        rid = incoming or new_request_id()
        token = _request_id.set(rid)
        started = time.perf_counter()
        status = 500

        async def send_with_id(message: Message) -> None:
            nonlocal status
            if message["type"] == "http.response.start":
                status = int(message["status"])
                headers = list(message.get("headers", ()))
                headers.append((b"x-request-id", rid.encode()))
                message = {**message, "headers": headers}
            await send(message)

        try:
            await self.app(scope, receive, send_with_id)
        finally:
            if scope["type"] == "http":
                elapsed = time.perf_counter() - started
                route = _route_template(scope)
                method = scope.get("method", "GET")
                from backend import metrics

                metrics.observe_http(method, route, status, elapsed)
                log.info(
                    "request",
                    extra={
                        "request_id": rid,
                        "method": method,
                        "route": route,
                        "path": scope.get("path", ""),
                        "status": status,
                        "duration_ms": round(elapsed * 1000.0, 3),
                        "client": (scope.get("client") or ("", 0))[0],
                    },
                )
            _request_id.reset(token)

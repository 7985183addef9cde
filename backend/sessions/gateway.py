"""The control gateway: session control in a process of its own, so dashboard reads cannot slow it.

Measured on the 2-core machine, an e-stop sent to the API while 20 clients read from it
waited 13.5 ms (p50) and 44 ms (p99) before its handler even ran: the request is parsed
and routed on the API process's event loop, which shares the interpreter lock with the
threads serving those reads. No priority inside that one process fixed it (a smaller
thread limiter, niced request threads: README, "Safety"). So the control route also runs
here, in ``rehab control-gateway``, a separate process that serves nothing else:

- ``POST /api/sessions/{id}/control``: the same handler as the API's
  (:func:`backend.sessions.router.control_session`: the cached token and permission
  check, delivery before any other database work, the audit row after, the latched
  e-stop of a session that is queued or starting);
- ``GET /api/health`` and ``GET /metrics``.

``rehab serve`` and ``rehab api`` start it as a supervised child on ``REHAB_CONTROL_PORT``
(default: the API's port + 1; ``REHAB_CONTROL_GATEWAY=false`` turns it off). The
dashboard's e-stop button posts here first and falls back to the API's own route when
the gateway does not answer: ``GET /api/control-gateway`` on the API tells it where.

Logins. The session cookie reaches this port too (cookies do not separate ports), and
the dashboard sends its CSRF header as on the API; CORS admits the dashboard's origin
only (``REHAB_CONTROL_ORIGINS``, default the API's own address). A logout must reach
this process's token cache at once:

- scaled (Redis): it listens to the revocation channel, as every API process does;
- embedded: the API sends each revocation to this process as a signed datagram on
  loopback (UDP, the gateway's port number; ``backend.auth.cache.LocalRevocationListener``).
  A lost datagram leaves the entry at most the cache's 10 s, the bound scaled mode has when
  Redis is down. If that port cannot be bound, this process caches no token at all and
  looks each one up (a SQLite lookup per e-stop, which under load costs the e-stop's tail:
  p99 33 ms against 12 ms cached, 20 readers on the 2 cores).
"""

from __future__ import annotations

import os
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager

from fastapi import APIRouter, FastAPI, Request
from fastapi.middleware.cors import CORSMiddleware
from fastapi.responses import Response
from pydantic import BaseModel, Field

from backend import metrics
from backend.api_docs import CHANGE, LOGGED_IN
from backend.config import Settings, get_settings
from backend.deps import CSRF_HEADER, CurrentUser
from backend.observability import REQUEST_ID_HEADER, RequestContext, configure_logging
from backend.sessions.router import control_session
from backend.sessions.schemas import SessionControlRead

#: answer headers the dashboard reads from a cross-origin e-stop answer
EXPOSED_HEADERS = ("X-Commands-Zeroed-At", "X-Command-Received-At", REQUEST_ID_HEADER)
#: how long a browser may reuse the answer to its CORS preflight, s
PREFLIGHT_MAX_AGE_S = 600


def allowed_origins(settings: Settings) -> list[str]:
    """The dashboard origins that may send control commands here."""
    if settings.control_origins.strip():
        return [o.strip().rstrip("/") for o in settings.control_origins.split(",") if o.strip()]
    hosts = {"localhost", "127.0.0.1"}
    if settings.host not in ("0.0.0.0", "::", ""):
        hosts.add(settings.host)
    return sorted(f"{scheme}://{h}:{settings.port}" for h in hosts for scheme in ("http", "https"))


class ControlGatewayRead(BaseModel):
    """Where the dashboard sends session control first."""

    url: str | None = Field(
        description="the control gateway's base address (its routes are the API's, under "
        "/api); null when this installation runs none: use the API's own control route"
    )


#: on the API: where the gateway is
discovery_router = APIRouter(tags=["sessions"])


@discovery_router.get("/control-gateway", response_model=ControlGatewayRead, responses=LOGGED_IN)
def control_gateway(request: Request, _user: CurrentUser) -> ControlGatewayRead:
    """The control gateway's address, for the dashboard's e-stop (the gateway checks every
    command as the API does)."""
    return gateway_address(request)


def gateway_address(request: Request) -> ControlGatewayRead:
    """Where the gateway is, as the browser that sent ``request`` reaches it."""
    settings = get_settings()
    if not settings.control_gateway:
        return ControlGatewayRead(url=None)
    if settings.control_public_url:
        return ControlGatewayRead(url=settings.control_public_url.rstrip("/"))
    host = request.url.hostname or "localhost"
    if ":" in host:  # an IPv6 literal
        host = f"[{host}]"
    return ControlGatewayRead(url=f"{request.url.scheme}://{host}:{settings.control_bind_port}")


def create_gateway_app() -> FastAPI:
    """The control gateway's ASGI app (see the module's docstring)."""
    settings = get_settings()
    configure_logging("gateway")

    @asynccontextmanager
    async def lifespan(_app: FastAPI) -> AsyncIterator[None]:
        configure_logging("gateway")
        from backend.auth.cache import listen_for_revocations

        revocations = listen_for_revocations(
            settings.redis_url, local_port=settings.control_bind_port, key=settings.secret_key
        )
        yield
        if revocations is not None:
            revocations.stop()
        from backend.sessions.estop import flush_pending

        flush_pending(retries=3)  # e-stop audit rows held while the database was down

    app = FastAPI(
        title="Rehab station control gateway",
        version="0.1.0",
        openapi_url=None,
        docs_url=None,
        redoc_url=None,
        lifespan=lifespan,
    )
    app.add_middleware(RequestContext)
    app.add_middleware(
        CORSMiddleware,
        allow_origins=allowed_origins(settings),
        allow_credentials=True,
        allow_methods=["POST"],
        allow_headers=["Content-Type", "Authorization", CSRF_HEADER, REQUEST_ID_HEADER],
        expose_headers=list(EXPOSED_HEADERS),
        max_age=PREFLIGHT_MAX_AGE_S,
    )
    api = APIRouter(prefix="/api")
    api.add_api_route(
        "/sessions/{session_id}/control",
        control_session,
        methods=["POST"],
        response_model=SessionControlRead,
        responses=CHANGE,
    )

    @api.get("/health")
    def health() -> dict[str, str | int]:
        """Liveness: answers without a login (with the pid, for the supervisor's tests)."""
        return {"status": "ok", "process": "control-gateway", "pid": os.getpid()}

    app.include_router(api)

    @app.get("/metrics", include_in_schema=False)
    def metrics_endpoint() -> Response:
        return Response(metrics.render(), media_type=metrics.CONTENT_TYPE_LATEST)

    from backend.app import install_problem_handlers

    install_problem_handlers(app)
    return app

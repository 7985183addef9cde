"""create_app(): the API under /api, the viser proxy under /viser, the dashboard at /.

Every 4xx and 5xx answer is an RFC 9457 problem document (see ``backend.errors``):
``install_problem_handlers`` is the one place errors become HTTP.
"""

from __future__ import annotations

from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from pathlib import Path
from typing import Any

from fastapi import APIRouter, FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import FileResponse, JSONResponse, Response
from fastapi.staticfiles import StaticFiles
from fastapi.telemetry import TelemetryConfig
from sqlalchemy.exc import OperationalError
from starlette.exceptions import HTTPException as StarletteHTTPException

from backend import metrics
from backend.assessments.router import router as assessments_router
from backend.audit.anchor import Anchorer
from backend.audit.router import router as audit_router
from backend.auth.router import router as auth_router
from backend.auth.router import users_router
from backend.config import get_settings
from backend.display.router import router as display_router
from backend.errors import (
    DomainError,
    Invalid,
    InvalidField,
    Unavailable,
    document_problems,
    domain_error_response,
    problem_response,
)
from backend.identification.router import router as identification_router
from backend.observability import RequestContext, configure_logging
from backend.patients.router import router as patients_router
from backend.reports.router import router as reports_router
from backend.sessions.gateway import discovery_router as gateway_discovery
from backend.sessions.router import router as sessions_router
from backend.sites.router import router as sites_router
from backend.studies.router import router as studies_router
from backend.viewer.router import router as viewer_router
from backend.worker.health import readiness
from backend.worker.lease import Reaper

STATIC_DIR = Path(__file__).parent / "static"
#: FastAPI's own OpenTelemetry instrumentation, off: the platform has its metrics
#: (``/metrics``) and its JSON request log, and no OpenTelemetry SDK. Left on, it wraps
#: every request (the logs API's no-op provider counts as configured): about 35 us each.
FRAMEWORK_TELEMETRY: TelemetryConfig = {"tracing": False, "metrics": False, "logs": False}


def create_app(*, start_reaper: bool = True) -> FastAPI:
    settings = get_settings()
    configure_logging("api")

    @asynccontextmanager
    async def lifespan(_app: FastAPI) -> AsyncIterator[None]:
        # again: uvicorn set up its own loggers (text, access log) after create_app
        configure_logging("api")
        reaper = Reaper(period_s=min(2.0, settings.lease_s / 2)) if start_reaper else None
        if reaper is not None:
            reaper.start()
        # the chain's head goes to the anchor file periodically and once more at the end
        anchorer = Anchorer(period_s=settings.audit_anchor_period_s)
        anchorer.start()
        # scaled: logouts on the other API processes reach this one's token cache
        from backend.auth.cache import listen_for_revocations

        revocations = listen_for_revocations(settings.redis_url)
        yield
        if reaper is not None:
            reaper.stop()
        anchorer.stop()
        if revocations is not None:
            revocations.stop()
        from backend.sessions.estop import flush_pending

        flush_pending(retries=3)  # e-stop audit rows held while the database was down

    from backend.api_docs import operation_id  # stable operation ids (listPatients)

    app = FastAPI(
        title="Rehab station API",
        version="0.1.0",
        openapi_url="/api/openapi.json",
        docs_url="/api/docs",
        redoc_url=None,
        lifespan=lifespan,
        generate_unique_id_function=operation_id,
        telemetry=FRAMEWORK_TELEMETRY,
    )
    app.add_middleware(RequestContext)  # request id, access log line, latency histogram
    api = APIRouter(prefix="/api")

    @api.get("/health", tags=["health"])
    def health() -> dict[str, str]:
        """Liveness: answers without a login."""
        return {"status": "ok"}

    @api.get(
        "/ready",
        tags=["health"],
        responses={503: {"description": "a part is not ready (a problem with `checks`)"}},
    )
    def ready() -> Response:
        """Readiness: the database, the queue, Redis (scaled) and a worker heard from."""
        checks = readiness(settings)
        if all(c["ok"] for c in checks.values()):
            return JSONResponse({"ready": True, "checks": checks})
        missing = ", ".join(name for name, c in checks.items() if not c["ok"])
        return problem_response(503, f"not ready: {missing}", checks=checks)

    api.include_router(auth_router)
    api.include_router(patients_router)
    api.include_router(sessions_router)
    api.include_router(identification_router)
    api.include_router(assessments_router)
    api.include_router(sites_router)
    api.include_router(users_router)
    api.include_router(audit_router)
    api.include_router(reports_router)
    api.include_router(studies_router)
    api.include_router(gateway_discovery)
    app.include_router(api)
    app.include_router(viewer_router)
    app.include_router(display_router)

    install_problem_handlers(app)

    if (STATIC_DIR / "assets").is_dir():
        app.mount("/assets", StaticFiles(directory=STATIC_DIR / "assets"), name="assets")

    @app.get("/metrics", include_in_schema=False)
    def metrics_endpoint() -> Response:
        """Prometheus metrics (README, "Metrics")."""
        return Response(metrics.render(), media_type=metrics.CONTENT_TYPE_LATEST)

    @app.get("/", include_in_schema=False)
    def index() -> Response:
        page = STATIC_DIR / "index.html"
        if not page.exists():
            raise Unavailable("dashboard not built: run `make run` (npm ci && npm run build)")
        return FileResponse(page)

    def openapi() -> dict[str, Any]:
        if app.openapi_schema is None:
            app.openapi_schema = document_problems(FastAPI.openapi(app))
        return app.openapi_schema

    app.openapi = openapi  # type: ignore[method-assign]
    return app


def install_problem_handlers(app: FastAPI) -> None:
    """The one mapping of errors to HTTP: every 4xx and 5xx is a problem document."""

    @app.exception_handler(DomainError)
    async def domain_error(_request: Request, exc: DomainError) -> Response:
        return domain_error_response(exc)

    @app.exception_handler(OperationalError)
    async def database_down(_request: Request, exc: OperationalError) -> Response:
        # the database is unreachable (or gone for a moment): say so, never a 500
        return domain_error_response(
            Unavailable("the database does not answer now; try again", retry_after=5)
        )

    @app.exception_handler(RequestValidationError)
    async def validation_error(_request: Request, exc: RequestValidationError) -> Response:
        # Never echo the input back: it may be NaN, huge, or not JSON at all.
        return domain_error_response(Invalid([_field(e) for e in exc.errors()]))

    @app.exception_handler(StarletteHTTPException)
    async def http_error(request: Request, exc: StarletteHTTPException) -> Response:
        # Routing's 404 and 405, and any HTTPException left in a library.
        code = exc.status_code
        path = request.url.path
        index = STATIC_DIR / "index.html"
        if (
            code == 404
            and not path.startswith(("/api", "/viser"))
            and request.method == "GET"
            and index.exists()
        ):
            # The SPA owns every non-API path: serve index.html so deep links work.
            return FileResponse(index)
        headers = dict(exc.headers or {})
        if code < 400:  # not an error (Starlette raises none today)
            return Response(status_code=code, headers=headers)
        if code == 422 and isinstance(exc.detail, list):  # the pre-problem 422 shape
            return domain_error_response(Invalid([_field(e) for e in exc.detail]))
        detail = exc.detail if isinstance(exc.detail, str) else None
        if code == 404 and detail == "Not Found":  # Starlette's routing 404
            detail = "nothing at this path"
        if code == 405 and "Allow" in headers:
            detail = f"method not allowed here; allowed: {headers['Allow']}"
        return problem_response(code, detail, headers=headers)

    @app.exception_handler(Exception)
    async def server_error(_request: Request, _exc: Exception) -> Response:
        # No traceback in the answer; the server still logs the exception.
        return problem_response(500, "unexpected server error")


def _field(error: Any) -> InvalidField:
    """loc, msg and type of one validation error; never its ``input`` or ``ctx``."""
    if not isinstance(error, dict):
        return {"loc": [], "msg": str(error), "type": "value_error"}
    return {
        "loc": list(error.get("loc", ())),
        "msg": str(error.get("msg", "")),
        "type": str(error.get("type", "value_error")),
    }

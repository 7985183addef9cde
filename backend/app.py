"""create_app(): the API under /api, the viser proxy under /viser, the dashboard at /."""

from __future__ import annotations

from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from pathlib import Path

from fastapi import APIRouter, FastAPI, HTTPException, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import FileResponse, JSONResponse, Response
from fastapi.staticfiles import StaticFiles

from backend.assessments.router import router as assessments_router
from backend.audit.router import router as audit_router
from backend.auth.router import router as auth_router
from backend.auth.router import users_router
from backend.config import get_settings
from backend.identification.router import router as identification_router
from backend.patients.router import router as patients_router
from backend.reports.router import router as reports_router
from backend.sessions.router import router as sessions_router
from backend.sites.router import router as sites_router
from backend.viewer.router import router as viewer_router
from backend.worker.lease import Reaper

STATIC_DIR = Path(__file__).parent / "static"


def create_app(*, start_reaper: bool = True) -> FastAPI:
    settings = get_settings()

    @asynccontextmanager
    async def lifespan(_app: FastAPI) -> AsyncIterator[None]:
        reaper = Reaper(period_s=min(2.0, settings.lease_s / 2)) if start_reaper else None
        if reaper is not None:
            reaper.start()
        yield
        if reaper is not None:
            reaper.stop()

    app = FastAPI(
        title="Rehab station API",
        version="0.1.0",
        openapi_url="/api/openapi.json",
        docs_url="/api/docs",
        redoc_url=None,
        lifespan=lifespan,
    )
    api = APIRouter(prefix="/api")

    @api.get("/health", tags=["health"])
    def health() -> dict[str, str]:
        """Liveness: answers without a login."""
        return {"status": "ok"}

    api.include_router(auth_router)
    api.include_router(patients_router)
    api.include_router(sessions_router)
    api.include_router(identification_router)
    api.include_router(assessments_router)
    api.include_router(sites_router)
    api.include_router(users_router)
    api.include_router(audit_router)
    api.include_router(reports_router)
    app.include_router(api)
    app.include_router(viewer_router)

    @app.exception_handler(RequestValidationError)
    async def validation_error(_request: Request, exc: RequestValidationError) -> Response:
        # Never echo the input back: it may be NaN, huge, or not JSON at all.
        detail = [
            {"loc": list(e.get("loc", ())), "msg": str(e.get("msg", "")), "type": e.get("type")}
            for e in exc.errors()
        ]
        return JSONResponse({"detail": detail}, status_code=422)

    @app.exception_handler(404)
    async def not_found(request: Request, exc: Exception) -> Response:
        # The SPA owns every non-API path: serve index.html so deep links work.
        path = request.url.path
        index = STATIC_DIR / "index.html"
        if not path.startswith(("/api", "/viser")) and request.method == "GET" and index.exists():
            return FileResponse(index)
        detail = exc.detail if isinstance(exc, HTTPException) else "not found"
        return JSONResponse({"detail": detail}, status_code=404)

    if (STATIC_DIR / "assets").is_dir():
        app.mount("/assets", StaticFiles(directory=STATIC_DIR / "assets"), name="assets")

    @app.get("/", include_in_schema=False)
    def index() -> Response:
        page = STATIC_DIR / "index.html"
        if not page.exists():
            return JSONResponse(
                {"detail": "dashboard not built: run `make run` (npm ci && npm run build)"},
                status_code=503,
            )
        return FileResponse(page)

    return app

"""Patient display routes: a clinician's display token, the display's state and 3-D view.

- ``POST /api/sessions/{id}/display-token`` (clinician who may read the session): a
  token valid :data:`~backend.display.service.TTL_S` for that session's display only.
- ``GET /api/display/{id}?token=``: what the patient's screen shows (no login).
- ``/display-view/{id}/{token}/`` and its websocket: the session's viser view, proxied
  like ``/viser/{id}/`` but with the token in the path instead of a login (the viser
  client opens its websocket on its page's path, without the query).
"""

from __future__ import annotations

from datetime import UTC, datetime, timedelta
from typing import Annotated

import httpx
from fastapi import APIRouter, Depends, Path, Request, WebSocket
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import Response
from fastapi.security import APIKeyQuery
from pydantic import BaseModel, Field

from backend.api_docs import ONE_OBJECT, problems
from backend.audit import service as audit
from backend.db import get_sessionmaker
from backend.deps import Clinician, SessionDep, session_site_id
from backend.display import service
from backend.errors import BadGateway, NotAuthenticated, NotFound
from backend.sessions.deps import SessionRowDep
from backend.sessions.models import RehabSession, Trial
from backend.viewer.router import pass_through

router = APIRouter(tags=["display"])
#: the display's security scheme: the short-lived token of one session, in the query
display_token_scheme = APIKeyQuery(
    name="token",
    auto_error=False,
    scheme_name="displayToken",
    description="from POST /api/sessions/{id}/display-token: one session's display, 15 min",
)
_VIEW = "/display-view"
_HOP_HEADERS = {"content-encoding", "content-length", "transfer-encoding", "connection"}
_VIEWABLE = {"running", "paused", "estopped"}
SessionId = Annotated[int, Path(ge=1, le=2**31 - 1)]


class DisplayTokenRead(BaseModel):
    token: str
    expires_at: datetime
    url: str = Field(description="the display page, token included")


class DisplayState(BaseModel):
    """What the patient's screen shows of one session."""

    session_id: int
    kind: str
    status: str
    trials_done: int
    trials_total: int
    current_trial: int | None
    score_percent: float | None = Field(description="the last trial's score, when it has one")
    last_error: float | None = Field(description="the last trial's tracking error")
    error_unit: str
    rest_s: float
    next_trial_at: datetime | None = Field(
        description="while resting between trials: when the next one starts"
    )
    view_url: str | None = Field(description="the 3-D view, while the session runs")
    token_expires_at: datetime


@router.post(
    "/api/sessions/{session_id}/display-token",
    response_model=DisplayTokenRead,
    responses=ONE_OBJECT,
)
def create_display_token(row: SessionRowDep, db: SessionDep, user: Clinician) -> DisplayTokenRead:
    """A short-lived token that opens this session's patient display without a login."""
    issued = service.issue(row.id)
    audit.commit_with(
        db=db,
        action="create",
        object_type="display_token",
        object_id=row.id,
        user=user,
        site_id=session_site_id(db=db, session_id=row.id),
        detail=f"patient display token, valid {service.TTL_S // 60} min",
    )
    return DisplayTokenRead(
        token=issued.token,
        expires_at=datetime.fromtimestamp(issued.expires_at, UTC),
        url=f"/display/{row.id}?token={issued.token}",
    )


def _expiry(token: str) -> datetime:
    return datetime.fromtimestamp(int(token.split(".")[0]), UTC)


@router.get(
    "/api/display/{session_id}",
    response_model=DisplayState,
    responses=problems(401, 404, 503),
)
def read_display(
    session_id: SessionId, token: Annotated[str | None, Depends(display_token_scheme)] = None
) -> DisplayState:
    """The patient display's state: progress, the last score, the rest countdown."""
    if token is None or len(token) > 200 or not service.verify(token, session_id):
        raise NotAuthenticated("display token invalid or expired")
    with get_sessionmaker()() as db:
        row = db.get(RehabSession, session_id)
        if row is None:
            raise NotFound(f"session {session_id} not found")
        last = (
            db.query(Trial)
            .filter(Trial.session_id == session_id)
            .order_by(Trial.index.desc())
            .first()
        )
        rest_s = float((row.protocol or {}).get("rest_s", 0.0) or 0.0)
        next_at = None
        if (
            last is not None
            and row.status == "running"
            and row.trials_done < row.trials_total
            and rest_s > 0
        ):
            ended = last.ended_at if last.ended_at.tzinfo else last.ended_at.replace(tzinfo=UTC)
            candidate = ended + timedelta(seconds=rest_s)
            if candidate > datetime.now(UTC):
                next_at = candidate
        score = last.metrics.get("score_percent") if last is not None else None
        return DisplayState(
            session_id=row.id,
            kind=row.kind,
            status=row.status,
            trials_done=row.trials_done,
            trials_total=row.trials_total,
            current_trial=row.current_trial,
            score_percent=float(score) if score is not None else None,
            last_error=float(last.rms_error) if last is not None else None,
            error_unit=last.error_unit if last is not None else "",
            rest_s=rest_s,
            next_trial_at=next_at,
            view_url=(
                f"{_VIEW}/{row.id}/{token}/"
                if row.viewer_address and row.status in _VIEWABLE
                else None
            ),
            token_expires_at=_expiry(token),
        )


def _viewer_address(session_id: int) -> str | None:
    with get_sessionmaker()() as db:
        row = db.get(RehabSession, session_id)
        return row.viewer_address if row is not None else None


@router.get(_VIEW + "/{session_id}/{token}/{path:path}", include_in_schema=False)
async def display_view_page(
    session_id: SessionId, token: str, path: str, request: Request
) -> Response:
    """The viser client page and its files for the display, with the display token."""
    if not service.verify(token, session_id):
        raise NotAuthenticated("display token invalid or expired")
    address = await run_in_threadpool(_viewer_address, session_id)
    if address is None:
        raise NotFound(f"session {session_id} has no live view")
    try:
        async with httpx.AsyncClient(timeout=10.0) as client:
            upstream = await client.get(
                f"http://{address}/{path}", params=dict(request.query_params)
            )
    except httpx.HTTPError as exc:
        raise BadGateway(f"viewer unreachable: {exc}") from exc
    headers = {k: v for k, v in upstream.headers.items() if k.lower() not in _HOP_HEADERS}
    headers["Cache-Control"] = "no-store"
    return Response(upstream.content, status_code=upstream.status_code, headers=headers)


@router.websocket(_VIEW + "/{session_id}/{token}")
async def display_view_socket(websocket: WebSocket, session_id: int, token: str) -> None:
    """The viser websocket for the display, checked against the display token."""
    if not service.verify(token, session_id):
        await websocket.close(code=4401, reason="display token invalid or expired")
        return
    address = await run_in_threadpool(_viewer_address, session_id)
    if address is None:
        await websocket.close(code=4404, reason="no live view")
        return
    await pass_through(websocket, address)

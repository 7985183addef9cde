"""The audit trail, for admins: filtered by user, object, action and time; paginated."""

from __future__ import annotations

from datetime import datetime
from typing import Annotated, Literal

from fastapi import APIRouter, Query

from backend.api_docs import LOGGED_IN
from backend.audit import service
from backend.audit.schemas import AuditList, AuditRead
from backend.deps import Admin, SessionDep

router = APIRouter(prefix="/audit", tags=["audit"])

ActionName = Literal[
    "create",
    "update",
    "archive",
    "login",
    "login_failed",
    "logout",
    "export",
    "session_control",
    "permission_denied",
]


@router.get("", response_model=AuditList, responses=LOGGED_IN)
def list_audit(
    db: SessionDep,
    _admin: Admin,
    user_id: Annotated[int | None, Query(ge=1, le=2**31 - 1)] = None,
    action: ActionName | None = None,
    object_type: Annotated[str | None, Query(max_length=40)] = None,
    object_id: Annotated[str | None, Query(max_length=254)] = None,
    since: Annotated[datetime | None, Query(description="inclusive, ISO 8601 with zone")] = None,
    until: Annotated[datetime | None, Query(description="exclusive, ISO 8601 with zone")] = None,
    limit: Annotated[int, Query(ge=1, le=500)] = 100,
    offset: Annotated[int, Query(ge=0, le=2**31 - 1)] = 0,
) -> AuditList:
    """Audit rows, newest first (admins only)."""
    rows, count = service.list_(
        db=db,
        user_id=user_id,
        action=action,
        object_type=object_type,
        object_id=object_id,
        since=since,
        until=until,
        limit=limit,
        offset=offset,
    )
    return AuditList(data=[AuditRead.model_validate(r) for r in rows], count=count)

"""The session lookup shared by the session and export routers."""

from __future__ import annotations

from typing import Annotated

from fastapi import Depends, Path

from backend.deps import AccessDep, SessionDep, authorize, session_site_id
from backend.sessions import estop, lifecycle, service
from backend.sessions.models import RehabSession


def valid_session(
    session_id: Annotated[int, Path(ge=1, le=2**31 - 1)], db: SessionDep, access: AccessDep
) -> RehabSession:
    """A session the user may read: sessions follow their patient's site (404 otherwise)."""
    row = service.get_or_raise(db=db, session_id=session_id)
    site_id = session_site_id(db=db, session_id=row.id)
    authorize(
        db=db,
        access=access,
        action="read",
        site_id=site_id,
        object_type="session",
        object_id=session_id,
    )
    # every read of a live session keeps the way to it warm for its next e-stop
    live = row.status in lifecycle.ACTIVE_STATUSES
    estop.remember(row, site_id, service.session_read(row) if live else None)
    return row


SessionRowDep = Annotated[RehabSession, Depends(valid_session)]

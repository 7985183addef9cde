"""Typed dependencies: the DB session, the current user, role checks."""

from __future__ import annotations

import hmac
from collections.abc import Callable
from dataclasses import dataclass
from typing import Annotated

from fastapi import Depends, HTTPException, Request, WebSocket, status
from sqlalchemy.orm import Session

from backend.auth.models import AuthToken, User
from backend.auth.service import hash_token, resolve_token
from backend.db import get_db, get_sessionmaker

SESSION_COOKIE = "rehab_session"
CSRF_COOKIE = "rehab_csrf"
CSRF_HEADER = "X-CSRF-Token"
SAFE_METHODS = {"GET", "HEAD", "OPTIONS"}

SessionDep = Annotated[Session, Depends(get_db)]


@dataclass(frozen=True)
class Principal:
    user: User
    token: AuthToken
    via_cookie: bool


def _bearer(header: str | None) -> str | None:
    if not header:
        return None
    scheme, _, value = header.partition(" ")
    return value.strip() if scheme.lower() == "bearer" and value.strip() else None


def get_principal(request: Request, db: SessionDep) -> Principal:
    token = _bearer(request.headers.get("authorization"))
    via_cookie = False
    if token is None:
        token = request.cookies.get(SESSION_COOKIE)
        via_cookie = token is not None
    if not token:
        raise HTTPException(
            status.HTTP_401_UNAUTHORIZED, "not logged in", {"WWW-Authenticate": "Bearer"}
        )
    resolved = resolve_token(db=db, token=token)
    if resolved is None:
        raise HTTPException(
            status.HTTP_401_UNAUTHORIZED,
            "token invalid, expired or revoked",
            {"WWW-Authenticate": "Bearer"},
        )
    user, row = resolved
    if via_cookie and request.method not in SAFE_METHODS:
        sent = request.headers.get(CSRF_HEADER, "")
        if not sent or not hmac.compare_digest(hash_token(sent), row.csrf_hash):
            raise HTTPException(status.HTTP_403_FORBIDDEN, f"missing or wrong {CSRF_HEADER}")
    return Principal(user=user, token=row, via_cookie=via_cookie)


PrincipalDep = Annotated[Principal, Depends(get_principal)]


def get_current_user(principal: PrincipalDep) -> User:
    return principal.user


CurrentUser = Annotated[User, Depends(get_current_user)]


def require_roles(*roles: str) -> Callable[[User], User]:
    def check(user: CurrentUser) -> User:
        if user.role not in roles:
            raise HTTPException(
                status.HTTP_403_FORBIDDEN, f"needs role {' or '.join(roles)}, you are {user.role}"
            )
        return user

    return check


Clinician = Annotated[User, Depends(require_roles("admin", "therapist"))]


def authenticate_connection(conn: Request | WebSocket) -> User | None:
    """Cookie or bearer login for a websocket or a proxied page; None when absent or bad."""
    token = _bearer(conn.headers.get("authorization")) or conn.cookies.get(SESSION_COOKIE)
    if not token:
        return None
    with get_sessionmaker()() as db:
        resolved = resolve_token(db=db, token=token)
        if resolved is None:
            return None
        user = resolved[0]
        db.expunge(user)
        return user

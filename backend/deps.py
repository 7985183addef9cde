"""Typed dependencies: the DB session, the current user, and the one access decision.

Access rules (deny by default, see ``allowed``):

- ``admin`` manages users and sites and may read and change records of every site;
- ``therapist`` reads and changes the records of their own site;
- ``researcher`` reads (pseudonymised) records of their own site and of the sites
  granted to them, and changes no record; at their own site they run in-silico studies
  and control their virtual patients' sessions (``may_run_studies``,
  ``may_control_study_session``), never a clinical session.

An object out of the user's reach answers 404, exactly like one that does not exist;
an object the user may read but not change answers 403. Both are audited as
``permission_denied``.
"""

from __future__ import annotations

import hmac
from collections.abc import Callable
from dataclasses import dataclass
from typing import Annotated, Literal, TypeVar

from fastapi import Depends, Request, WebSocket
from fastapi.concurrency import run_in_threadpool
from fastapi.security import APIKeyCookie, HTTPAuthorizationCredentials, HTTPBearer
from sqlalchemy import select
from sqlalchemy.orm import Session

from backend.audit import service as audit
from backend.auth import cache as token_cache
from backend.auth.models import AuthToken, User
from backend.auth.service import hash_token, resolve_token
from backend.db import get_db, get_sessionmaker
from backend.errors import NotAuthenticated, NotFound, NotPermitted
from backend.patients.models import Patient
from backend.sessions.models import RehabSession
from backend.sites.models import SiteGrant

Action = Literal["read", "write", "manage"]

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


# Declared security schemes (OpenAPI): a bearer token, or the session cookie set at login
# (with the CSRF header on unsafe methods). Neither raises by itself; ``get_principal``
# answers 401 as a problem document when both are absent.
bearer_scheme = HTTPBearer(
    auto_error=False,
    scheme_name="bearer",
    description="`Authorization: Bearer <access_token>` from `POST /api/auth/login`",
)
cookie_scheme = APIKeyCookie(
    name=SESSION_COOKIE,
    auto_error=False,
    scheme_name="sessionCookie",
    description=f"the `{SESSION_COOKIE}` cookie set at login; unsafe methods also need the "
    f"`{CSRF_HEADER}` header (the `{CSRF_COOKIE}` cookie's value)",
)
#: the OpenAPI security requirement of a route that takes either (what ``BearerDep`` and
#: ``CookieDep`` declare), for a route that reads them itself
LOGIN_SECURITY: list[dict[str, list[str]]] = [
    {bearer_scheme.scheme_name: []},
    {cookie_scheme.scheme_name: []},
]
BearerDep = Annotated[HTTPAuthorizationCredentials | None, Depends(bearer_scheme)]
CookieDep = Annotated[str | None, Depends(cookie_scheme)]


def _bearer(header: str | None) -> str | None:
    if not header:
        return None
    scheme, _, value = header.partition(" ")
    return value.strip() if scheme.lower() == "bearer" and value.strip() else None


def lookup_login(db: Session, token: str) -> token_cache.CachedLogin | None:
    """The token's login, from the in-process cache or (on a miss) the database."""
    key = hash_token(token)
    hit = token_cache.cache.get(key)
    if hit is not None:
        return hit
    resolved = resolve_token(db=db, token=token)
    if resolved is None:
        return None
    return token_cache.cache.put(key, *resolved)


def check_csrf(request: Request, login: token_cache.CachedLogin, via_cookie: bool) -> None:
    if via_cookie and request.method not in SAFE_METHODS:
        sent = request.headers.get(CSRF_HEADER, "")
        if not sent or not hmac.compare_digest(hash_token(sent), login.token.csrf_hash):
            raise NotPermitted(f"missing or wrong {CSRF_HEADER}")


def request_token(
    request: Request, bearer: HTTPAuthorizationCredentials | None, cookie: str | None
) -> tuple[str, bool]:
    """The token a request carries and whether it came in the cookie; 401 when none."""
    if bearer is not None and bearer.credentials.strip():
        return bearer.credentials.strip(), False
    if cookie:
        return cookie, True
    raise NotAuthenticated("not logged in")


def get_principal(
    request: Request, db: SessionDep, bearer: BearerDep, cookie: CookieDep
) -> Principal:
    token, via_cookie = request_token(request, bearer, cookie)
    login = lookup_login(db, token)
    if login is None:
        raise NotAuthenticated("token invalid, expired or revoked")
    check_csrf(request, login, via_cookie)
    # attach the cached copies to this request's session without a query
    user = db.merge(login.user, load=False)
    row = db.merge(login.token, load=False)
    return Principal(user=user, token=row, via_cookie=via_cookie)


PrincipalDep = Annotated[Principal, Depends(get_principal)]


def get_current_user(principal: PrincipalDep) -> User:
    return principal.user


CurrentUser = Annotated[User, Depends(get_current_user)]


@dataclass(frozen=True)
class Access:
    """Who is asking and which sites they may read."""

    user: User
    granted_site_ids: frozenset[int]

    @property
    def readable_site_ids(self) -> frozenset[int] | None:
        """None means every site (admins)."""
        if self.user.role == "admin":
            return None
        if self.user.role == "researcher":
            return self.granted_site_ids | {self.user.site_id}
        if self.user.role == "therapist":
            return frozenset({self.user.site_id})
        return frozenset()

    def allowed(self, action: Action, site_id: int | None) -> bool:
        """The one access decision; anything not listed here is refused."""
        role = self.user.role
        if role == "admin":
            return True
        if action == "manage" or site_id is None:
            return False
        if role == "therapist":
            return action in ("read", "write") and site_id == self.user.site_id
        if role == "researcher":
            return action == "read" and (
                site_id == self.user.site_id or site_id in self.granted_site_ids
            )
        return False

    @property
    def pseudonymised(self) -> bool:
        return self.user.role == "researcher"


def may_run_studies(access: Access, site_id: int | None) -> bool:
    """In-silico studies: an admin anywhere, a researcher at their own site; nobody else
    (therapists do not run studies). A study's sessions are of its virtual patients only:
    this permission never reaches a clinical session (see ``may_control_study_session``)."""
    if access.user.role == "admin":
        return True
    return access.user.role == "researcher" and site_id == access.user.site_id


def may_control_study_session(access: Access, site_id: int | None, study_id: int | None) -> bool:
    """A researcher may control a session only when its patient is a study's virtual patient
    (``study_id`` not None) at a site where they run studies; never a clinical session."""
    return study_id is not None and may_run_studies(access, site_id)


def get_access(user: CurrentUser, db: SessionDep) -> Access:
    granted: frozenset[int] = frozenset()
    if user.role == "researcher":
        granted = frozenset(
            db.scalars(select(SiteGrant.site_id).where(SiteGrant.user_id == user.id))
        )
    return Access(user=user, granted_site_ids=granted)


AccessDep = Annotated[Access, Depends(get_access)]


def deny(
    *,
    db: Session,
    access: Access,
    refusal: type[NotFound | NotPermitted],
    object_type: str,
    object_id: object,
    why: str,
) -> NotFound | NotPermitted:
    """Audit a refusal and build the error to raise.

    ``NotFound`` says only "not found" (as if the object did not exist); ``NotPermitted``
    says ``why``.
    """
    db.rollback()
    audit.commit_with(
        db=db,
        action="permission_denied",
        object_type=object_type,
        object_id=object_id,
        user=access.user,
        detail=why,
    )
    if refusal is NotFound:
        return NotFound(f"{object_type} {object_id} not found")
    return NotPermitted(why)


def authorize(
    *,
    db: Session,
    access: Access,
    action: Action,
    site_id: int | None,
    object_type: str,
    object_id: object,
) -> None:
    """404 when the object is out of reach (as if it did not exist), 403 when read-only."""
    if access.allowed(action, site_id):
        return
    if action != "manage" and access.allowed("read", site_id):
        raise deny(
            db=db,
            access=access,
            refusal=NotPermitted,
            object_type=object_type,
            object_id=object_id,
            why=f"a {access.user.role} cannot {action} {object_type} records",
        )
    raise deny(
        db=db,
        access=access,
        refusal=NotFound if action != "manage" else NotPermitted,
        object_type=object_type,
        object_id=object_id,
        why=f"{object_type} {object_id} is outside the sites of {access.user.email}"
        if action != "manage"
        else f"needs role admin, you are {access.user.role}",
    )


def require_roles(*roles: str) -> Callable[..., User]:
    def check(access: AccessDep, db: SessionDep, request: Request) -> User:
        user = access.user
        if user.role not in roles:
            raise deny(
                db=db,
                access=access,
                refusal=NotPermitted,
                object_type="route",
                object_id=f"{request.method} {request.url.path}",
                why=f"needs role {' or '.join(roles)}, you are {user.role}",
            )
        return user

    return check


Clinician = Annotated[User, Depends(require_roles("admin", "therapist"))]
Admin = Annotated[User, Depends(require_roles("admin"))]


def session_site_id(*, db: Session, session_id: int) -> int | None:
    """The site of a session's patient (sessions follow their patient's site)."""
    return db.scalar(
        select(Patient.site_id)
        .join(RehabSession, RehabSession.patient_id == Patient.id)
        .where(RehabSession.id == session_id)
    )


def connection_may_read_session(user: User, session_id: int) -> bool:
    """For the live socket and the viewer proxy: may this user watch this session?"""
    if not 1 <= session_id <= 2**31 - 1:
        return False
    with get_sessionmaker()() as db:
        site_id = session_site_id(db=db, session_id=session_id)
        access = get_access(user, db)
        if site_id is not None and access.allowed("read", site_id):
            return True
        audit.commit_with(
            db=db,
            action="permission_denied",
            object_type="session",
            object_id=session_id,
            user=user,
            detail="live view or socket of a session out of reach",
        )
        return False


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


_T = TypeVar("_T")


async def session_socket_target(
    websocket: WebSocket, session_id: int, load: Callable[[int], _T | None], missing: str
) -> _T | None:
    """The handshake check of a session's websocket (live telemetry, viewer proxy).

    Returns ``load(session_id)`` for a logged-in user who may read the session, or
    closes the socket (4401 not logged in; 4404 ``missing``, also when out of reach)
    and returns None. The socket is not accepted here.
    """
    user = await run_in_threadpool(authenticate_connection, websocket)
    if user is None:
        await websocket.close(code=4401, reason="not logged in")
        return None
    may_read = await run_in_threadpool(connection_may_read_session, user, session_id)
    target = await run_in_threadpool(load, session_id) if may_read else None
    if target is None:
        await websocket.close(code=4404, reason=missing)
    return target

"""Login, logout, the current user, and user management (admins)."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Path, Query, Request, Response, status

from backend.api_docs import CHANGE, LOGGED_IN, problems
from backend.audit import service as audit
from backend.auth import service, throttle
from backend.auth.models import User
from backend.auth.schemas import (
    LoginRequest,
    LoginResponse,
    UserAdminRead,
    UserCreate,
    UserList,
    UserRead,
    UserUpdate,
)
from backend.config import get_settings
from backend.deps import (
    CSRF_COOKIE,
    SESSION_COOKIE,
    Admin,
    CurrentUser,
    PrincipalDep,
    SessionDep,
)
from backend.errors import NotAuthenticated, NotFound, TooManyRequests

router = APIRouter(prefix="/auth", tags=["auth"])
users_router = APIRouter(prefix="/users", tags=["users"])


def _client(request: Request) -> str:
    return throttle.client_address(
        request.client.host if request.client else None,
        request.headers.get("x-forwarded-for"),
        get_settings().trusted_proxies,
    )


@router.post(
    "/login",
    response_model=LoginResponse,
    responses={
        **{
            429: {
                "description": "too many failed logins from this address (for this account, "
                "or for any); see Retry-After"
            }
        },
        **problems(401, 503),
    },
)
def login(
    body: LoginRequest, request: Request, response: Response, db: SessionDep
) -> LoginResponse:
    """Exchange email and password for a bearer token and a browser cookie.

    Failed logins slow down the client address they come from, never the account
    elsewhere: past a few failures for one account from one address, and past more for
    any accounts from one address, each failure doubles the wait (429 with
    ``Retry-After``). Existing and unknown accounts answer alike (README, "Login limits").
    """
    email = service.normalize_email(body.email)
    client = _client(request)
    try:
        attempt = throttle.begin(
            db=db, email=email, address=client, limits=throttle.Limits.of(get_settings())
        )
    except throttle.Throttled as exc:
        audit.commit_with(
            db=db,
            action="login_failed",
            object_type="login",
            object_id=email,
            user_email=email,
            detail=f"from {client}: throttled, retry after {exc.retry_after_s} s",
        )
        raise TooManyRequests(
            "too many failed logins from this address; try again later",
            retry_after=exc.retry_after_s,
        ) from None
    user = service.authenticate(db=db, email=email, password=body.password)
    if user is None:
        audit.commit_with(
            db=db,
            action="login_failed",
            object_type="login",
            object_id=email,
            user_email=email,
            detail=f"from {client}: wrong email or password, or account inactive",
        )
        raise NotAuthenticated("wrong email or password")
    throttle.succeeded(db=db, attempt=attempt)
    settings = get_settings()
    issued = service.issue_token(db=db, user=user, ttl_s=settings.token_ttl_s)
    audit.commit_with(
        db=db,
        action="login",
        object_type="user",
        object_id=user.id,
        user=user,
        site_id=user.site_id,
    )
    for name, value, httponly in (
        (SESSION_COOKIE, issued.access_token, True),
        (CSRF_COOKIE, issued.csrf_token, False),  # read by the dashboard, echoed as a header
    ):
        response.set_cookie(
            name,
            value,
            max_age=settings.token_ttl_s,
            secure=settings.cookie_secure,
            path="/",
            httponly=httponly,
            samesite="strict",
        )
    return LoginResponse(access_token=issued.access_token, user=UserRead.model_validate(user))


@router.post("/logout", status_code=status.HTTP_204_NO_CONTENT, responses=LOGGED_IN)
def logout(principal: PrincipalDep, response: Response, db: SessionDep) -> Response:
    """Revoke the token used for this request."""
    service.revoke_token(db=db, row=principal.token)
    audit.commit_with(
        db=db, action="logout", object_type="user", object_id=principal.user.id, user=principal.user
    )
    response.status_code = status.HTTP_204_NO_CONTENT
    response.delete_cookie(SESSION_COOKIE, path="/")
    response.delete_cookie(CSRF_COOKIE, path="/")
    return response


@router.get("/me", response_model=UserRead, responses=LOGGED_IN)
def me(user: CurrentUser) -> UserRead:
    """The logged-in user."""
    return UserRead.model_validate(user)


UserId = Annotated[int, Path(ge=1, le=2**31 - 1)]


def _read(db: SessionDep, user: User) -> UserAdminRead:
    return UserAdminRead(
        **UserRead.model_validate(user).model_dump(),
        granted_site_ids=service.granted_site_ids(db=db, user_id=user.id),
    )


@users_router.get("", response_model=UserList, responses=LOGGED_IN)
def list_users(
    db: SessionDep,
    _admin: Admin,
    site_id: Annotated[int | None, Query(ge=1, le=2**31 - 1)] = None,
    limit: Annotated[int, Query(ge=1, le=500)] = 100,
    offset: Annotated[int, Query(ge=0, le=2**31 - 1)] = 0,
) -> UserList:
    """Every account (admins only), optionally of one site."""
    rows, count = service.list_users(db=db, site_id=site_id, limit=limit, offset=offset)
    grants = service.granted_site_ids_of(db=db, user_ids=[u.id for u in rows])
    data = [
        UserAdminRead(**UserRead.model_validate(u).model_dump(), granted_site_ids=grants[u.id])
        for u in rows
    ]
    return UserList(data=data, count=count)


@users_router.post(
    "", response_model=UserAdminRead, status_code=status.HTTP_201_CREATED, responses=CHANGE
)
def create_user(body: UserCreate, db: SessionDep, admin: Admin) -> UserAdminRead:
    """Create an account in a site (admins only)."""
    user = service.create_user_audited(db=db, body=body, by=admin)
    return _read(db, user)


@users_router.patch("/{user_id}", response_model=UserAdminRead, responses=CHANGE)
def update_user(user_id: UserId, body: UserUpdate, db: SessionDep, admin: Admin) -> UserAdminRead:
    """Change an account's role, site, grants, password or active flag (admins only)."""
    user = db.get(User, user_id)
    if user is None:
        raise NotFound(f"user {user_id} not found")
    return _read(db, service.update_user_audited(db=db, user=user, body=body, by=admin))

"""Login, logout and the current user."""

from __future__ import annotations

from fastapi import APIRouter, HTTPException, Response, status

from backend.auth import service
from backend.auth.schemas import LoginRequest, LoginResponse, UserRead
from backend.config import get_settings
from backend.deps import CSRF_COOKIE, SESSION_COOKIE, CurrentUser, PrincipalDep, SessionDep

router = APIRouter(prefix="/auth", tags=["auth"])


@router.post("/login", response_model=LoginResponse)
def login(body: LoginRequest, response: Response, db: SessionDep) -> LoginResponse:
    """Exchange email and password for a bearer token and a browser cookie."""
    user = service.authenticate(db=db, email=body.email, password=body.password)
    if user is None:
        raise HTTPException(status.HTTP_401_UNAUTHORIZED, "wrong email or password")
    settings = get_settings()
    issued = service.issue_token(db=db, user=user, ttl_s=settings.token_ttl_s)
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


@router.post("/logout", status_code=status.HTTP_204_NO_CONTENT)
def logout(principal: PrincipalDep, response: Response, db: SessionDep) -> Response:
    """Revoke the token used for this request."""
    service.revoke_token(db=db, row=principal.token)
    response.status_code = status.HTTP_204_NO_CONTENT
    response.delete_cookie(SESSION_COOKIE, path="/")
    response.delete_cookie(CSRF_COOKIE, path="/")
    return response


@router.get("/me", response_model=UserRead)
def me(user: CurrentUser) -> UserRead:
    """The logged-in user."""
    return UserRead.model_validate(user)

"""Accounts, login, tokens, CSRF, and the production secret check."""

from __future__ import annotations

import pytest
from fastapi.testclient import TestClient

from tests.conftest import ADMIN_EMAIL, ADMIN_PASSWORD


def login(client: TestClient, email: str = ADMIN_EMAIL, password: str = ADMIN_PASSWORD) -> str:
    r = client.post("/api/auth/login", json={"email": email, "password": password})
    assert r.status_code == 200, r.text
    return str(r.json()["access_token"])


def test_health_needs_no_login(app_client: TestClient) -> None:
    assert app_client.get("/api/health").json() == {"status": "ok"}


def test_login_returns_bearer_token_user_and_httponly_cookie(app_client: TestClient) -> None:
    r = app_client.post("/api/auth/login", json={"email": ADMIN_EMAIL, "password": ADMIN_PASSWORD})
    assert r.status_code == 200
    body = r.json()
    assert body["token_type"] == "bearer"
    assert body["user"]["email"] == ADMIN_EMAIL and body["user"]["role"] == "admin"
    cookies = r.headers.get_list("set-cookie")
    session_cookie = next(c for c in cookies if c.startswith("rehab_session="))
    assert "HttpOnly" in session_cookie and "SameSite=strict" in session_cookie
    assert any(c.startswith("rehab_csrf=") and "HttpOnly" not in c for c in cookies)


@pytest.mark.parametrize("password", ["wrong-password", ""])
def test_login_with_wrong_password_is_refused(app_client: TestClient, password: str) -> None:
    r = app_client.post("/api/auth/login", json={"email": ADMIN_EMAIL, "password": password})
    assert r.status_code in (401, 422)
    assert "access_token" not in r.json()


def test_login_with_unknown_field_is_refused(app_client: TestClient) -> None:
    r = app_client.post(
        "/api/auth/login",
        json={"email": ADMIN_EMAIL, "password": ADMIN_PASSWORD, "role": "admin"},
    )
    assert r.status_code == 422


def test_every_api_route_but_login_and_health_needs_a_login(app_client: TestClient) -> None:
    app_client.cookies.clear()
    for path in [
        "/api/auth/me",
        "/api/patients",
        "/api/patients/1",
        "/api/sessions/1",
        "/api/sessions/1/trials",
        "/api/protocols",
        "/viser/1/",
    ]:
        assert app_client.get(path).status_code == 401, path
    assert app_client.post("/api/patients", json={}).status_code == 401
    assert app_client.post("/api/sessions/1/control", json={"command": "estop"}).status_code == 401


def test_bearer_token_works_and_logout_revokes_it(app_client: TestClient) -> None:
    token = login(app_client)
    app_client.cookies.clear()
    auth = {"Authorization": f"Bearer {token}"}
    assert app_client.get("/api/auth/me", headers=auth).json()["email"] == ADMIN_EMAIL
    assert app_client.post("/api/auth/logout", headers=auth).status_code == 204
    assert app_client.get("/api/auth/me", headers=auth).status_code == 401


def test_malformed_token_is_refused(app_client: TestClient) -> None:
    app_client.cookies.clear()
    for header in ["Bearer", "Bearer not-a-token", "Basic abc", "bearer  "]:
        assert app_client.get("/api/auth/me", headers={"Authorization": header}).status_code == 401


def test_cookie_requests_that_change_state_need_the_csrf_token(app_client: TestClient) -> None:
    login(app_client)  # the client now holds the cookies
    body = {"code": "P-CSRF", "affected_side": "left"}
    r = app_client.post("/api/patients", json=body)
    assert r.status_code == 403 and "X-CSRF-Token" in r.json()["detail"]
    r = app_client.post("/api/patients", json=body, headers={"X-CSRF-Token": "wrong"})
    assert r.status_code == 403
    csrf = app_client.cookies["rehab_csrf"]
    r = app_client.post("/api/patients", json=body, headers={"X-CSRF-Token": csrf})
    assert r.status_code == 201, r.text
    assert app_client.get("/api/patients").json()["count"] == 1  # GET needs no CSRF


def test_production_refuses_default_or_short_secret_and_audit_key(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    from pydantic import ValidationError

    from backend.config import Settings

    monkeypatch.setenv("REHAB_ENV", "production")
    monkeypatch.delenv("REHAB_SECRET_KEY", raising=False)
    with pytest.raises(ValidationError, match="REHAB_SECRET_KEY"):
        Settings()
    monkeypatch.setenv("REHAB_SECRET_KEY", "short")
    with pytest.raises(ValidationError, match="REHAB_SECRET_KEY"):
        Settings()
    monkeypatch.setenv("REHAB_SECRET_KEY", "x" * 40)
    monkeypatch.delenv("REHAB_AUDIT_KEY", raising=False)
    with pytest.raises(ValidationError, match="REHAB_AUDIT_KEY"):
        Settings()
    monkeypatch.setenv("REHAB_AUDIT_KEY", "short")
    with pytest.raises(ValidationError, match="REHAB_AUDIT_KEY"):
        Settings()
    monkeypatch.setenv("REHAB_AUDIT_KEY", "y" * 40)
    assert Settings().env == "production"


def test_create_user_cli_rejects_bad_role_and_short_password(
    monkeypatch: pytest.MonkeyPatch, app_client: TestClient, capsys: pytest.CaptureFixture[str]
) -> None:
    import io

    from backend.cli import main

    def stdin(text: str) -> None:
        monkeypatch.setattr("sys.stdin", io.StringIO(text))

    with pytest.raises(SystemExit):  # no --password on the command line any more
        main(["create-user", "--email", "a@b.c", "--password", "longenough1", "--role", "admin"])
    stdin("longenough1\n")
    with pytest.raises(SystemExit):
        main(["create-user", "--email", "a@b.c", "--password-stdin", "--role", "god"])
    stdin("short\n")
    assert main(["create-user", "--email", "a@b.c", "--password-stdin", "--role", "therapist"]) == 2
    assert "at least 8" in capsys.readouterr().err
    stdin("longenough1\n")
    assert main(["create-user", "--email", "t@b.c", "--password-stdin", "--role", "therapist"]) == 0
    login(app_client, "t@b.c", "longenough1")

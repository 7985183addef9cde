"""The access matrix: every route in ``app.routes`` walked with a user of another site and
with each role; token attacks; mass assignment."""

from __future__ import annotations

import re
from datetime import timedelta
from typing import Any

import pytest
from fastapi.routing import APIRoute, APIWebSocketRoute
from fastapi.testclient import TestClient
from starlette.websockets import WebSocketDisconnect

from tests.backend.clinic import Clinic, SiteData, bearer, fma_items, make_clinic

#: routes anyone logged in may call; their answers must not leak another site's data
OPEN_TO_ALL = {
    ("GET", "/api/health"),
    ("GET", "/api/ready"),
    ("GET", "/api/auth/me"),
    ("POST", "/api/auth/login"),
    ("POST", "/api/auth/logout"),
    ("GET", "/api/protocols"),
    ("GET", "/api/instruments"),
    ("GET", "/api/patients"),
    ("GET", "/api/sites"),
    ("GET", "/api/presets"),
    ("GET", "/api/control-gateway"),  # an address, the same for everyone
    ("GET", "/api/studies"),  # the studies of one's own site (none of site B's)
}
ADMIN_ONLY_PREFIXES = ("/api/users", "/api/audit")
#: answered by a short-lived display token for one session, not by the login
DISPLAY_TOKEN_ROUTES = {("GET", "/api/display/{session_id}")}


@pytest.fixture
def clinic(app_client: TestClient) -> Clinic:
    return make_clinic(app_client)


def valid_body(method: str, path: str, target: SiteData) -> dict[str, Any] | None:
    """A valid body for each writing route, so a refusal can only come from access rules."""
    correction = {
        "assessed_on": "2026-01-06",
        "assessor": "X",
        "phase": "baseline",
        "arm": "left",
        "items": fma_items(2),
        "reason": "typo in item",
    }
    bodies: dict[tuple[str, str], dict[str, Any]] = {
        ("POST", "/api/auth/login"): {"email": "nobody@example.org", "password": "x"},
        ("POST", "/api/patients"): {"code": "NEW-1", "affected_side": "right"},
        ("PATCH", "/api/patients/{patient_id}"): {"notes": "changed"},
        ("POST", "/api/sessions"): {"patient_id": target.patient["id"], "kind": "exo3d_fes"},
        ("POST", "/api/sessions/{session_id}/control"): {"command": "stop"},
        ("POST", "/api/patients/{patient_id}/assessments"): {
            "instrument": "fmaue",
            "assessed_on": "2026-01-05",
            "assessor": "X",
            "phase": "interim",
            "arm": "left",
            "items": fma_items(2),
        },
        ("PUT", "/api/assessments/{assessment_id}"): correction,
        ("POST", "/api/sites"): {"code": "ZZ", "name": "Evil"},
        ("PATCH", "/api/sites/{site_id}"): {"name": "Renamed"},
        ("POST", "/api/users"): {
            "email": "new@example.org",
            "password": "long-password-1",
            "role": "admin",
            "site_id": target.site_id,
        },
        ("PATCH", "/api/users/{user_id}"): {"role": "admin"},
        ("POST", "/api/studies/{study_id}/control"): {"command": "pause"},
    }
    if method in ("GET", "DELETE", "HEAD"):
        return None
    return bodies.get((method, path), {})


def route_url(path: str, target: SiteData) -> str:
    values = {
        "patient_id": target.patient["id"],
        "session_id": target.session["id"],
        "assessment_id": target.assessment["id"],
        "site_id": target.site_id,
        "user_id": target.users["therapist"],
        "index": 0,
        "path": "",
        "study_id": 2**31 - 2,  # no such study (a study of site B answers the same 404)
        "token": "not-a-token",
    }
    return re.sub(r"{(\w+)(?::\w+)?}", lambda m: str(values[m.group(1)]), path)


def walk_routes(app: Any) -> list[tuple[Any, str]]:
    """Every route of ``app.routes`` with its full path (FastAPI >= 0.163 nests routers)."""
    try:
        from fastapi.routing import _iter_routes_with_context
    except ImportError:  # older FastAPI: app.routes is already flat
        return [(r, r.path) for r in app.routes]
    out = []
    for route, ctx in _iter_routes_with_context(app.routes):
        starlette_route = getattr(ctx, "starlette_route", None)
        full = getattr(starlette_route, "path", None) or getattr(ctx, "path", "")
        out.append((route, full or route.path))
    return out


def http_routes(client: TestClient) -> list[tuple[str, str]]:
    out = []
    for route, path in walk_routes(client.app):
        if isinstance(route, APIRoute) and path.startswith(("/api", "/viser")):
            for method in sorted(route.methods - {"HEAD"}):
                out.append((method, path))
    return out


def _leaks(text: str, other: SiteData) -> bool:
    return other.patient["code"] in text or f"private note of {other.code}" in text


def test_route_list_covers_every_domain(app_client: TestClient) -> None:
    paths = {p for _, p in http_routes(app_client)}
    for needle in ("patients", "sessions", "assessments", "sites", "users", "audit", "viser"):
        assert any(needle in p for p in paths), needle
    assert len(paths) >= 20


@pytest.mark.parametrize("role", ["therapist", "researcher"])
def test_a_user_of_site_a_gets_404_for_every_object_of_site_b(
    app_client: TestClient, clinic: Clinic, role: str
) -> None:
    who = getattr(clinic.a, role)
    checked = 0
    for method, path in http_routes(app_client):
        if path == "/api/auth/logout":
            continue
        url = route_url(path, clinic.b)
        r = app_client.request(method, url, json=valid_body(method, path, clinic.b), headers=who)
        checked += 1
        assert not _leaks(r.text, clinic.b), (method, path, r.text)
        if (method, path) in OPEN_TO_ALL:
            continue
        if (method, path) in DISPLAY_TOKEN_ROUTES:
            assert r.status_code == 401, (method, path, r.status_code)  # the login is no token
            continue
        if method == "POST" and path == "/api/studies":
            # at one's own site, with an empty body (roles: tests/backend/test_studies.py)
            assert r.status_code in (403, 422), r.text
            continue
        if path.startswith(ADMIN_ONLY_PREFIXES) or path.startswith("/api/sites"):
            assert r.status_code == 403, (method, path, r.status_code)
        elif method == "POST" and path == "/api/patients":
            # creating in one's own site: a therapist may, a researcher may not
            assert r.status_code == (201 if role == "therapist" else 403), r.text
        elif path.startswith("/viser"):
            assert r.status_code in (404, 307), (method, path, r.status_code)
        elif role == "researcher" and method != "GET" and "{" not in path:
            # refused on role before any lookup: nothing about site B is revealed
            assert r.status_code in (403, 404), (method, path, r.status_code)
        else:
            assert r.status_code == 404, (method, path, r.status_code, r.text)
    assert checked >= 20
    for ws in ("/api/sessions/{id}/live", "/viser/{id}"):
        url = ws.replace("{id}", str(clinic.b.session["id"]))
        with (
            pytest.raises(WebSocketDisconnect) as exc,
            app_client.websocket_connect(url, headers=who) as sock,
        ):
            sock.receive_text()
        assert exc.value.code == 4404


def test_the_routes_the_matrix_walks_include_every_websocket(app_client: TestClient) -> None:
    sockets = {p for r, p in walk_routes(app_client.app) if isinstance(r, APIWebSocketRoute)}
    assert sockets == {
        "/api/sessions/{session_id}/live",
        "/viser/{session_id}",
        "/display-view/{session_id}/{token}",  # the patient display: its token, tested below
    }


def test_the_patient_display_opens_only_with_its_own_sessions_token(
    app_client: TestClient, clinic: Clinic
) -> None:
    sid_a, sid_b = clinic.a.session["id"], clinic.b.session["id"]
    r = app_client.post(f"/api/sessions/{sid_b}/display-token", headers=clinic.a.therapist)
    assert r.status_code == 404  # another site's session: as if it did not exist
    r = app_client.post(f"/api/sessions/{sid_a}/display-token", headers=clinic.a.therapist)
    assert r.status_code in (200, 201), r.text
    token = r.json()["token"]
    app_client.cookies.clear()
    assert app_client.get(f"/api/display/{sid_a}", params={"token": token}).status_code == 200
    assert app_client.get(f"/api/display/{sid_b}", params={"token": token}).status_code == 401
    assert app_client.get(f"/api/display/{sid_a}", params={"token": token + "x"}).status_code == 401
    with (
        pytest.raises(WebSocketDisconnect),
        app_client.websocket_connect(f"/display-view/{sid_b}/{token}") as sock,
    ):
        sock.receive_text()


@pytest.mark.parametrize("who", ["researcher_a", "researcher_ab"])
def test_a_researcher_changes_nothing_anywhere(
    app_client: TestClient, clinic: Clinic, who: str
) -> None:
    headers = clinic.a.researcher if who == "researcher_a" else clinic.researcher_ab
    for target in (clinic.a, clinic.b):
        for method, path in http_routes(app_client):
            if method == "GET" or path in ("/api/auth/login", "/api/auth/logout"):
                continue
            r = app_client.request(
                method,
                route_url(path, target),
                json=valid_body(method, path, target),
                headers=headers,
            )
            assert not 200 <= r.status_code < 300, (who, method, path, r.status_code)
    admin_view = app_client.get(f"/api/patients/{clinic.a.patient['id']}", headers=clinic.admin)
    assert admin_view.json()["notes"] == "private note of A"


def test_a_researcher_reads_granted_sites_pseudonymised(
    app_client: TestClient, clinic: Clinic
) -> None:
    r = app_client.get(f"/api/patients/{clinic.b.patient['id']}", headers=clinic.researcher_ab)
    assert r.status_code == 200 and r.json()["notes"] is None
    listed = app_client.get("/api/patients", headers=clinic.researcher_ab).json()
    assert {p["code"] for p in listed["data"]} == {"SECRET-A", "SECRET-B"}
    assert all(p["notes"] is None for p in listed["data"])
    aid = clinic.b.assessment["id"]
    assert (
        app_client.get(f"/api/assessments/{aid}", headers=clinic.researcher_ab).status_code == 200
    )
    # the researcher of site A alone does not see site B
    listed = app_client.get("/api/patients", headers=clinic.a.researcher).json()
    assert {p["code"] for p in listed["data"]} == {"SECRET-A"}


def test_a_therapist_works_with_the_patients_of_their_own_site(
    app_client: TestClient, clinic: Clinic
) -> None:
    t = clinic.a.therapist
    pid = clinic.a.patient["id"]
    assert (
        app_client.patch(f"/api/patients/{pid}", json={"notes": "x"}, headers=t).status_code == 200
    )
    listed = app_client.get("/api/patients", headers=t).json()
    assert [p["code"] for p in listed["data"]] == ["SECRET-A"]
    assert app_client.get("/api/users", headers=t).status_code == 403
    assert app_client.get("/api/audit", headers=t).status_code == 403


def test_refusals_are_audited_as_permission_denied(app_client: TestClient, clinic: Clinic) -> None:
    app_client.get(f"/api/patients/{clinic.b.patient['id']}", headers=clinic.a.therapist)
    rows = app_client.get(
        "/api/audit", params={"action": "permission_denied"}, headers=clinic.admin
    ).json()
    assert any(
        r["object_type"] == "patient" and r["object_id"] == str(clinic.b.patient["id"])
        for r in rows["data"]
    )


# -- tokens ----------------------------------------------------------------------------


def test_missing_malformed_and_unknown_tokens_are_401(
    app_client: TestClient, clinic: Clinic
) -> None:
    app_client.cookies.clear()
    url = f"/api/patients/{clinic.a.patient['id']}"
    for headers in (
        {},
        {"Authorization": "Bearer"},
        {"Authorization": "Bearer " + "A" * 43},
        {"Authorization": "Token abc"},
        {"Authorization": "Bearer \x00' OR 1=1 --"},
    ):
        r = app_client.get(url, headers=headers)
        assert r.status_code == 401, headers


def test_expired_and_revoked_tokens_are_401(app_client: TestClient, clinic: Clinic) -> None:
    from sqlalchemy import update

    from backend.auth.models import AuthToken
    from backend.db import get_sessionmaker, utcnow

    url = f"/api/patients/{clinic.a.patient['id']}"
    expired = bearer(app_client, "therapist.a@example.org")
    assert app_client.get(url, headers=expired).status_code == 200
    with get_sessionmaker()() as db:
        db.execute(update(AuthToken).values(expires_at=utcnow() - timedelta(seconds=1)))
        db.commit()
    # a row edited behind the API's back is seen once the token cache's entry ages out
    # (at most its TTL); the API's own revocations below are seen at once
    from backend.auth.cache import cache

    cache.clear()
    assert app_client.get(url, headers=expired).status_code == 401
    revoked = bearer(app_client, "therapist.a@example.org")
    assert app_client.get(url, headers=revoked).status_code == 200  # now cached
    assert app_client.post("/api/auth/logout", headers=revoked).status_code == 204
    assert app_client.get(url, headers=revoked).status_code == 401


def test_a_cached_token_expires_at_its_own_expiry(app_client: TestClient, clinic: Clinic) -> None:
    from sqlalchemy import select, update

    from backend.auth.cache import cache
    from backend.auth.models import AuthToken
    from backend.db import get_sessionmaker, utcnow

    url = f"/api/patients/{clinic.a.patient['id']}"
    headers = bearer(app_client, "therapist.a@example.org")
    assert app_client.get(url, headers=headers).status_code == 200
    with get_sessionmaker()() as db:
        row = db.scalars(select(AuthToken).order_by(AuthToken.id.desc())).first()
        assert row is not None
        entry = cache.get(row.token_hash)
    assert entry is not None  # served from the cache
    # time passes beyond the token's expiry, within the cache's TTL
    past = utcnow() - timedelta(seconds=1)
    with get_sessionmaker()() as db:
        db.execute(update(AuthToken).where(AuthToken.id == row.id).values(expires_at=past))
        db.commit()
    entry.token.expires_at = past
    assert app_client.get(url, headers=headers).status_code == 401


def test_a_changed_user_is_looked_up_again(app_client: TestClient, clinic: Clinic) -> None:
    """Deactivating an account through the API drops its cached tokens at once."""
    url = f"/api/patients/{clinic.a.patient['id']}"
    headers = bearer(app_client, "therapist.a@example.org")
    assert app_client.get(url, headers=headers).status_code == 200
    me = app_client.get("/api/auth/me", headers=headers).json()
    r = app_client.patch(f"/api/users/{me['id']}", json={"is_active": False}, headers=clinic.admin)
    assert r.status_code == 200, r.text
    assert app_client.get(url, headers=headers).status_code == 401


def test_another_users_token_opens_only_that_users_site(
    app_client: TestClient, clinic: Clinic
) -> None:
    url = f"/api/patients/{clinic.a.patient['id']}"
    assert app_client.get(url, headers=clinic.b.therapist).status_code == 404
    # a cookie of one user with the CSRF token of another is refused
    app_client.post(
        "/api/auth/login",
        json={"email": "therapist.a@example.org", "password": "clinic-password-1"},
    )
    csrf_a = app_client.cookies["rehab_csrf"]
    app_client.post(
        "/api/auth/login",
        json={"email": "therapist.b@example.org", "password": "clinic-password-1"},
    )
    r = app_client.patch(
        f"/api/patients/{clinic.b.patient['id']}",
        json={"notes": "x"},
        headers={"X-CSRF-Token": csrf_a},
    )
    assert r.status_code == 403
    app_client.cookies.clear()


# -- mass assignment -------------------------------------------------------------------


@pytest.mark.parametrize(
    ("method", "path", "extra"),
    [
        ("POST", "/api/patients", {"code": "M1", "affected_side": "left", "site_id": 999}),
        ("POST", "/api/patients", {"code": "M1", "affected_side": "left", "id": 5}),
        ("PATCH", "/api/patients/{patient_id}", {"site_id": 999}),
        ("PATCH", "/api/patients/{patient_id}", {"archived_at": None}),
        ("PATCH", "/api/patients/{patient_id}", {"code": "renamed"}),
        ("POST", "/api/auth/login", {"email": "a@b.c", "password": "x", "role": "admin"}),
        ("PUT", "/api/assessments/{assessment_id}", {"total": 66}),
    ],
)
def test_unknown_fields_are_refused(
    app_client: TestClient, clinic: Clinic, method: str, path: str, extra: dict[str, Any]
) -> None:
    url = route_url(path, clinic.a)
    r = app_client.request(method, url, json=extra, headers=clinic.a.therapist)
    assert r.status_code == 422, r.text
    patient = app_client.get(f"/api/patients/{clinic.a.patient['id']}", headers=clinic.admin).json()
    assert patient["site_id"] == clinic.a.site_id and patient["archived_at"] is None

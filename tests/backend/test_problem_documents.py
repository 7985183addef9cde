"""Every 4xx and 5xx body the API gives is an RFC 9457 problem document
(``application/problem+json`` with type, title, status and detail; a 422 also lists the
invalid fields in ``errors``): over the access matrix, over the bad-input cases, for
routing's 404 and 405, and for an unexpected exception."""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path
from typing import Any

import httpx
import pytest
from fastapi.testclient import TestClient

from backend.errors import (
    PROBLEM_MEDIA_TYPE,
    PROBLEM_TYPE_BASE,
    Conflict,
    Invalid,
    NotAuthenticated,
    Unavailable,
    problem,
    unprocessable,
)
from tests.backend.clinic import Clinic, fma_items, make_clinic
from tests.backend.test_access import http_routes, route_url, valid_body
from tests.backend.test_input_hardening import BAD_NUMBERS, numeric_fields, raw_request


@pytest.fixture
def clinic(app_client: TestClient) -> Clinic:
    return make_clinic(app_client)


def assert_problem(r: httpx.Response, *, slug: str | None = None) -> dict[str, Any]:
    """``r`` is an error answered as a problem document; returns the document."""
    where = f"{r.request.method} {r.request.url.path} -> {r.status_code}: {r.text[:300]}"
    assert r.status_code >= 400, where
    assert r.headers["content-type"].split(";")[0] == PROBLEM_MEDIA_TYPE, where
    doc = r.json()
    assert isinstance(doc, dict), where
    assert {"type", "title", "status", "detail"} <= doc.keys(), where
    assert doc["status"] == r.status_code, where
    assert isinstance(doc["type"], str), where
    assert doc["type"].startswith(PROBLEM_TYPE_BASE) or doc["type"] == "about:blank", where
    assert isinstance(doc["title"], str) and doc["title"], where
    assert isinstance(doc["detail"], str) and doc["detail"], where
    assert "Traceback" not in r.text, where
    if slug is not None:
        assert doc["type"] == PROBLEM_TYPE_BASE + slug, where
    if r.status_code == 422:
        assert isinstance(doc.get("errors"), list) and doc["errors"], where
        for e in doc["errors"]:
            assert isinstance(e["loc"], list) and e["loc"], where
            assert e["loc"][0] in ("body", "query", "path", "header", "cookie"), where
            assert isinstance(e["msg"], str) and isinstance(e["type"], str), where
    return doc


def locs(r: httpx.Response) -> list[list[Any]]:
    return [e["loc"] for e in assert_problem(r, slug="invalid")["errors"]]


# -- the access matrix -----------------------------------------------------------------


def test_every_error_of_the_access_matrix_is_a_problem_document(
    app_client: TestClient, clinic: Clinic
) -> None:
    """Every route, with every kind of caller, on an object of their own and another site."""
    callers = {
        "anonymous": {},
        "therapist_a": clinic.a.therapist,
        "researcher_a": clinic.a.researcher,
        "researcher_ab": clinic.researcher_ab,
    }
    statuses: Counter[int] = Counter()
    for name, headers in callers.items():
        for target in (clinic.a, clinic.b):
            for method, path in http_routes(app_client):
                if path == "/api/auth/logout" and name != "anonymous":
                    continue  # would revoke the token the walk uses
                app_client.cookies.clear()
                r = app_client.request(
                    method,
                    route_url(path, target),
                    json=valid_body(method, path, target),
                    headers=headers,
                )
                if r.status_code >= 400:
                    assert_problem(r)
                    statuses[r.status_code] += 1
    # the walk met every refusal the access rules give, and some conflicts
    assert {401, 403, 404} <= statuses.keys(), statuses
    assert statuses[401] >= 20 and statuses[404] >= 20 and statuses[403] >= 10, statuses


def test_refusals_keep_their_wording_and_kind(app_client: TestClient, clinic: Clinic) -> None:
    pid_b = clinic.b.patient["id"]
    r = app_client.get(f"/api/patients/{pid_b}", headers=clinic.a.therapist)
    assert assert_problem(r, slug="not-found")["detail"] == f"patient {pid_b} not found"
    pid_a = clinic.a.patient["id"]
    r = app_client.patch(f"/api/patients/{pid_a}", json={"notes": "x"}, headers=clinic.a.researcher)
    doc = assert_problem(r, slug="not-permitted")
    assert doc["title"] == "Not permitted" and "researcher" in doc["detail"]
    app_client.cookies.clear()
    r = app_client.get(f"/api/patients/{pid_a}")
    assert assert_problem(r, slug="not-authenticated")["detail"] == "not logged in"
    assert r.headers["www-authenticate"] == "Bearer"
    r = app_client.get(f"/api/patients/{pid_a}", headers={"Authorization": "Bearer " + "A" * 43})
    assert assert_problem(r, slug="not-authenticated")["detail"].startswith("token invalid")
    assert r.headers["www-authenticate"] == "Bearer"
    r = app_client.post(
        "/api/patients",
        json={"code": "SECRET-A", "affected_side": "left"},
        headers=clinic.a.therapist,
    )
    assert "SECRET-A" in assert_problem(r, slug="conflict")["detail"]


def test_a_missing_csrf_token_is_a_403_problem(app_client: TestClient, clinic: Clinic) -> None:
    app_client.post(
        "/api/auth/login",
        json={"email": "therapist.a@example.org", "password": "clinic-password-1"},
    )
    r = app_client.patch(f"/api/patients/{clinic.a.patient['id']}", json={"notes": "x"})
    assert "X-CSRF-Token" in assert_problem(r, slug="not-permitted")["detail"]
    app_client.cookies.clear()


def test_a_throttled_login_is_a_429_problem_with_retry_after(
    app_client: TestClient, monkeypatch: pytest.MonkeyPatch
) -> None:
    from backend.config import get_settings

    # a back-off longer than the test (the default, 1 s, could pass on a slow machine)
    monkeypatch.setenv("REHAB_LOGIN_BACKOFF_BASE_S", "60")
    get_settings.cache_clear()
    body = {"email": "admin@example.org", "password": "wrong-password"}
    for _ in range(5):
        assert_problem(app_client.post("/api/auth/login", json=body), slug="not-authenticated")
    r = app_client.post("/api/auth/login", json=body)
    assert r.status_code == 429
    assert_problem(r, slug="too-many-requests")
    assert int(r.headers["retry-after"]) >= 1


def test_an_unreachable_session_process_is_a_503_problem(
    app_client: TestClient, clinic: Clinic
) -> None:
    from sqlalchemy import update

    from backend.db import get_sessionmaker
    from backend.sessions.models import RehabSession

    sid = clinic.a.session["id"]
    with get_sessionmaker()() as db:
        db.execute(
            update(RehabSession)
            .where(RehabSession.id == sid)
            .values(status="running", control_address=None)
        )
        db.commit()
    r = app_client.post(
        f"/api/sessions/{sid}/control", json={"command": "pause"}, headers=clinic.a.therapist
    )
    assert r.status_code == 503
    assert "not reachable" in assert_problem(r, slug="unavailable")["detail"]


def test_a_missing_trial_is_a_404_problem(app_client: TestClient, clinic: Clinic) -> None:
    sid = clinic.a.session["id"]
    for url in (f"/api/sessions/{sid}/trials/0/samples", f"/api/sessions/{sid}/trials/0/replay/"):
        r = app_client.get(url, headers=clinic.a.therapist)
        assert assert_problem(r, slug="not-found")["detail"] == f"session {sid} has no trial 0"


# -- bad input -------------------------------------------------------------------------


def test_every_bad_input_is_a_422_problem_naming_the_field(
    app_client: TestClient, clinic: Clinic
) -> None:
    """The cases of test_input_hardening: each 422 lists the field it refused."""
    t = clinic.a.therapist
    pid = clinic.a.patient["id"]
    patient_fields = numeric_fields(app_client, "PatientCreate")
    update_fields = numeric_fields(app_client, "PatientUpdate")
    protocol = {p["kind"]: p for p in app_client.get("/api/protocols", headers=t).json()["data"]}[
        "exo3d_fes"
    ]
    protocol_fields = [
        k
        for k, v in protocol["json_schema"]["properties"].items()
        if v.get("type") in ("integer", "number")
    ]
    checked = 0
    for bad in BAD_NUMBERS:
        for field in patient_fields:
            body = f'{{"code": "H-1", "affected_side": "left", "{field}": {bad}}}'
            found = locs(raw_request(app_client, "POST", "/api/patients", body, t))
            assert any(loc[:2] == ["body", field] for loc in found), (field, bad, found)
            checked += 1
        for field in update_fields:
            r = raw_request(app_client, "PATCH", f"/api/patients/{pid}", f'{{"{field}": {bad}}}', t)
            assert any(loc[:2] == ["body", field] for loc in locs(r)), (field, bad, r.text)
            checked += 1
        for field in protocol_fields:
            body = f'{{"patient_id": {pid}, "kind": "exo3d_fes", "protocol": {{"{field}": {bad}}}}}'
            found = locs(raw_request(app_client, "POST", "/api/sessions", body, t))
            assert any(loc[:3] == ["body", "protocol", field] for loc in found), (field, found)
            checked += 1
        body = f'{{"patient_id": {bad}, "kind": "exo3d_fes"}}'
        found = locs(raw_request(app_client, "POST", "/api/sessions", body, t))
        assert any(loc[:2] == ["body", "patient_id"] for loc in found), (bad, found)
        text = json.dumps(fma_items(1)).replace('"D.time": 1', f'"D.time": {bad}')
        body = (
            '{"instrument": "fmaue", "assessed_on": "2026-01-01", "assessor": "X", '
            f'"phase": "interim", "arm": "left", "items": {text}}}'
        )
        found = locs(raw_request(app_client, "POST", f"/api/patients/{pid}/assessments", body, t))
        assert any("D.time" in loc for loc in found), (bad, found)
        for q in ("limit", "offset"):
            r = app_client.get("/api/patients", params={q: bad}, headers=t)
            assert ["query", q] in locs(r), (q, bad)
        checked += 4
    for bad in ("NaN", "1e400", str(10**40), "-1", "x"):
        assert ["path", "patient_id"] in locs(app_client.get(f"/api/patients/{bad}", headers=t))
    assert checked > 100


def test_a_422_never_echoes_the_input(app_client: TestClient, clinic: Clinic) -> None:
    secret = "<script>s3cr3t-input</script>"
    r = app_client.post(
        "/api/patients", json={"code": "X", "affected_side": secret}, headers=clinic.a.therapist
    )
    doc = assert_problem(r, slug="invalid")
    assert secret not in r.text and "s3cr3t" not in r.text
    assert ["body", "affected_side"] in [e["loc"] for e in doc["errors"]]
    assert doc["detail"].startswith("1 invalid field: body.affected_side: ")
    assert set(doc["errors"][0]) == {"loc", "msg", "type"}


def test_service_422s_name_their_field(app_client: TestClient, clinic: Clinic) -> None:
    t = clinic.a.therapist
    pid = clinic.a.patient["id"]
    r = app_client.post("/api/sessions", json={"patient_id": pid, "kind": "teleport"}, headers=t)
    assert locs(r) == [["body", "kind"]]
    r = app_client.patch(f"/api/patients/{pid}", json={"notes": None}, headers=t)
    assert locs(r) == [["body", "notes"]]
    r = app_client.get(
        f"/api/patients/{pid}/trials.csv",
        params={"since": "2026-02-01", "until": "2026-01-01"},
        headers=t,
    )
    assert locs(r) == [["query", "until"]]


# -- routing, the SPA fallback, the catch-all -----------------------------------------


def test_an_unknown_api_path_is_a_404_problem(app_client: TestClient, clinic: Clinic) -> None:
    for headers in ({}, clinic.admin):
        app_client.cookies.clear()
        r = app_client.get("/api/no-such-thing", headers=headers)
        assert r.status_code == 404
        assert_problem(r, slug="not-found")
    r = app_client.post("/api/no/such/thing", json={}, headers=clinic.admin)
    assert_problem(r, slug="not-found")


def test_a_wrong_method_is_a_405_problem_that_keeps_allow(app_client: TestClient) -> None:
    r = app_client.delete("/api/health")
    assert r.status_code == 405
    doc = assert_problem(r, slug="method-not-allowed")
    assert r.headers["allow"] == "GET" and "GET" in doc["detail"]
    r = app_client.put("/api/auth/login", json={})
    assert r.status_code == 405 and "POST" in r.headers["allow"]
    assert_problem(r, slug="method-not-allowed")


def test_the_spa_still_serves_its_deep_links(
    app_client: TestClient, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import backend.app

    (tmp_path / "index.html").write_text("<!doctype html><title>dashboard</title>")
    monkeypatch.setattr(backend.app, "STATIC_DIR", tmp_path)
    r = app_client.get("/patients/12/sessions")
    assert r.status_code == 200 and "dashboard" in r.text
    assert_problem(app_client.get("/api/patients/12/nothing"), slug="not-found")
    assert_problem(app_client.get("/viser/not-a-number/x"))
    assert_problem(app_client.post("/patients/12", json={}), slug="not-found")


def test_without_a_built_dashboard_the_root_is_a_503_problem(
    app_client: TestClient, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import backend.app

    monkeypatch.setattr(backend.app, "STATIC_DIR", tmp_path)
    r = app_client.get("/")
    assert "dashboard not built" in assert_problem(r, slug="unavailable")["detail"]


def test_an_unexpected_error_is_a_500_problem_without_a_traceback(
    app_client: TestClient,
) -> None:
    app = app_client.app

    def boom() -> None:
        raise RuntimeError("internal secret: /etc/rehab/key")

    app.add_api_route("/api/test-boom", boom)  # type: ignore[attr-defined]
    client = TestClient(app, raise_server_exceptions=False)
    r = client.get("/api/test-boom")
    assert r.status_code == 500
    doc = assert_problem(r, slug="internal-error")
    assert "secret" not in r.text and "RuntimeError" not in r.text
    assert doc["detail"] == "unexpected server error"


# -- the format itself -----------------------------------------------------------------


def test_the_domain_errors_and_their_documents() -> None:
    err = unprocessable("body", "code", msg="taken")
    assert isinstance(err, Invalid) and err.status == 422
    assert err.errors == [{"loc": ["body", "code"], "msg": "taken", "type": "value_error"}]
    assert err.detail == "1 invalid field: body.code: taken"
    many = Invalid([{"loc": ["body", f"f{i}"], "msg": "bad", "type": "t"} for i in range(5)])
    assert many.detail.startswith("5 invalid fields: body.f0: bad;")
    assert many.detail.endswith("and 2 more")
    assert NotAuthenticated().headers == {"WWW-Authenticate": "Bearer"}
    assert Unavailable("later", retry_after=7).headers == {"Retry-After": "7"}
    assert Conflict("x").headers == {}
    assert problem(404, "gone") == {
        "type": PROBLEM_TYPE_BASE + "not-found",
        "title": "Not found",
        "status": 404,
        "detail": "gone",
    }
    assert problem(418)["type"] == "about:blank"
    assert problem(418)["title"] == "I'm a Teapot"


def test_the_openapi_schema_documents_problem_documents(app_client: TestClient) -> None:
    schema = app_client.get("/api/openapi.json").json()
    assert "HTTPValidationError" not in json.dumps(schema)
    names = schema["components"]["schemas"]
    assert {"Problem", "ValidationProblem", "InvalidField"} <= names.keys()
    operations = [
        op for item in schema["paths"].values() for op in item.values() if "responses" in op
    ]
    assert len(operations) >= 20
    for op in operations:
        for code, response in op["responses"].items():
            if code[0] in "45":
                assert list(response["content"]) == [PROBLEM_MEDIA_TYPE], (op, code)
        assert "4XX" in op["responses"] and "5XX" in op["responses"]
    login = schema["paths"]["/api/auth/login"]["post"]["responses"]
    assert login["422"]["content"][PROBLEM_MEDIA_TYPE]["schema"]["$ref"].endswith(
        "/ValidationProblem"
    )

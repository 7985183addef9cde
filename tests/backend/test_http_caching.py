"""ETag / Cache-Control: only immutable records are cacheable; a 304 needs read access.

Stored trial samples, the trials of a session that is over and a trial's replay
recording carry a strong ETag and ``private, max-age``; ``If-None-Match`` with that tag
answers 304 without the work of the body. A session that may still change is
``no-store`` and has no tag.
"""

from __future__ import annotations

from typing import Any

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import select

from backend import db as database
from backend.auth.service import create_user, default_site
from backend.reports import replay
from backend.reports.synthetic import make_history
from backend.sessions import service as session_service
from backend.sessions.models import RehabSession, Trial
from backend.sites.models import Site
from tests.backend.test_auth import login

PASSWORD = "caching-password-1"
IMMUTABLE = "private, max-age=86400"


@pytest.fixture
def world(app_client: TestClient) -> dict[str, Any]:
    with database.get_sessionmaker()() as db:
        site = default_site(db=db)
        other = Site(code="ELSE", name="Elsewhere")
        db.add(other)
        db.commit()
        create_user(
            db=db, email="t@else.example.org", password=PASSWORD, role="therapist", site_id=other.id
        )
        patient = make_history(db, site_id=site.id, sessions=1, trials=2, samples_per_trial=50)
        done = db.scalar(select(RehabSession.id).where(RehabSession.patient_id == patient.id))
        running = RehabSession(
            patient_id=patient.id,
            kind="exo3d_fes",
            pacing="live",
            protocol={"trials": 3},
            status="running",
            error_unit="rad",
            trials_total=3,
            trials_done=1,
            current_trial=1,
        )
        db.add(running)
        db.flush()
        first = db.scalar(select(Trial).where(Trial.session_id == done, Trial.index == 0))
        assert first is not None
        db.add(
            Trial(
                session_id=running.id,
                index=0,
                label="assisted",
                rms_error=0.01,
                error_unit="rad",
                joint_rms_error={},
                metrics={},
                samples=first.samples,
                sample_schema=first.sample_schema,
                duration_s=first.duration_s,
                started_at=first.started_at,
                ended_at=first.ended_at,
            )
        )
        db.commit()
        ids = {"done": done, "running": running.id}

    def bearer(email: str, password: str) -> dict[str, str]:
        token = login(app_client, email, password)
        app_client.cookies.clear()
        return {"Authorization": f"Bearer {token}"}

    from tests.conftest import ADMIN_EMAIL, ADMIN_PASSWORD

    return {
        "client": app_client,
        "admin": bearer(ADMIN_EMAIL, ADMIN_PASSWORD),
        "other_site": bearer("t@else.example.org", PASSWORD),
        **ids,
    }


def test_trial_samples_carry_a_strong_etag_and_answer_304(
    world: dict[str, Any], monkeypatch: pytest.MonkeyPatch
) -> None:
    c, h = world["client"], world["admin"]
    url = f"/api/sessions/{world['done']}/trials/0/samples"
    r = c.get(url, headers=h)
    assert r.status_code == 200 and r.json()["index"] == 0 and r.json()["n_samples"] == 50
    etag = r.headers["ETag"]
    assert etag.startswith('"') and etag.endswith('"')  # strong: no W/
    assert r.headers["Cache-Control"] == IMMUTABLE
    assert c.get(url, headers=h).headers["ETag"] == etag  # stable
    # another representation of the same trial, another trial: other tags
    assert c.get(url, params={"max_points": 10}, headers=h).headers["ETag"] != etag
    other = c.get(f"/api/sessions/{world['done']}/trials/1/samples", headers=h)
    assert other.headers["ETag"] != etag

    # the 304 does not decode the samples
    def no_decoding(**_kw: Any) -> None:
        raise AssertionError("decoded the samples for a 304")

    monkeypatch.setattr(session_service, "trial_samples", no_decoding)
    for header in (etag, f"W/{etag}", f'"nope", {etag}', "*"):
        r = c.get(url, headers={**h, "If-None-Match": header})
        assert r.status_code == 304, header
        assert r.content == b"" and r.headers["ETag"] == etag
        assert r.headers["Cache-Control"] == IMMUTABLE
    monkeypatch.undo()
    r = c.get(url, headers={**h, "If-None-Match": '"some-other-tag"'})
    assert r.status_code == 200 and r.headers["ETag"] == etag


def test_a_304_is_only_for_who_may_read(world: dict[str, Any]) -> None:
    c = world["client"]
    url = f"/api/sessions/{world['done']}/trials/0/samples"
    etag = c.get(url, headers=world["admin"]).headers["ETag"]
    r = c.get(url, headers={**world["other_site"], "If-None-Match": etag})
    assert r.status_code == 404
    assert c.get(url, headers={"If-None-Match": etag}).status_code == 401


def test_trials_of_a_finished_session_are_cacheable_of_a_running_one_not(
    world: dict[str, Any],
) -> None:
    c, h = world["client"], world["admin"]
    done = c.get(f"/api/sessions/{world['done']}/trials", headers=h)
    assert done.status_code == 200 and done.json()["count"] == 2
    assert done.headers["Cache-Control"] == IMMUTABLE
    etag = done.headers["ETag"]
    again = c.get(f"/api/sessions/{world['done']}/trials", headers={**h, "If-None-Match": etag})
    assert again.status_code == 304 and again.content == b""

    live = c.get(f"/api/sessions/{world['running']}/trials", headers={**h, "If-None-Match": "*"})
    assert live.status_code == 200 and live.json()["count"] == 1
    assert live.headers["Cache-Control"] == "no-store" and "ETag" not in live.headers


def test_a_running_session_state_is_never_cached(world: dict[str, Any]) -> None:
    c, h = world["client"], world["admin"]
    r = c.get(f"/api/sessions/{world['running']}", headers={**h, "If-None-Match": "*"})
    assert r.status_code == 200
    body = r.json()
    assert body["status"] == "running" and body["active"] is True and body["trials_done"] == 1
    assert r.headers["Cache-Control"] == "no-store" and "ETag" not in r.headers
    # the state is read afresh each time: a change shows at once
    with database.get_sessionmaker()() as db:
        row = db.get(RehabSession, world["running"])
        assert row is not None
        row.trials_done = 2
        db.commit()
    assert c.get(f"/api/sessions/{world['running']}", headers=h).json()["trials_done"] == 2


def test_the_session_state_read_refuses_like_the_other_routes(world: dict[str, Any]) -> None:
    c = world["client"]
    url = f"/api/sessions/{world['running']}"
    assert c.get(url, headers=world["other_site"]).status_code == 404  # out of reach
    assert c.get("/api/sessions/999999", headers=world["admin"]).status_code == 404
    assert c.get(url).status_code == 401
    assert c.post("/api/auth/logout", headers=world["other_site"]).status_code in (200, 204)
    assert c.get(url, headers=world["other_site"]).status_code == 401  # revoked at logout
    assert c.get(url, headers=world["admin"]).json()["id"] == world["running"]


def test_replay_recording_has_an_etag_and_a_304_skips_the_build(
    world: dict[str, Any], monkeypatch: pytest.MonkeyPatch
) -> None:
    c, h = world["client"], world["admin"]
    url = f"/api/sessions/{world['done']}/trials/0/replay/recording.viser"
    built: list[int] = []

    def build(**kw: Any) -> bytes:
        built.append(kw["trial"].id)
        return b"recording bytes"

    monkeypatch.setattr(replay, "build_recording", build)
    r = c.get(url, headers=h)
    assert r.status_code == 200 and r.content == b"recording bytes" and len(built) == 1
    etag = r.headers["ETag"]
    assert etag.startswith('"') and r.headers["Cache-Control"] == IMMUTABLE

    def no_build(**_kw: Any) -> bytes:
        raise AssertionError("built or read a recording for a 304")

    monkeypatch.setattr(replay, "build_recording", no_build)
    monkeypatch.setattr(replay, "recording", no_build)
    r = c.get(url, headers={**h, "If-None-Match": etag})
    assert r.status_code == 304 and r.headers["ETag"] == etag and r.content == b""


def test_the_304_is_documented_where_it_can_happen(app_client: TestClient) -> None:
    paths = app_client.get("/api/openapi.json").json()["paths"]
    for path in (
        "/api/sessions/{session_id}/trials",
        "/api/sessions/{session_id}/trials/{index}/samples",
        "/api/sessions/{session_id}/trials/{index}/replay/recording.viser",
    ):
        assert "304" in paths[path]["get"]["responses"], path
    assert "304" not in paths["/api/sessions/{session_id}"]["get"]["responses"]

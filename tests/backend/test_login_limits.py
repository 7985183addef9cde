"""Login limits against a real server, from distinct loopback source addresses.

`rehab api` listens on 127.0.0.1; each client binds its own source address
(127.0.0.2, 127.0.0.3, ...) with ``httpx.HTTPTransport(local_address=...)``, so the
server sees distinct client addresses. Limits are set low here (3 failures per
account and address, 6 per address, back-off from 30 s) so that a block outlasts
the test.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import closing
from pathlib import Path
from typing import Any

import httpx
import pytest
from fastapi.testclient import TestClient

from backend.auth.throttle import client_address
from tests.conftest import ADMIN_EMAIL, ADMIN_PASSWORD, Server, start_server

FREE_PAIR, FREE_ADDRESS, BASE_S = 3, 6, 30


@pytest.fixture(scope="module")
def api(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Server]:
    srv = start_server(
        tmp_path_factory.mktemp("login-limits"),
        workers=0,
        extra_env={
            "REHAB_LOGIN_FREE_FAILURES": str(FREE_PAIR),
            "REHAB_LOGIN_FREE_FAILURES_PER_ADDRESS": str(FREE_ADDRESS),
            "REHAB_LOGIN_BACKOFF_BASE_S": str(BASE_S),
            "REHAB_TRUSTED_PROXIES": "127.0.0.9",
        },
    )
    try:
        yield srv
    finally:
        srv.stop()


def _from(api: Server, address: str) -> httpx.Client:
    return httpx.Client(
        base_url=api.base_url,
        transport=httpx.HTTPTransport(local_address=address),
        timeout=30,
    )


def _login(c: httpx.Client, email: str, password: str, **headers: str) -> httpx.Response:
    return c.post("/api/auth/login", json={"email": email, "password": password}, headers=headers)


def _failures(api: Server, email: str) -> list[str]:
    with closing(api.client()) as admin:  # the admin logs in from 127.0.0.1
        rows = admin.get(
            "/api/audit",
            params={"action": "login_failed", "object_id": email, "limit": 500},
        ).json()["data"]
    return [r["detail"] for r in rows]


def _user(api: Server, email: str, password: str) -> None:
    with closing(api.client()) as admin:
        site_id = admin.get("/api/auth/me").json()["site_id"]
        r = admin.post(
            "/api/users",
            json={"email": email, "password": password, "role": "therapist", "site_id": site_id},
        )
        assert r.status_code == 201, r.text


def _throttled(r: httpx.Response) -> dict[str, Any]:
    assert r.status_code == 429, r.text
    assert r.headers["content-type"].startswith("application/problem+json")
    assert 1 <= int(r.headers["Retry-After"]) <= BASE_S
    doc = dict(r.json())
    assert doc["status"] == 429 and doc["type"].endswith("/too-many-requests")
    return doc


def test_an_account_attacked_from_one_address_still_logs_in_from_another(api: Server) -> None:
    email = "attacked@example.org"
    _user(api, email, "right-password-1")
    with _from(api, "127.0.0.2") as attacker:
        for _ in range(FREE_PAIR):
            assert _login(attacker, email, "guess-wrong").status_code == 401
        # blocked for this account from here, even with the right password
        _throttled(_login(attacker, email, "right-password-1"))
    with _from(api, "127.0.0.3") as owner:
        r = _login(owner, email, "right-password-1")
        assert r.status_code == 200, r.text
        assert r.json()["user"]["email"] == email
    failures = _failures(api, email)
    assert len(failures) == FREE_PAIR + 1  # every failure audited, the refused one too
    assert all(d.startswith("from 127.0.0.2: ") for d in failures), failures
    assert sum("throttled" in d for d in failures) == 1


def test_spraying_one_password_over_many_accounts_from_one_address_is_limited(
    api: Server,
) -> None:
    for i in range(3):
        _user(api, f"sprayed{i}@example.org", f"their-own-password-{i}")
    targets = [f"sprayed{i}@example.org" for i in range(3)]
    targets += [f"guessed{i}@example.org" for i in range(FREE_ADDRESS)]
    statuses = []
    with _from(api, "127.0.0.4") as sprayer:
        for email in targets:
            statuses.append(_login(sprayer, email, "Winter2026!").status_code)
        # the address is held back for every account, a real one with its password too
        _throttled(_login(sprayer, ADMIN_EMAIL, ADMIN_PASSWORD))
    assert statuses == [401] * FREE_ADDRESS + [429] * (len(targets) - FREE_ADDRESS)
    with _from(api, "127.0.0.5") as other:  # nobody else is affected
        assert _login(other, "sprayed0@example.org", "their-own-password-0").status_code == 200


def test_existing_and_unknown_accounts_answer_alike(api: Server) -> None:
    known, unknown = "known@example.org", "not-an-account@example.org"
    _user(api, known, "known-password-1")
    answers: dict[str, list[tuple[int, Any, set[str]]]] = {}
    for address, email in (("127.0.0.6", known), ("127.0.0.7", unknown)):
        with _from(api, address) as c:
            seq = []
            for _ in range(FREE_PAIR + 2):
                r = _login(c, email, "wrong-password")
                headers = {h for h in r.headers if h.lower() not in ("date", "x-request-id")}
                seq.append((r.status_code, r.json(), headers))
            answers[email] = seq
    assert answers[known] == answers[unknown]
    assert [s for s, _, _ in answers[known]] == [401] * FREE_PAIR + [429, 429]
    # the same back-off, as stored: one failure counted per attempt let through
    assert len(_failures(api, known)) == len(_failures(api, unknown)) == FREE_PAIR + 2


def test_x_forwarded_for_counts_only_from_a_trusted_proxy(api: Server) -> None:
    email = "forwarded@example.org"
    with _from(api, "127.0.0.9") as proxy:  # listed in REHAB_TRUSTED_PROXIES
        r = _login(proxy, email, "x-wrong-pass", **{"X-Forwarded-For": "203.0.113.7"})
        assert r.status_code == 401
    with _from(api, "127.0.0.10") as spoofer:  # not a proxy: its header is ignored
        _login(spoofer, email, "x-wrong-pass", **{"X-Forwarded-For": "198.51.100.1"})
    details = sorted(_failures(api, email))
    assert [d.split(":")[0] for d in details] == ["from 127.0.0.10", "from 203.0.113.7"]


@pytest.mark.parametrize(
    ("peer", "forwarded", "trusted", "client"),
    [
        ("10.0.0.5", None, "", "10.0.0.5"),
        ("10.0.0.5", "1.2.3.4", "", "10.0.0.5"),  # no trusted proxy: the header is ignored
        ("10.0.0.5", "1.2.3.4", "10.0.0.0/24", "1.2.3.4"),
        # the client put a forged entry first; the proxy appended the real one
        ("10.0.0.5", "6.6.6.6, 1.2.3.4", "10.0.0.5", "1.2.3.4"),
        # two proxies in a row, both trusted
        ("10.0.0.5", "1.2.3.4, 10.0.0.6", "10.0.0.5, 10.0.0.6", "1.2.3.4"),
        ("10.0.0.5", "not-an-address", "10.0.0.5", "10.0.0.5"),
        ("::1", "2001:db8::1", "::1", "2001:db8::1"),
    ],
)
def test_client_address(peer: str, forwarded: str | None, trusted: str, client: str) -> None:
    assert client_address(peer, forwarded, trusted) == client


def test_a_bad_trusted_proxies_setting_is_refused(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    from pydantic import ValidationError

    from backend.config import Settings

    monkeypatch.setenv("REHAB_DATA_DIR", str(tmp_path))
    monkeypatch.setenv("REHAB_TRUSTED_PROXIES", "10.0.0.1, not-a-network")
    with pytest.raises(ValidationError, match="REHAB_TRUSTED_PROXIES"):
        Settings()


def test_the_back_off_doubles_after_the_free_failures_up_to_its_cap() -> None:
    from backend.auth.throttle import Limits

    limits = Limits(free_pair=2, free_address=100, base_s=1.0, max_s=8.0, forget_s=60.0)
    assert [limits.backoff_s(n, free=2) for n in range(1, 8)] == [0, 1, 2, 4, 8, 8, 8]
    assert limits.backoff_s(10**6, free=2) == 8  # no overflow however long it goes


def test_forgotten_keys_are_deleted_when_a_new_one_is_counted(app_client: TestClient) -> None:
    from datetime import timedelta

    import sqlalchemy as sa

    from backend.auth.models import LoginThrottle
    from backend.auth.throttle import Limits, begin
    from backend.db import get_sessionmaker, utcnow

    limits = Limits(free_pair=5, free_address=20, base_s=1.0, max_s=900.0, forget_s=3600.0)
    with get_sessionmaker()() as db:
        old = utcnow() - timedelta(hours=2)
        db.add(LoginThrottle(scope="address", key="0" * 64, failures=3, last_failure_at=old))
        blocked = utcnow() + timedelta(hours=1)
        db.add(
            LoginThrottle(
                scope="address",
                key="1" * 64,
                failures=9,
                last_failure_at=old,
                blocked_until=blocked,
            )
        )
        db.commit()
        begin(db=db, email="new@example.org", address="192.0.2.1", limits=limits)
        keys = set(db.scalars(sa.select(LoginThrottle.key)))
    assert "0" * 64 not in keys  # forgotten: gone
    assert "1" * 64 in keys  # still blocked: kept
    assert len(keys) == 3  # and the pair and address keys just counted

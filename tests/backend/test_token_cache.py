"""The token cache: bounded, short-lived, and revoked on every API process."""

from __future__ import annotations

import time
from datetime import timedelta

import pytest

from backend.auth import cache as token_cache
from backend.auth.models import AuthToken, User
from backend.db import utcnow
from tests.conftest import redis_available, require


def _login(user_id: int, *, expires_in_s: float = 3600) -> tuple[User, AuthToken]:
    user = User(
        id=user_id,
        email=f"u{user_id}@example.org",
        password_hash="x",
        role="therapist",
        site_id=1,
        is_active=True,
        created_at=utcnow(),
    )
    token = AuthToken(
        id=user_id * 10,
        user_id=user_id,
        token_hash=f"h{user_id}",
        csrf_hash="c",
        created_at=utcnow(),
        expires_at=utcnow() + timedelta(seconds=expires_in_s),
        revoked_at=None,
    )
    return user, token


def test_entries_age_out_and_the_oldest_go_first() -> None:
    cache = token_cache.TokenCache(ttl_s=0.05, size=2)
    for uid in (1, 2, 3):
        cache.put(f"h{uid}", *_login(uid))
    assert len(cache) == 2 and cache.get("h1") is None  # the least recently used left
    hit = cache.get("h3")
    assert hit is not None and hit.user.email == "u3@example.org"
    time.sleep(0.06)
    assert cache.get("h3") is None  # older than its TTL: looked up again


def test_an_expired_token_is_never_served_from_the_cache() -> None:
    cache = token_cache.TokenCache(ttl_s=60)
    cache.put("h1", *_login(1, expires_in_s=-1))
    assert cache.get("h1") is None


def test_the_copies_are_detached_from_any_session() -> None:
    from sqlalchemy import inspect

    cache = token_cache.TokenCache()
    entry = cache.put("h1", *_login(1))
    state = inspect(entry.user)
    assert state.detached and state.identity == (1,)


def test_a_revocation_reaches_every_api_process(monkeypatch: pytest.MonkeyPatch) -> None:
    """Scaled mode: a logout on one API process drops the token on another."""
    require("redis", redis_available(), "nothing listens on 127.0.0.1:6379")
    url = "redis://127.0.0.1:6379/0"
    monkeypatch.setattr(token_cache, "_redis_url", lambda: url)
    listener = token_cache.RevocationListener(url)
    listener.start()
    try:
        time.sleep(0.3)  # subscribed (it clears the cache when it subscribes)
        token_cache.cache.put("h1", *_login(1))
        token_cache.cache.put("h2", *_login(2))
        token_cache._publish("token:h1")  # what the other process's logout sends
        token_cache._publish("user:2")  # what the other process's user change sends
        for _ in range(50):
            if token_cache.cache.get("h1") is None and token_cache.cache.get("h2") is None:
                break
            time.sleep(0.05)
        assert token_cache.cache.get("h1") is None
        assert token_cache.cache.get("h2") is None
    finally:
        listener.stop()
        token_cache.cache.clear()

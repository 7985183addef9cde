"""Patient display tokens: one session, a fixed lifetime, the server's key."""

from __future__ import annotations

from backend.display import service

KEY = "k" * 40


def test_token_opens_its_session_until_it_expires() -> None:
    t = service.issue(7, now=1_000_000, secret=KEY)
    assert t.expires_at == 1_000_000 + service.TTL_S == 1_000_900
    assert service.verify(t.token, 7, now=1_000_000 + 899, secret=KEY)
    assert not service.verify(t.token, 7, now=1_000_000 + 901, secret=KEY)


def test_token_is_scoped_to_one_session_and_one_key() -> None:
    t = service.issue(7, now=1_000_000, secret=KEY)
    assert not service.verify(t.token, 8, now=1_000_001, secret=KEY)
    assert not service.verify(t.token, 7, now=1_000_001, secret="other" * 8)


def test_tampered_or_malformed_tokens_are_refused() -> None:
    t = service.issue(7, now=1_000_000, secret=KEY)
    head, sig = t.token.split(".")
    later = f"{int(head) + 3600}.{sig}"  # expiry moved: signature no longer matches
    assert not service.verify(later, 7, now=1_000_001, secret=KEY)
    for bad in (None, "", "abc", "1.2.3", f"x.{sig}"):
        assert not service.verify(bad, 7, now=1_000_001, secret=KEY)

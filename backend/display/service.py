"""Display tokens: HMAC-SHA256 over (session id, expiry) with the server's secret key.

A token lets its bearer read ONE session's display (its state, score and 3-D view)
until it expires (:data:`TTL_S`); it carries no user and grants nothing else. It is
``"<expiry>.<signature>"``: the session id is not in it, so it is checked against
the session the request names.
"""

from __future__ import annotations

import hashlib
import hmac
import time
from dataclasses import dataclass

from backend.config import get_settings

#: how long a display token is valid, s
TTL_S = 15 * 60
_PURPOSE = b"rehab-display-v1"


def _signature(secret: str, session_id: int, expires: int) -> str:
    message = _PURPOSE + f":{session_id}:{expires}".encode()
    return hmac.new(secret.encode(), message, hashlib.sha256).hexdigest()


@dataclass(frozen=True)
class DisplayToken:
    token: str
    expires_at: int  # unix time, s


def issue(session_id: int, *, now: float | None = None, secret: str | None = None) -> DisplayToken:
    """A token for session ``session_id``'s display, valid for :data:`TTL_S` from ``now``."""
    key = secret if secret is not None else get_settings().secret_key
    expires = int(time.time() if now is None else now) + TTL_S
    return DisplayToken(f"{expires}.{_signature(key, session_id, expires)}", expires)


def verify(
    token: str | None, session_id: int, *, now: float | None = None, secret: str | None = None
) -> bool:
    """True when ``token`` was issued for ``session_id`` and has not expired."""
    if not token or token.count(".") != 1:
        return False
    head, sig = token.split(".")
    if not head.isdigit():
        return False
    expires = int(head)
    if expires < (time.time() if now is None else now):
        return False
    key = secret if secret is not None else get_settings().secret_key
    return hmac.compare_digest(sig, _signature(key, session_id, expires))

"""HTTP caching of the records that never change: strong ETags, ``If-None-Match`` -> 304.

Only immutable representations are cacheable (a stored trial's samples, the trials of a
session that is over, a trial's replay recording): they carry a strong ``ETag`` and
``Cache-Control: private, max-age=...`` (private: they are a patient's records, behind
a login; never in a shared cache). A request whose ``If-None-Match`` names the current
tag answers ``304 Not Modified`` without a body. Whatever may still change (a session
that is not over, its trial list) is ``no-store``.

The access check runs before any of this: a 304 is only ever an answer to someone who
may read the record.
"""

from __future__ import annotations

import hashlib

from fastapi import Request, Response

#: immutable records: a browser may keep them for a day without asking again
IMMUTABLE = "private, max-age=86400"
#: a session's state while it may still change: never stored anywhere
NO_STORE = "no-store"
#: part of every tag: a change of a representation's shape changes its tags
REPRESENTATION = "1"

#: the ``responses=`` entry of a route that can answer 304
NOT_MODIFIED: dict[int | str, dict[str, str]] = {
    304: {"description": "not modified: `If-None-Match` names the current `ETag` (no body)"}
}


def strong_etag(*parts: object) -> str:
    """A strong entity tag from what determines the representation (ids, state, bytes)."""
    h = hashlib.sha256(REPRESENTATION.encode())
    for part in parts:
        h.update(b"\x1f")
        h.update(part if isinstance(part, bytes) else repr(part).encode())
    return f'"{h.hexdigest()[:32]}"'


def none_match(request: Request, etag: str) -> bool:
    """Whether ``If-None-Match`` names ``etag`` (or is ``*``): the weak comparison that
    RFC 9110 13.1.2 prescribes for this header."""
    header = request.headers.get("if-none-match")
    if not header:
        return False
    for candidate in header.split(","):
        tag = candidate.strip()
        if tag == "*" or tag.removeprefix("W/") == etag:
            return True
    return False


def not_modified(etag: str, cache_control: str) -> Response:
    return Response(status_code=304, headers={"ETag": etag, "Cache-Control": cache_control})


def cached(
    request: Request, etag: str, body: bytes, media_type: str, cache_control: str = IMMUTABLE
) -> Response:
    """``body`` with its tag, or 304 when the client holds it already."""
    if none_match(request, etag):
        return not_modified(etag, cache_control)
    return Response(
        content=body,
        media_type=media_type,
        headers={"ETag": etag, "Cache-Control": cache_control},
    )

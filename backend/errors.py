"""Domain errors and the one error format of the API: RFC 9457 problem documents.

Services, dependencies and routers raise the errors below; they know nothing of HTTP
beyond the status each one stands for. ``backend.app`` maps them (and FastAPI's own
validation errors, Starlette's routing 404/405 and any unexpected exception) to one
response shape, with media type ``application/problem+json``::

    {
      "type": "https://rehab-station.invalid/problems/not-found",
      "title": "Not found",
      "status": 404,
      "detail": "patient 7 not found"
    }

- ``type`` is :data:`PROBLEM_TYPE_BASE` + a slug from :data:`PROBLEM_TYPES` (one per
  status the API gives). The ``.invalid`` host (RFC 2606) never resolves: the URIs are
  stable identifiers to compare, not pages to fetch. A status not in the table (none
  today) gets ``"about:blank"``, which RFC 9457 reserves for "nothing beyond the HTTP
  status", with the status phrase as title.
- ``title`` is fixed per ``type``; ``status`` equals the HTTP status; ``detail`` is
  always a human-readable string about this occurrence.
- A 422 (:class:`Invalid`) adds ``"errors"``: the invalid fields, in the list format
  FastAPI has always used, ``[{"loc": ["body", "code"], "msg": "...", "type": "..."}]``
  (``loc`` starts with ``body``, ``query``, ``path`` or ``header``). The input is never
  echoed back.

Backwards compatibility: before problem documents a 422's ``detail`` *was* that list.
RFC 9457 requires ``detail`` to be a string, so a 422's ``detail`` is now a one-line
summary (``"1 invalid field: body.code: Field required"``) and the list lives only in
``errors``; clients (the dashboard's ``ApiError``) read the fields from ``errors``.
Every other status kept its ``detail`` string unchanged.
"""

from __future__ import annotations

import copy
from collections.abc import Mapping, Sequence
from http import HTTPStatus
from typing import Any, ClassVar, TypedDict

from fastapi.responses import JSONResponse

PROBLEM_MEDIA_TYPE = "application/problem+json"
#: ``type`` of every problem document the API gives is this + a slug
PROBLEM_TYPE_BASE = "https://rehab-station.invalid/problems/"

#: HTTP status -> (slug of ``type``, ``title``)
PROBLEM_TYPES: dict[int, tuple[str, str]] = {
    400: ("bad-request", "Bad request"),
    401: ("not-authenticated", "Not authenticated"),
    403: ("not-permitted", "Not permitted"),
    404: ("not-found", "Not found"),
    405: ("method-not-allowed", "Method not allowed"),
    409: ("conflict", "Conflict"),
    422: ("invalid", "Invalid input"),
    429: ("too-many-requests", "Too many requests"),
    500: ("internal-error", "Internal server error"),
    502: ("bad-gateway", "Bad gateway"),
    503: ("unavailable", "Service unavailable"),
}


class InvalidField(TypedDict):
    """One entry of a 422's ``errors``."""

    loc: list[str | int]
    msg: str
    type: str


def problem_type(status: int) -> tuple[str, str]:
    """(``type`` URI, ``title``) of a status."""
    known = PROBLEM_TYPES.get(status)
    if known is None:
        try:
            phrase = HTTPStatus(status).phrase
        except ValueError:
            phrase = "Error"
        return "about:blank", phrase
    slug, title = known
    return PROBLEM_TYPE_BASE + slug, title


class DomainError(Exception):
    """Base of the errors services raise; ``status`` is the HTTP status it maps to."""

    status: ClassVar[int] = 500

    def __init__(self, detail: str, *, headers: Mapping[str, str] | None = None) -> None:
        super().__init__(detail)
        self.detail = detail
        self.headers: dict[str, str] = dict(headers or {})

    def extensions(self) -> dict[str, Any]:
        """Members added to the problem document besides type/title/status/detail."""
        return {}


class NotAuthenticated(DomainError):
    """401: no login, or a token that is invalid, expired or revoked."""

    status = 401

    def __init__(self, detail: str = "not logged in", *, challenge: str | None = "Bearer") -> None:
        super().__init__(detail, headers={"WWW-Authenticate": challenge} if challenge else None)


class NotPermitted(DomainError):
    """403: the user may see the object (or route) but not do this."""

    status = 403


class NotFound(DomainError):
    """404: no such object, or one out of the user's reach (answered alike)."""

    status = 404


class Conflict(DomainError):
    """409: the request does not fit the object's current state."""

    status = 409


class Invalid(DomainError):
    """422: the input is invalid; ``errors`` names each invalid field."""

    status = 422

    def __init__(self, errors: Sequence[InvalidField], detail: str | None = None) -> None:
        self.errors: list[InvalidField] = [
            {"loc": list(e["loc"]), "msg": str(e["msg"]), "type": str(e["type"])} for e in errors
        ]
        super().__init__(detail if detail is not None else summarize(self.errors))

    def extensions(self) -> dict[str, Any]:
        return {"errors": self.errors}


class TooManyRequests(DomainError):
    """429: try again after ``retry_after`` seconds (``Retry-After``)."""

    status = 429

    def __init__(self, detail: str, *, retry_after: int | None = None) -> None:
        super().__init__(detail, headers=_retry_after(retry_after))


class BadGateway(DomainError):
    """502: a process the API relays to (the viewer) answered badly or not at all."""

    status = 502


class Unavailable(DomainError):
    """503: a needed process or part is not there now; maybe ``Retry-After``."""

    status = 503

    def __init__(self, detail: str, *, retry_after: int | None = None) -> None:
        super().__init__(detail, headers=_retry_after(retry_after))


def _retry_after(seconds: int | None) -> dict[str, str] | None:
    return {"Retry-After": str(max(1, int(seconds)))} if seconds is not None else None


def unprocessable(*loc: str | int, msg: str, type_: str = "value_error") -> Invalid:
    """A 422 naming one invalid field: ``errors == [{"loc": [...], "msg": ..., "type": ...}]``."""
    return Invalid([{"loc": list(loc), "msg": msg, "type": type_}])


def summarize(errors: Sequence[InvalidField], shown: int = 3) -> str:
    """The ``detail`` line of a 422: how many fields, the first few with their message."""
    if not errors:
        return "invalid input"
    parts = [f"{'.'.join(str(p) for p in e['loc']) or 'input'}: {e['msg']}" for e in errors]
    n = len(parts)
    text = "; ".join(parts[:shown]) + (f"; and {n - shown} more" if n > shown else "")
    return f"{n} invalid field{'s' if n != 1 else ''}: {text}"


def problem(status: int, detail: str | None = None, **extensions: Any) -> dict[str, Any]:
    """The problem document of a status."""
    type_, title = problem_type(status)
    return {
        "type": type_,
        "title": title,
        "status": status,
        "detail": detail or title,
        **extensions,
    }


def problem_response(
    status: int,
    detail: str | None = None,
    *,
    headers: Mapping[str, str] | None = None,
    **extensions: Any,
) -> JSONResponse:
    return JSONResponse(
        problem(status, detail, **extensions),
        status_code=status,
        headers=dict(headers or {}),
        media_type=PROBLEM_MEDIA_TYPE,
    )


def domain_error_response(exc: DomainError) -> JSONResponse:
    return problem_response(exc.status, exc.detail, headers=exc.headers, **exc.extensions())


# -- OpenAPI ------------------------------------------------------------------------------

_PROBLEM_SCHEMA: dict[str, Any] = {
    "title": "Problem",
    "description": "RFC 9457 problem document (every 4xx and 5xx answer).",
    "type": "object",
    "properties": {
        "type": {"type": "string", "title": "Type"},
        "title": {"type": "string", "title": "Title"},
        "status": {"type": "integer", "title": "Status"},
        "detail": {"type": "string", "title": "Detail"},
    },
    "required": ["type", "title", "status", "detail"],
}
_INVALID_FIELD_SCHEMA: dict[str, Any] = {
    "title": "InvalidField",
    "type": "object",
    "properties": {
        "loc": {
            "type": "array",
            "title": "Location",
            "items": {"anyOf": [{"type": "string"}, {"type": "integer"}]},
        },
        "msg": {"type": "string", "title": "Message"},
        "type": {"type": "string", "title": "Error Type"},
    },
    "required": ["loc", "msg", "type"],
}
_VALIDATION_PROBLEM_SCHEMA: dict[str, Any] = {
    "title": "ValidationProblem",
    "description": "A 422 problem document: ``errors`` names every invalid field.",
    "type": "object",
    "properties": {
        **_PROBLEM_SCHEMA["properties"],
        "errors": {
            "type": "array",
            "title": "Errors",
            "items": {"$ref": "#/components/schemas/InvalidField"},
        },
    },
    "required": [*_PROBLEM_SCHEMA["required"], "errors"],
}


def _problem_content(ref: str) -> dict[str, Any]:
    return {PROBLEM_MEDIA_TYPE: {"schema": {"$ref": f"#/components/schemas/{ref}"}}}


def document_problems(schema: dict[str, Any]) -> dict[str, Any]:
    """Rewrite an OpenAPI schema so every error answer is documented as a problem document.

    FastAPI documents 422 as ``HTTPValidationError`` in ``application/json``; this puts
    ``ValidationProblem`` there instead, gives every other documented 4xx/5xx the
    ``Problem`` schema, and adds ``4XX`` and ``5XX`` (``Problem``) to each operation.
    """
    components = schema.setdefault("components", {}).setdefault("schemas", {})
    for name in ("HTTPValidationError", "ValidationError"):
        components.pop(name, None)
    components["Problem"] = copy.deepcopy(_PROBLEM_SCHEMA)
    components["InvalidField"] = copy.deepcopy(_INVALID_FIELD_SCHEMA)
    components["ValidationProblem"] = copy.deepcopy(_VALIDATION_PROBLEM_SCHEMA)
    for item in schema.get("paths", {}).values():
        for method, operation in item.items():
            if method not in ("get", "put", "post", "delete", "options", "head", "patch"):
                continue
            responses = operation.setdefault("responses", {})
            for code, response in responses.items():
                if code == "422":
                    response["content"] = _problem_content("ValidationProblem")
                elif code[:1] in ("4", "5"):
                    response["content"] = _problem_content("Problem")
            for code, what in (("4XX", "client"), ("5XX", "server")):
                responses.setdefault(
                    code,
                    {
                        "description": f"A {what} error: an RFC 9457 problem document",
                        "content": _problem_content("Problem"),
                    },
                )
    schema["components"]["schemas"] = dict(sorted(components.items()))
    return schema

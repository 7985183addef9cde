"""OpenAPI metadata shared by the routers: stable operation ids and the error answers.

- :func:`operation_id` names every operation after its route function in camelCase
  (``list_patients`` -> ``listPatients``): what a client generator turns into method
  names. FastAPI's default (``list_patients_api_patients_get``) changes with the path;
  this changes only when the function is renamed (a test fails on a duplicate).
- :func:`problems` documents the error statuses a route can give; ``backend.errors``
  gives each of them the problem-document schema (``Problem``, 422 ``ValidationProblem``)
  in ``application/problem+json``. The routes of immutable records that answer 304 to
  ``If-None-Match`` add ``backend.http_cache.NOT_MODIFIED``.
"""

from __future__ import annotations

import re
from typing import Any

from fastapi.routing import APIRoute

#: status -> what it means for any route (routes say more in their own descriptions)
DESCRIPTIONS: dict[int, str] = {
    401: "not logged in, or the token is invalid, expired or revoked",
    403: "logged in, but the role, the grants or the CSRF header do not allow this",
    404: "no such object, or one out of the user's reach (answered alike)",
    409: "the request does not fit the object's current state (archived, a duplicate code, "
    "a session not in a state that takes this)",
    422: "invalid input; `errors` names every invalid field",
    429: "too many requests; see Retry-After",
    503: "a needed part (the database, the queue, a worker) does not answer now; maybe Retry-After",
}


def operation_id(route: APIRoute) -> str:
    """``list_patients`` -> ``listPatients`` (the route function's name in camelCase)."""
    head, *rest = re.split(r"_+", route.name.strip("_"))
    return head.lower() + "".join(part[:1].upper() + part[1:] for part in rest)


def problems(*statuses: int) -> dict[int | str, dict[str, Any]]:
    """``responses=`` entries for the error statuses a route can give."""
    return {s: {"description": DESCRIPTIONS[s]} for s in statuses}


#: any logged-in route (the database may be down: 503)
LOGGED_IN = problems(401, 403, 503)
#: a logged-in route on one object named in the path
ONE_OBJECT = problems(401, 403, 404, 503)
#: a logged-in route that changes an object, which may not be in a state to take it
CHANGE = problems(401, 403, 404, 409, 503)

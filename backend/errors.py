"""The one error format for a 422 raised by a service: the same list FastAPI uses."""

from __future__ import annotations

from fastapi import HTTPException, status


def unprocessable(*loc: str | int, msg: str, type_: str = "value_error") -> HTTPException:
    """A 422 whose ``detail`` is ``[{"loc": [...], "msg": ..., "type": ...}]``."""
    return HTTPException(
        status.HTTP_422_UNPROCESSABLE_CONTENT, [{"loc": list(loc), "msg": msg, "type": type_}]
    )

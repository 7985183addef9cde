"""Authenticated proxy to a session process's viser server (page and websocket).

viser has no authentication and binds to a private address; the browser reaches it
only through ``/viser/{session_id}/`` on the API's origin, with a login.
"""

from __future__ import annotations

import asyncio
import contextlib

import httpx
import websockets
from fastapi import APIRouter, Request, WebSocket
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import RedirectResponse, Response
from starlette.websockets import WebSocketDisconnect

from backend.db import get_sessionmaker
from backend.deps import (
    authenticate_connection,
    connection_may_read_session,
    session_socket_target,
)
from backend.errors import BadGateway, NotAuthenticated, NotFound
from backend.sessions.models import RehabSession

router = APIRouter(prefix="/viser", tags=["viewer"], include_in_schema=False)
VISER_SUBPROTOCOL = "viser-v1.1.1"
_HOP_HEADERS = {"content-encoding", "content-length", "transfer-encoding", "connection"}


def _viewer_address(session_id: int) -> str | None:
    with get_sessionmaker()() as db:
        row = db.get(RehabSession, session_id)
        return row.viewer_address if row is not None else None


async def _address_or_raise(conn: Request, session_id: int) -> str:
    user = await run_in_threadpool(authenticate_connection, conn)
    if user is None:
        raise NotAuthenticated("not logged in")
    if not await run_in_threadpool(connection_may_read_session, user, session_id):
        raise NotFound(f"session {session_id} has no live view")
    address = await run_in_threadpool(_viewer_address, session_id)
    if address is None:
        raise NotFound(f"session {session_id} has no live view")
    return address


@router.get("/{session_id}")
async def viewer_root(session_id: int) -> RedirectResponse:
    return RedirectResponse(f"/viser/{session_id}/")


@router.get("/{session_id}/{path:path}")
async def viewer_page(session_id: int, path: str, request: Request) -> Response:
    """The viser client page and its files, fetched from the session process."""
    address = await _address_or_raise(request, session_id)
    url = f"http://{address}/{path}"
    try:
        async with httpx.AsyncClient(timeout=10.0) as client:
            upstream = await client.get(url, params=dict(request.query_params))
    except httpx.HTTPError as exc:
        raise BadGateway(f"viewer unreachable: {exc}") from exc
    headers = {k: v for k, v in upstream.headers.items() if k.lower() not in _HOP_HEADERS}
    headers["Cache-Control"] = "no-store"
    return Response(upstream.content, status_code=upstream.status_code, headers=headers)


@router.websocket("/{session_id}")
async def viewer_socket(websocket: WebSocket, session_id: int) -> None:
    """Pass the viser websocket through, after checking the login at the handshake."""
    address = await session_socket_target(websocket, session_id, _viewer_address, "no live view")
    if address is None:
        return
    await pass_through(websocket, address)


async def pass_through(websocket: WebSocket, address: str) -> None:
    """Connect to the viser server at ``address``, accept ``websocket`` and pass messages
    both ways until either side closes (the check at the handshake is the caller's)."""
    try:
        upstream = await websockets.connect(
            f"ws://{address}/",
            subprotocols=[websockets.Subprotocol(VISER_SUBPROTOCOL)],
            max_size=None,
            compression=None,
            open_timeout=10,
        )
    except (OSError, websockets.WebSocketException):
        await websocket.close(code=1011, reason="viewer unreachable")
        return
    await websocket.accept(subprotocol=VISER_SUBPROTOCOL)

    async def to_upstream() -> None:
        while True:
            msg = await websocket.receive()
            if msg["type"] == "websocket.disconnect":
                return
            if msg.get("bytes") is not None:
                await upstream.send(msg["bytes"])
            elif msg.get("text") is not None:
                await upstream.send(msg["text"])

    async def to_client() -> None:
        async for data in upstream:
            if isinstance(data, bytes):
                await websocket.send_bytes(data)
            else:
                await websocket.send_text(data)

    tasks = [asyncio.create_task(to_upstream()), asyncio.create_task(to_client())]
    try:
        await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
    finally:
        for t in tasks:
            t.cancel()
        with contextlib.suppress(Exception):
            await upstream.close()
        with contextlib.suppress(RuntimeError, WebSocketDisconnect):
            await websocket.close()

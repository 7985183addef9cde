"""The live telemetry socket of a session: the handshake check and the pump.

``serve`` checks the login at the handshake (4401 / 4404, see
``backend.deps.session_socket_target``), then relays: a pump task follows the
session's status in the database and, while it runs, its telemetry frames from the
bus; the socket sends the newest status and the newest frame, at most 25 messages a
second (older frames are dropped, latest wins per client).
"""

from __future__ import annotations

import asyncio
import contextlib
import json
from typing import Any

from fastapi import WebSocket, WebSocketDisconnect
from fastapi.concurrency import run_in_threadpool

from backend.config import get_settings
from backend.db import get_sessionmaker
from backend.deps import session_socket_target
from backend.sessions.lifecycle import ACTIVE_STATUSES
from backend.sessions.models import RehabSession
from backend.worker import bus

#: at most this many messages per second per client
MAX_RATE_HZ = 25


def _load(session_id: int) -> dict[str, Any] | None:
    with get_sessionmaker()() as db:
        row = db.get(RehabSession, session_id)
        if row is None:
            return None
        return {
            "status": row.status,
            "trials_done": row.trials_done,
            "control_address": row.control_address,
            "control_secret": row.control_secret,
        }


async def _pump(session_id: int, latest: dict[str, Any], fresh: asyncio.Event) -> None:
    """Put the newest status and frame in ``latest`` (and set ``fresh``) until the end."""
    settings = get_settings()
    while True:
        info = await run_in_threadpool(_load, session_id)
        if info is None:
            return
        latest["status"] = {
            "type": "status",
            "status": info["status"],
            "trials_done": info["trials_done"],
        }
        fresh.set()
        if info["status"] not in ACTIVE_STATUSES:
            return
        if info["status"] != "queued" and (info["control_address"] or settings.redis_url):
            async for frame in bus.telemetry(
                session_id=session_id,
                control_address=info["control_address"],
                redis_url=settings.redis_url,
                secret=info["control_secret"],
            ):
                if frame.get("type") == "idle":
                    break
                latest["frame"] = frame
                fresh.set()
        await asyncio.sleep(1.0)


async def serve(websocket: WebSocket, session_id: int) -> None:
    """Check the handshake, accept, and relay the pump's messages until either side ends."""
    info = await session_socket_target(websocket, session_id, _load, "session not found")
    if info is None:
        return
    await websocket.accept()
    latest: dict[str, Any] = {}
    fresh = asyncio.Event()
    pump_task = asyncio.create_task(_pump(session_id, latest, fresh))
    try:
        while True:
            try:
                await asyncio.wait_for(fresh.wait(), timeout=5.0)
            except TimeoutError:
                if pump_task.done():
                    break
                continue
            fresh.clear()
            for key in ("status", "frame"):
                msg = latest.pop(key, None)
                if msg is not None:
                    await websocket.send_text(json.dumps(msg))
            if pump_task.done() and not latest:
                break
            await asyncio.sleep(1 / MAX_RATE_HZ)
    except (WebSocketDisconnect, RuntimeError):
        pass
    finally:
        pump_task.cancel()
        with contextlib.suppress(asyncio.CancelledError, Exception):
            await pump_task
        with contextlib.suppress(RuntimeError):
            await websocket.close()

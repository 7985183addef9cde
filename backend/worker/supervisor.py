"""Runs one session in a child process and watches it.

The process is started with the ``spawn`` method so that MuJoCo, viser and the
database engine start clean in it. If it dies without finishing the session
(killed, crashed), the session is marked ``interrupted``; its committed trials
stay, and ``resume`` continues from the next trial.
"""

from __future__ import annotations

import logging
import multiprocessing as mp

from backend.config import get_settings
from backend.db import get_sessionmaker
from backend.worker import lease

log = logging.getLogger(__name__)


def supervise(session_id: int) -> None:
    settings = get_settings()
    worker_id = settings.worker_id
    with get_sessionmaker()() as db:
        if not lease.claim(
            db=db, session_id=session_id, worker_id=worker_id, lease_s=settings.lease_s
        ):
            log.info("session %s is not queued; nothing to do", session_id)
            return
    from backend.worker.session_process import main as session_main

    ctx = mp.get_context("spawn")
    proc = ctx.Process(
        target=session_main, args=(session_id, worker_id), name=f"session-{session_id}"
    )
    proc.start()
    proc.join()
    if proc.exitcode != 0:
        with get_sessionmaker()() as db:
            lease.mark_interrupted(
                db=db,
                session_id=session_id,
                reason=f"session process exited with code {proc.exitcode}",
            )

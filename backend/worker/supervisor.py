"""Runs one session in a child process and watches it.

The process is started with the ``spawn`` method so that MuJoCo, viser and the
database engine start clean in it. If it dies without finishing the session
(killed, crashed), the session is marked ``interrupted``; its committed trials
stay, and ``resume`` continues from the next trial.
"""

from __future__ import annotations

import logging
import multiprocessing as mp
import time
from multiprocessing.process import BaseProcess

from backend.config import get_settings
from backend.db import get_sessionmaker
from backend.worker import lease

log = logging.getLogger(__name__)
GRACE_S = 20.0  # a process whose lease is gone gets this long to exit by itself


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
    _watch(proc, session_id=session_id, worker_id=worker_id, lease_s=settings.lease_s)
    if proc.exitcode != 0:
        with get_sessionmaker()() as db:
            lease.mark_interrupted(
                db=db,
                session_id=session_id,
                reason=f"session process exited with code {proc.exitcode}",
            )


def _watch(proc: BaseProcess, *, session_id: int, worker_id: str, lease_s: float) -> None:
    """Wait for the session process, holding the lease for it meanwhile.

    The lease is renewed here as well as in the session process, so that a slow
    start (imports, model build on a loaded machine) cannot let it lapse. When the
    session is no longer ours (it ended, or the reaper took it), the process gets a
    grace period to finish by itself before it is terminated.
    """
    lost_at: float | None = None
    while True:
        proc.join(timeout=1.0)
        if proc.exitcode is not None:
            return
        if lost_at is None:
            try:
                with get_sessionmaker()() as db:
                    ours = lease.renew(
                        db=db, session_id=session_id, worker_id=worker_id, lease_s=lease_s
                    )
            except Exception:  # a database hiccup: try again next second
                log.exception("lease renewal failed for session %s", session_id)
                continue
            if not ours:
                lost_at = time.monotonic()
        elif time.monotonic() - lost_at > GRACE_S:
            log.warning("session %s: process still alive after losing its lease", session_id)
            proc.terminate()
            proc.join(timeout=10.0)
            if proc.exitcode is None:
                proc.kill()
                proc.join()
            return

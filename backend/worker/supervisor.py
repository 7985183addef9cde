"""Runs one session in a child process and watches it.

The process is started with the ``spawn`` method so that MuJoCo, viser and the
database engine start clean in it. If it dies without finishing the session
(killed, crashed), the session is marked ``interrupted``; its committed trials
stay, and ``resume`` continues from the next trial.

The supervisor holds one end of a pipe to each session process. The process
watches the other end: when the worker dies (the kernel closes the pipe) or shuts
down (:func:`shutdown_all` sends the cause), the process makes a protective stop,
ends the session ``interrupted`` with the cause and exits. Motion and stimulation
never outlive the worker that supervises them.
"""

from __future__ import annotations

import logging
import multiprocessing as mp
import threading
import time
from multiprocessing.connection import Connection
from multiprocessing.process import BaseProcess

from backend.config import get_settings
from backend.db import get_sessionmaker
from backend.worker import lease

log = logging.getLogger(__name__)
GRACE_S = 20.0  # a process whose lease is gone gets this long to exit by itself
SHUTDOWN_WAIT_S = 8.0  # how long a shutdown waits for its sessions to commit and exit

#: the session processes this worker supervises: session id -> (process, its pipe)
_children: dict[int, tuple[BaseProcess, Connection]] = {}
_children_lock = threading.Lock()
_shutting_down = threading.Event()


def running_sessions() -> int:
    """How many session processes this worker supervises now."""
    with _children_lock:
        return len(_children)


def shutdown_all(cause: str = "server shutdown") -> list[int]:
    """Protective-stop every session under this worker (held ones too) and wait for them.

    Each process is told the cause over its pipe; it zeroes every command, commits
    what it has, ends its session ``interrupted`` with the cause and exits. Returns
    the sessions it stopped. Called from the worker's signal handler, before the
    queue's own graceful stop waits for its tasks.
    """
    _shutting_down.set()
    with _children_lock:
        children = dict(_children)
    for sid, (_proc, conn) in children.items():
        try:
            conn.send(("shutdown", cause))
        except (OSError, ValueError):  # already gone
            log.info("session %s: pipe closed before shutdown", sid)
    deadline = time.monotonic() + SHUTDOWN_WAIT_S
    for sid, (proc, _conn) in children.items():
        proc.join(timeout=max(0.0, deadline - time.monotonic()))
        if proc.exitcode is None:
            log.warning("session %s: still alive after shutdown; terminating", sid)
            _end(proc, wait_s=2.0)
    return list(children)


def _end(proc: BaseProcess, *, wait_s: float) -> None:
    """SIGTERM, then SIGKILL if it is still there after ``wait_s``."""
    proc.terminate()
    proc.join(timeout=wait_s)
    if proc.exitcode is None:
        proc.kill()
        proc.join()


def supervise(session_id: int) -> None:
    settings = get_settings()
    worker_id = settings.worker_id
    if _shutting_down.is_set():
        log.info("session %s: worker shutting down; left queued", session_id)
        return
    with get_sessionmaker()() as db:
        if not lease.claim(
            db=db, session_id=session_id, worker_id=worker_id, lease_s=settings.lease_s
        ):
            log.info("session %s is not queued; nothing to do", session_id)
            return
    from backend.worker.session_process import main as session_main

    ctx = mp.get_context("spawn")
    ours, theirs = ctx.Pipe(duplex=True)
    proc = ctx.Process(
        target=session_main,
        args=(session_id, worker_id, theirs),
        name=f"session-{session_id}",
    )
    with _children_lock:
        proc.start()
        _children[session_id] = (proc, ours)
    theirs.close()  # the child holds the only other end: EOF there means we are gone
    try:
        _watch(proc, session_id=session_id, worker_id=worker_id, lease_s=settings.lease_s)
    finally:
        with _children_lock:
            _children.pop(session_id, None)
        ours.close()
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
            _end(proc, wait_s=10.0)
            return

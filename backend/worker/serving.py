"""Process supervision for ``rehab serve`` and ``rehab worker``: shutdown that stops sessions.

- ``rehab worker``: on SIGTERM or SIGINT the worker first protective-stops every
  session under it (:func:`backend.worker.supervisor.shutdown_all`: each ends
  ``interrupted``, cause "server shutdown"), then lets the queue's own stop run.
- ``rehab serve``: the API in this process, the worker and the control gateway
  (``backend.sessions.gateway``) children. A signal goes to the worker at once (its
  sessions stop while the API drains), the API stops without re-raising the signal
  (uvicorn does, which used to skip the worker's stop), and a child that dies is
  restarted with back-off. The gateway gets the signal beside the worker: every
  session under the server is being protective-stopped by then.
"""

from __future__ import annotations

import contextlib
import logging
import signal
import subprocess
import threading
import time
from collections.abc import Callable, Iterator
from types import FrameType
from typing import Any

import uvicorn

log = logging.getLogger(__name__)

SIGNALS = (signal.SIGTERM, signal.SIGINT)
#: waits between restarts of a worker that keeps dying, s
RESTART_BACKOFF_S = (1.0, 2.0, 4.0, 8.0, 16.0, 30.0)
WORKER_STOP_WAIT_S = 15.0


def stop_sessions_first(consumer: Any) -> None:
    """Make the Huey ``consumer`` stop this worker's sessions before its own shutdown."""
    from backend.worker.supervisor import shutdown_all

    install = consumer._set_signal_handlers

    def install_both() -> None:
        install()
        for signum in SIGNALS:
            queue_handler = signal.getsignal(signum)

            def handler(sig: int, frame: FrameType | None, _queue: Any = queue_handler) -> None:
                stopped = shutdown_all("server shutdown")
                log.warning("signal %s: %d session(s) stopped", sig, len(stopped))
                if callable(_queue):
                    _queue(sig, frame)

            signal.signal(signum, handler)

    consumer._set_signal_handlers = install_both


class Child:
    """A child of ``rehab serve`` (the worker, the control gateway), restarted with
    back-off when it dies."""

    def __init__(self, argv: list[str], env: dict[str, str], name: str = "worker") -> None:
        self.argv, self.env, self.name = argv, env, name
        self.proc: subprocess.Popen[bytes] | None = None
        self.restarts = 0
        self._stopping = threading.Event()
        self._thread = threading.Thread(target=self._watch, name=f"{name}-watch", daemon=True)

    def start(self) -> None:
        self.proc = subprocess.Popen(self.argv, env=self.env)
        self._thread.start()

    def _watch(self) -> None:
        failures = 0
        while not self._stopping.wait(0.5):
            proc = self.proc
            if proc is None or proc.poll() is None:
                continue
            if self._stopping.is_set():
                return
            wait = RESTART_BACKOFF_S[min(failures, len(RESTART_BACKOFF_S) - 1)]
            log.error(
                "%s exited with code %s; restarting in %.0f s", self.name, proc.returncode, wait
            )
            if self._stopping.wait(wait):
                return
            failures += 1
            self.restarts += 1
            self.proc = subprocess.Popen(self.argv, env=self.env)

    def signal_stop(self) -> None:
        """Tell the child to stop (the worker: its sessions first) and exit; does not wait."""
        if self._stopping.is_set():
            return
        self._stopping.set()
        proc = self.proc
        if proc is not None and proc.poll() is None:
            proc.send_signal(signal.SIGTERM)

    def stop(self) -> None:
        """Stop the child and wait for it (the worker's sessions commit and end first)."""
        self.signal_stop()
        proc = self.proc
        if proc is None:
            return
        try:
            proc.wait(WORKER_STOP_WAIT_S)
        except subprocess.TimeoutExpired:
            log.error("%s did not stop in %.0f s; killing it", self.name, WORKER_STOP_WAIT_S)
            proc.kill()
            proc.wait()


class ApiServer(uvicorn.Server):
    """uvicorn's server that tells ``on_signal`` at once and does not re-raise the signal."""

    def __init__(self, config: uvicorn.Config, on_signal: Callable[[], None]) -> None:
        super().__init__(config)
        self._on_signal = on_signal

    def handle_exit(self, sig: int, frame: FrameType | None) -> None:
        self._on_signal()
        super().handle_exit(sig, frame)

    @contextlib.contextmanager
    def capture_signals(self) -> Iterator[None]:
        if threading.current_thread() is not threading.main_thread():
            yield
            return
        original = {sig: signal.signal(sig, self.handle_exit) for sig in SIGNALS}
        try:
            yield
        finally:
            for sig, handler in original.items():
                signal.signal(sig, handler)


def serve(
    app: Any, *, host: str, port: int, worker: Child | None, gateway: Child | None = None
) -> None:
    """Run the API until a signal; the worker and the control gateway get it first and
    are waited for last."""
    config = uvicorn.Config(
        app,
        host=host,
        port=port,
        ws="websockets-sansio",
        ws_per_message_deflate=False,
        log_level="info",
        log_config=None,  # keep the JSON logging of backend.observability
        # live sockets of held sessions must not keep a stopping server up
        timeout_graceful_shutdown=3,
    )
    children = [c for c in (worker, gateway) if c is not None]

    def on_signal() -> None:
        for child in children:
            child.signal_stop()

    server = ApiServer(config, on_signal=on_signal)
    started = time.monotonic()
    try:
        server.run()
    finally:
        for child in children:
            child.stop()
        log.info("rehab serve stopped after %.0f s", time.monotonic() - started)

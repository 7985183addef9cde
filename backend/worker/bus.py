"""Control and telemetry between the API and session processes.

Two transports with one interface:

- embedded (no ``REHAB_REDIS_URL``): each session process listens on a private TCP
  address (``rehab_session.control_address``) speaking line-delimited JSON;
- scaled: Redis Streams. Control commands go to ``rehab:session:{id}:control`` and are
  acknowledged on a per-request reply list; telemetry frames are ``XADD``-ed to
  ``rehab:session:{id}:telemetry`` with ``MAXLEN ~ 200``. The session's TCP endpoint
  listens here too: a command that Redis refuses (Redis down) goes to it directly, so an
  e-stop still arrives; the ack's ``via`` says which way it went.

Telemetry is latest-frame-wins: a reader that falls behind skips to the newest
frame, so a slow browser never slows the simulation.

Every message to a session process is authenticated: an HMAC-SHA256 over the
operation, the session, the command, the user, a timestamp and a nonce, keyed with
the session's own secret (``rehab_session.control_secret``, made by the session
process when it starts). A message without a valid MAC, older than
:data:`MAX_AGE_S` or replayed is refused, so no other local process can send
``estop``, ``reset`` or ``resume``, or subscribe to the telemetry.
"""

from __future__ import annotations

import asyncio
import contextlib
import hashlib
import hmac
import json
import logging
import secrets
import socket
import socketserver
import threading
import time
from collections import OrderedDict
from collections.abc import AsyncIterator, Callable
from typing import Any, cast

import redis
import redis.asyncio as aioredis

from backend.observability import current_request_id, request_context

log = logging.getLogger("rehab.bus")

Ack = dict[str, Any]
#: (command, the user who sent it) -> ack
ControlHandler = Callable[[str, int | None], Ack]
#: a signed message older (or newer) than this is refused, s
MAX_AGE_S = 30.0


def new_secret() -> str:
    """A session's control secret (256 bits, hex)."""
    return secrets.token_hex(32)


def _mac(*parts: object, secret: str) -> str:
    """HMAC-SHA256 of ``op|session|command|user|ts|nonce`` under the session's secret."""
    text = "|".join(str(p) for p in parts)
    return hmac.new(bytes.fromhex(secret), text.encode(), hashlib.sha256).hexdigest()


def sign(
    secret: str, *, op: str, session_id: int, command: str = "", user_id: int | None = None
) -> dict[str, str]:
    """The authentication fields of a message to session ``session_id``."""
    user = "" if user_id is None else str(int(user_id))
    ts, nonce = repr(time.time()), secrets.token_hex(8)
    return {
        "user": user,
        "ts": ts,
        "nonce": nonce,
        "mac": _mac(op, session_id, command, user, ts, nonce, secret=secret),
    }


class _Verifier:
    """Checks a message's MAC, its age and that its nonce was not seen before."""

    def __init__(self, session_id: int, secret: str) -> None:
        self.session_id, self.secret = session_id, secret
        self._seen: OrderedDict[str, float] = OrderedDict()
        self._lock = threading.Lock()

    def check(self, op: str, command: str, fields: dict[str, Any]) -> tuple[bool, int | None]:
        """(authentic, user id)."""
        try:
            user, ts, nonce, mac = (str(fields[k]) for k in ("user", "ts", "nonce", "mac"))
            age = abs(time.time() - float(ts))
        except (KeyError, ValueError, TypeError):
            return False, None
        want = _mac(op, self.session_id, command, user, ts, nonce, secret=self.secret)
        if not hmac.compare_digest(want, mac) or age > MAX_AGE_S:
            return False, None
        with self._lock:
            if nonce in self._seen:
                return False, None
            self._seen[nonce] = time.monotonic()
            while len(self._seen) > 10000:
                self._seen.popitem(last=False)
        return True, int(user) if user else None


REFUSED: Ack = {"ok": False, "error": "not authenticated: a signed command is required"}


class BusError(RuntimeError):
    """The session process could not be reached or did not answer in time."""


def _control_key(session_id: int) -> str:
    return f"rehab:session:{session_id}:control"


def _telemetry_key(session_id: int) -> str:
    return f"rehab:session:{session_id}:telemetry"


# --------------------------------------------------------------------------- session side


class SessionEndpoint:
    """The session process's end of the bus."""

    def __init__(self, session_id: int, redis_url: str | None, host: str, secret: str) -> None:
        self.session_id = session_id
        self._verify = _Verifier(session_id, secret)
        self._redis_url = redis_url
        self._host = host
        self._latest: dict[str, Any] | None = None
        self._seq = 0
        self._cond = threading.Condition()
        self._closed = threading.Event()
        self._server: socketserver.ThreadingTCPServer | None = None
        self._redis: redis.Redis | None = None
        self._probe: redis.Redis | None = None  # the guard's own short-timeout client
        self._threads: list[threading.Thread] = []
        self._inflight = 0  # control commands being handled; close() waits for their acks

    def start(self, on_control: ControlHandler) -> str | None:
        """Start listening; returns the TCP address.

        The authenticated TCP endpoint listens in both modes: in scaled mode commands
        normally come through Redis, and the endpoint is the e-stop's way in when Redis
        is down.
        """
        address = self._start_tcp(on_control)
        if self._redis_url:
            self._redis = redis.Redis.from_url(self._redis_url)
            with contextlib.suppress(redis.RedisError):
                self._redis.delete(_control_key(self.session_id))
            t = threading.Thread(target=self._redis_control_loop, args=(on_control,), daemon=True)
            t.start()
            self._threads.append(t)
        return address

    def _start_tcp(self, on_control: ControlHandler) -> str:
        endpoint = self

        class Handler(socketserver.StreamRequestHandler):
            def handle(self) -> None:
                line = self.rfile.readline(65536)
                try:
                    msg = json.loads(line)
                except ValueError:
                    return
                if not isinstance(msg, dict):
                    return
                op, command = str(msg.get("op", "")), str(msg.get("command", ""))
                ok, user = endpoint._verify.check(op, command, msg)
                if not ok:
                    self.wfile.write(json.dumps(REFUSED).encode() + b"\n")
                    self.wfile.flush()
                    return
                if op == "control":
                    endpoint._begin_command()
                    try:
                        with request_context(str(msg.get("request_id") or "") or None):
                            ack = on_control(command, user)
                        self.wfile.write(json.dumps(ack).encode() + b"\n")
                        self.wfile.flush()
                    finally:
                        endpoint._end_command()
                elif op == "subscribe":
                    endpoint._serve_subscriber(self.wfile)

        class Server(socketserver.ThreadingTCPServer):
            daemon_threads = True
            allow_reuse_address = True

        self._server = Server((self._host, 0), Handler)
        t = threading.Thread(target=self._server.serve_forever, daemon=True)
        t.start()
        self._threads.append(t)
        port = int(self._server.server_address[1])
        return f"{self._host}:{port}"

    def alive(self) -> bool:
        """Whether commands can reach this session now: Redis answers (scaled) or the
        endpoint is listening (embedded)."""
        if self._closed.is_set():
            return False
        if self._redis_url:
            if self._probe is None:
                self._probe = redis.Redis.from_url(
                    self._redis_url, socket_timeout=0.2, socket_connect_timeout=0.2
                )
            try:
                return bool(self._probe.ping())
            except (redis.RedisError, OSError):
                return False
        return bool(self._threads) and self._threads[0].is_alive()

    def _serve_subscriber(self, wfile: Any) -> None:
        seen = -1
        while not self._closed.is_set():
            with self._cond:
                if self._seq == seen and not self._closed.is_set():
                    self._cond.wait(1.0)
                frame, seen_now = self._latest, self._seq
            if frame is None or seen_now == seen:
                continue
            seen = seen_now
            try:
                wfile.write(json.dumps(frame).encode() + b"\n")
                wfile.flush()
            except OSError:
                return

    def _redis_control_loop(self, on_control: ControlHandler) -> None:
        assert self._redis is not None
        last = "0-0"
        key = _control_key(self.session_id)
        while not self._closed.is_set():
            try:
                resp = self._redis.xread({key: last}, block=500, count=10)
            except redis.RedisError:
                if self._closed.wait(0.5):
                    return
                continue
            except ValueError:  # the client was closed under us while shutting down
                return
            streams: list[Any] = list(resp or [])  # type: ignore[arg-type]
            for _stream, entries in streams:
                for entry_id, fields in entries:
                    last = entry_id.decode() if isinstance(entry_id, bytes) else entry_id
                    text = {k.decode(): v.decode() for k, v in fields.items()}
                    command = text.get("command", "")
                    reply_to = text.get("reply_to", "")
                    ok, user = self._verify.check("control", command, text)
                    self._begin_command()
                    try:
                        with request_context(text.get("request_id") or None):
                            ack = on_control(command, user) if ok else REFUSED
                        if reply_to:
                            pipe = self._redis.pipeline()
                            pipe.rpush(reply_to, json.dumps(ack))
                            pipe.expire(reply_to, 30)
                            pipe.execute()
                    finally:
                        self._end_command()

    def _begin_command(self) -> None:
        with self._cond:
            self._inflight += 1

    def _end_command(self) -> None:
        with self._cond:
            self._inflight -= 1
            self._cond.notify_all()

    def publish(self, frame: dict[str, Any]) -> None:
        """Offer a telemetry frame; readers get the newest one."""
        if self._redis is not None:
            with contextlib.suppress(redis.RedisError):
                self._redis.xadd(
                    _telemetry_key(self.session_id),
                    {"frame": json.dumps(frame)},
                    maxlen=200,
                    approximate=True,
                )
            return
        with self._cond:
            self._latest = frame
            self._seq += 1
            self._cond.notify_all()

    def close(self, ack_timeout_s: float = 5.0) -> None:
        """Stop listening, after the acks of commands in flight have been sent."""
        with self._cond:
            self._cond.wait_for(lambda: self._inflight == 0, ack_timeout_s)
        self._closed.set()
        with self._cond:
            self._cond.notify_all()
        if self._server is not None:
            self._server.shutdown()
            self._server.server_close()
        for t in self._threads:
            if t is not threading.current_thread():
                t.join(timeout=2.0)
        if self._redis is not None:
            with contextlib.suppress(redis.RedisError):
                self._redis.expire(_telemetry_key(self.session_id), 60)
            self._redis.close()
        if self._probe is not None:
            self._probe.close()


# --------------------------------------------------------------------------- API side


def send_control(
    *,
    session_id: int,
    control_address: str | None,
    redis_url: str | None,
    command: str,
    secret: str | None,
    user_id: int | None = None,
    timeout_s: float = 5.0,
    request_id: str | None = None,
    direct: bool = False,
) -> Ack:
    """Deliver a signed control command to a running session process; wait for its ack.

    ``request_id`` (default: the API request this runs for) goes along, unsigned: a
    correlation id for the process's log lines and events, not an authority. ``direct``
    (scaled mode) tries the session's authenticated endpoint before Redis.
    """
    if not secret:
        raise BusError("the session process has not published its control secret yet")
    auth = sign(secret, op="control", session_id=session_id, command=command, user_id=user_id)
    rid = request_id or current_request_id()
    if rid:
        auth = {**auth, "request_id": rid}
    if redis_url and direct and control_address:
        # the e-stop: straight to the session's endpoint (two process hops fewer than
        # through Redis); Redis if the endpoint cannot be reached
        try:
            return _send_tcp(control_address, command, auth, timeout_s)
        except _Unreachable as exc:
            log.warning(
                "session %s: endpoint unreachable (%s); %s through Redis", session_id, exc, command
            )
            return _send_redis(redis_url, session_id, command, auth, timeout_s)
    if redis_url:
        try:
            return _send_redis(redis_url, session_id, command, auth, timeout_s)
        except _NotDelivered as exc:
            if not control_address:
                raise BusError(f"redis: {exc}; and the session has no endpoint address") from exc
            log.warning(
                "session %s: redis down (%s); %s through its endpoint", session_id, exc, command
            )
            ack = _send_tcp(control_address, command, auth, timeout_s)
            ack["via"] = "endpoint"
            return ack
    if not control_address:
        raise BusError("the session process has no control address yet")
    return _send_tcp(control_address, command, auth, timeout_s)


class _NotDelivered(BusError):
    """Redis refused the command: it never reached the session (safe to send otherwise)."""


class _Unreachable(BusError):
    """The endpoint could not be connected to: the command never left (safe to resend)."""


def _send_redis(
    redis_url: str, session_id: int, command: str, auth: dict[str, str], timeout_s: float
) -> Ack:
    client = redis.Redis.from_url(redis_url, socket_connect_timeout=0.5)
    try:
        reply_to = f"rehab:reply:{secrets.token_hex(8)}"
        try:
            client.xadd(
                _control_key(session_id),
                cast(Any, {"command": command, "reply_to": reply_to, **auth}),
                maxlen=1000,
                approximate=True,
            )
        except (redis.RedisError, OSError) as exc:
            raise _NotDelivered(str(exc)) from exc
        try:
            got = client.blpop([reply_to], timeout=timeout_s)
        except redis.RedisError as exc:
            raise BusError(f"redis: {exc}") from exc
    finally:
        client.close()
    if got is None:
        raise BusError("the session process did not acknowledge in time")
    ack = dict(json.loads(got[1]))
    ack["via"] = "redis"
    return ack


def _send_tcp(control_address: str, command: str, auth: dict[str, str], timeout_s: float) -> Ack:
    host, _, port = control_address.rpartition(":")
    try:
        sock = socket.create_connection((host, int(port)), timeout=min(timeout_s, 1.0))
    except OSError as exc:
        raise _Unreachable(f"session process unreachable: {exc}") from exc
    try:
        with sock:
            sock.settimeout(timeout_s)
            sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            message = {"op": "control", "command": command, **auth}
            sock.sendall(json.dumps(message).encode() + b"\n")
            data = sock.makefile("rb").readline(65536)
    except OSError as exc:
        raise BusError(f"session process unreachable: {exc}") from exc
    if not data:
        raise BusError("the session process closed the connection")
    ack = dict(json.loads(data))
    ack.setdefault("via", "endpoint")
    return ack


async def telemetry(
    *,
    session_id: int,
    control_address: str | None,
    redis_url: str | None,
    secret: str | None = None,
) -> AsyncIterator[dict[str, Any]]:
    """Yield the newest telemetry frames of a session until its process goes away."""
    if redis_url:
        client = aioredis.Redis.from_url(redis_url)
        key = _telemetry_key(session_id)
        last = "$"
        try:
            while True:
                resp: Any = await client.xread({key: last}, block=1000)
                if not resp:
                    yield {"type": "idle"}
                    continue
                entries = next(iter(resp))[1]
                entry_id, fields = entries[-1]  # latest wins
                last = entry_id.decode() if isinstance(entry_id, bytes) else entry_id
                yield dict(json.loads(fields[b"frame"]))
        finally:
            await client.aclose()
        return
    if not control_address or not secret:
        return
    host, _, port = control_address.rpartition(":")
    try:
        reader, writer = await asyncio.open_connection(host, int(port), limit=1 << 20)
    except OSError:
        return
    try:
        subscribe = {"op": "subscribe", **sign(secret, op="subscribe", session_id=session_id)}
        writer.write(json.dumps(subscribe).encode() + b"\n")
        await writer.drain()
        while True:
            line = await reader.readline()
            if not line:
                return
            yield dict(json.loads(line))
    finally:
        writer.close()
        with contextlib.suppress(OSError):
            await writer.wait_closed()

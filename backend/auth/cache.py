"""A bounded, short-lived in-process cache of token lookups.

Every request used to pay a database lookup of its token (and of its user). The cache
keeps, per token hash, detached copies of the user and token rows for ``ttl_s`` seconds
(default 10 s, at most ``size`` entries, least recently used first out).

Revocation: ``revoke`` (logout) and ``revoke_user`` (account changed or deactivated)
drop entries in this process at once and, in scaled mode, publish the hash on the Redis
channel ``rehab:auth:revoked`` that every API process listens to. If that message is
lost (Redis down), an entry lives at most ``ttl_s`` more seconds: that is the bound on
a revoked token's use, stated in the README.

A hit costs no query: the copies are attached to the request's database session with
``Session.merge(load=False)``.
"""

from __future__ import annotations

import contextlib
import hashlib
import hmac
import logging
import socket
import threading
import time
from collections import OrderedDict
from dataclasses import dataclass
from typing import Any

import redis
from sqlalchemy import inspect
from sqlalchemy.orm import Mapper, make_transient_to_detached

from backend.auth.models import AuthToken, User
from backend.db import utcnow

log = logging.getLogger("rehab.auth")

CHANNEL = "rehab:auth:revoked"


def _snapshot(row: User | AuthToken) -> User | AuthToken:
    """A detached copy holding the row's column values (no session, no lazy loads)."""
    mapper: Mapper[Any] = inspect(type(row))
    copy = type(row)(**{attr.key: getattr(row, attr.key) for attr in mapper.column_attrs})
    make_transient_to_detached(copy)
    return copy


@dataclass(frozen=True)
class CachedLogin:
    """A token that resolved: copies of its user and token rows, and when."""

    user: User
    token: AuthToken
    at: float

    @property
    def user_id(self) -> int:
        return int(self.user.id)


class TokenCache:
    def __init__(self, ttl_s: float = 10.0, size: int = 4096) -> None:
        self.ttl_s = ttl_s
        self.size = size
        self._entries: OrderedDict[str, CachedLogin] = OrderedDict()
        self._lock = threading.Lock()
        self.hits = 0
        self.misses = 0

    def get(self, token_hash: str) -> CachedLogin | None:
        now = time.monotonic()
        with self._lock:
            entry = self._entries.get(token_hash)
            if entry is None or now - entry.at > self.ttl_s or entry.token.expires_at <= utcnow():
                if entry is not None:
                    del self._entries[token_hash]
                self.misses += 1
                return None
            self._entries.move_to_end(token_hash)
            self.hits += 1
            return entry

    def put(self, token_hash: str, user: User, token: AuthToken) -> CachedLogin:
        entry = CachedLogin(
            user=_snapshot(user),  # type: ignore[arg-type]
            token=_snapshot(token),  # type: ignore[arg-type]
            at=time.monotonic(),
        )
        with self._lock:
            self._entries[token_hash] = entry
            self._entries.move_to_end(token_hash)
            while len(self._entries) > self.size:
                self._entries.popitem(last=False)
        return entry

    def drop(self, token_hash: str) -> None:
        with self._lock:
            self._entries.pop(token_hash, None)

    def drop_user(self, user_id: int) -> None:
        with self._lock:
            for key in [k for k, e in self._entries.items() if e.user_id == user_id]:
                del self._entries[key]

    def clear(self) -> None:
        with self._lock:
            self._entries.clear()

    def __len__(self) -> int:
        return len(self._entries)


cache = TokenCache()


def _redis_url() -> str | None:
    from backend.config import get_settings

    return get_settings().redis_url


def _publish(message: str) -> None:
    url = _redis_url()
    if not url:
        _tell_gateway(message)
        return
    client = redis.Redis.from_url(url, socket_timeout=0.5, socket_connect_timeout=0.5)
    try:
        client.publish(CHANNEL, message)
    except (redis.RedisError, OSError) as exc:
        log.warning("revocation not published (entries expire within %.0f s): %s", cache.ttl_s, exc)
    finally:
        client.close()


def _signed(message: str, key: str) -> bytes:
    mac = hmac.new(key.encode(), message.encode(), hashlib.sha256).hexdigest()
    return f"{mac} {message}".encode()


def _verified(datagram: bytes, key: str) -> str | None:
    mac, _, message = datagram.decode(errors="replace").partition(" ")
    want = hmac.new(key.encode(), message.encode(), hashlib.sha256).hexdigest()
    return message if hmac.compare_digest(want, mac) else None


def _tell_gateway(message: str) -> None:
    """Embedded mode: the control gateway on this machine hears of it by a datagram (see
    :class:`LocalRevocationListener`); lost, its entry lives at most ``ttl_s`` more."""
    from backend.config import get_settings

    settings = get_settings()
    if not settings.control_gateway:
        return
    try:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
            sock.sendto(
                _signed(message, settings.secret_key), ("127.0.0.1", settings.control_bind_port)
            )
    except OSError as exc:
        log.warning(
            "revocation not sent to the gateway (expires within %.0f s): %s", cache.ttl_s, exc
        )


def revoke(token_hash: str) -> None:
    """A token was revoked: forget it here and on every other API process."""
    cache.drop(token_hash)
    _publish(f"token:{token_hash}")


def revoke_user(user_id: int) -> None:
    """A user changed (role, site, deactivated): forget their tokens everywhere."""
    cache.drop_user(user_id)
    _publish(f"user:{user_id}")


def apply(message: str) -> None:
    kind, _, value = message.partition(":")
    if kind == "token":
        cache.drop(value)
    elif kind == "user" and value.isdigit():
        cache.drop_user(int(value))
    elif kind == "all":
        cache.clear()


class RevocationListener:
    """Scaled mode: applies revocations published by the other API processes."""

    def __init__(self, redis_url: str) -> None:
        self._url = redis_url
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="token-revocations", daemon=True)

    def start(self) -> None:
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)

    def _run(self) -> None:
        while not self._stop.is_set():
            client = redis.Redis.from_url(self._url, socket_timeout=1.0)
            try:
                pubsub = client.pubsub(ignore_subscribe_messages=True)
                pubsub.subscribe(CHANNEL)
                # messages may have been missed while unsubscribed: start from nothing
                cache.clear()
                while not self._stop.is_set():
                    msg = pubsub.get_message(timeout=0.5)
                    if msg and msg.get("type") == "message":
                        data = msg["data"]
                        apply(data.decode() if isinstance(data, bytes) else str(data))
            except (redis.RedisError, OSError):
                cache.clear()
                self._stop.wait(1.0)
            finally:
                with contextlib.suppress(redis.RedisError, OSError):
                    client.close()


class LocalRevocationListener:
    """Embedded mode, in the control gateway: applies the API's revocations, which come as
    signed datagrams on loopback (the gateway's port number, UDP). Until it listens (or if
    it cannot bind) the gateway caches no token: :meth:`start` says which."""

    def __init__(self, port: int, key: str) -> None:
        self._key = key
        self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._port = port
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="token-revocations", daemon=True)

    def start(self) -> bool:
        """Listen; False (nothing started) when the port cannot be bound."""
        try:
            self._sock.bind(("127.0.0.1", self._port))
        except OSError as exc:
            log.warning("no revocation datagrams on port %d: %s", self._port, exc)
            self._sock.close()
            return False
        self._sock.settimeout(0.5)
        cache.clear()
        self._thread.start()
        return True

    def stop(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self._sock.close()

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                datagram = self._sock.recv(512)
            except TimeoutError:
                continue
            except OSError:
                return
            message = _verified(datagram, self._key)
            if message is None:
                log.warning("revocation datagram with a wrong signature ignored")
                continue
            apply(message)


def listen_for_revocations(
    redis_url: str | None, *, local_port: int | None = None, key: str = ""
) -> RevocationListener | LocalRevocationListener | None:
    """Start hearing other processes' revocations, or None when there are none to hear.

    Scaled (``redis_url``): the Redis channel. Embedded with ``local_port`` (the control
    gateway): the API's signed datagrams on that port; if it cannot be bound, this
    process caches no token at all, so a logout is still in force here at once.
    """
    if redis_url:
        listener = RevocationListener(redis_url)
        listener.start()
        return listener
    if local_port is None:
        return None
    local = LocalRevocationListener(local_port, key)
    if local.start():
        return local
    cache.ttl_s = 0.0
    return None

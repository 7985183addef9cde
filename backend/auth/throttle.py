"""Login limits: exponential back-off per (account, client address) and per client address.

There is no lockout of an account: failures from one address slow down that address
only, so nobody can lock a known account out from elsewhere.

- Pair (account, address): ``REHAB_LOGIN_FREE_FAILURES`` failures are free; each one
  after that doubles the wait before the next attempt is heard
  (``REHAB_LOGIN_BACKOFF_BASE_S``, 2x, 4x, ... up to ``REHAB_LOGIN_BACKOFF_MAX_S``).
  A success clears the pair.
- Address (any account): the same with ``REHAB_LOGIN_FREE_FAILURES_PER_ADDRESS``;
  a success does not clear it (one's own account must not reset a spraying run).
- Both are forgotten after ``REHAB_LOGIN_FORGET_S`` without a failure.

The account part of a key is the normalized e-mail as typed, whether or not such an
account exists, so existing and unknown accounts get the same answers and the same
back-off. An attempt is counted as a failure *before* the password is checked (and
taken back on success), so a burst of parallel guesses is limited like a sequence.

The client address is the socket peer, or, when the peer is a proxy listed in
``REHAB_TRUSTED_PROXIES``, the ``X-Forwarded-For`` entry that proxy added (walking the
header from the right past every trusted proxy).
"""

from __future__ import annotations

import hashlib
import ipaddress
import math
from dataclasses import dataclass
from datetime import datetime, timedelta
from functools import lru_cache

from sqlalchemy import delete, or_, select, update
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from backend.auth.models import LoginThrottle
from backend.config import Settings
from backend.db import utcnow

PAIR = "account_address"
ADDRESS = "address"

Network = ipaddress.IPv4Network | ipaddress.IPv6Network


@lru_cache(maxsize=8)
def trusted_networks(spec: str) -> tuple[Network, ...]:
    """``REHAB_TRUSTED_PROXIES`` parsed: addresses or networks, comma-separated."""
    nets: list[Network] = []
    for part in spec.split(","):
        part = part.strip()
        if part:
            nets.append(ipaddress.ip_network(part, strict=False))
    return tuple(nets)


def _trusted(address: str, nets: tuple[Network, ...]) -> bool:
    try:
        ip = ipaddress.ip_address(address)
    except ValueError:
        return False
    return any(ip in net for net in nets)


def client_address(peer: str | None, forwarded_for: str | None, trusted: str) -> str:
    """The client's address: the peer, or the X-Forwarded-For entry a trusted proxy added."""
    address = peer or "unknown"
    nets = trusted_networks(trusted)
    if not nets or not _trusted(address, nets) or not forwarded_for:
        return address
    hops = [h.strip() for h in forwarded_for.split(",") if h.strip()]
    while hops:
        hop = hops.pop()
        if not _trusted(hop, nets):
            try:
                return str(ipaddress.ip_address(hop))
            except ValueError:
                return address  # garbage where the proxy's entry should be: the proxy
        address = hop
    return address


def _key(*parts: str) -> str:
    return hashlib.sha256("\x00".join(parts).encode()).hexdigest()


@dataclass(frozen=True)
class Limits:
    free_pair: int
    free_address: int
    base_s: float
    max_s: float
    forget_s: float

    @classmethod
    def of(cls, settings: Settings) -> Limits:
        return cls(
            free_pair=settings.login_free_failures,
            free_address=settings.login_free_failures_per_address,
            base_s=settings.login_backoff_base_s,
            max_s=settings.login_backoff_max_s,
            forget_s=settings.login_forget_s,
        )

    def backoff_s(self, failures: int, free: int) -> float:
        """Wait after the ``failures``-th failure: 0 while free, then base, 2 base, 4 base..."""
        if failures < free:
            return 0.0
        return float(min(self.max_s, self.base_s * 2.0 ** min(failures - free, 60)))


@dataclass(frozen=True)
class Attempt:
    """A login attempt let through: what to take back if it succeeds."""

    pair_key: str
    address_key: str
    pair_before: tuple[int, datetime | None]
    address_before: tuple[int, datetime | None]


class Throttled(Exception):
    def __init__(self, retry_after_s: int) -> None:
        super().__init__(f"retry after {retry_after_s} s")
        self.retry_after_s = retry_after_s


def _row(db: Session, scope: str, key: str) -> LoginThrottle:
    stmt = select(LoginThrottle).where(LoginThrottle.scope == scope, LoginThrottle.key == key)
    if db.get_bind().dialect.name == "postgresql":
        stmt = stmt.with_for_update()
    row = db.scalar(stmt)
    if row is None:
        row = LoginThrottle(scope=scope, key=key, failures=0, last_failure_at=utcnow())
        db.add(row)
        db.flush()
    return row


def prune(*, db: Session, limits: Limits, keep: tuple[int, ...] = ()) -> int:
    """Delete the keys nobody needs any more (forgotten and not blocked), but ``keep``."""
    now = utcnow()
    result = db.execute(
        delete(LoginThrottle).where(
            LoginThrottle.last_failure_at < now - timedelta(seconds=limits.forget_s),
            or_(LoginThrottle.blocked_until.is_(None), LoginThrottle.blocked_until < now),
            LoginThrottle.id.not_in(keep),
        )
    )
    return int(getattr(result, "rowcount", 0) or 0)


def begin(*, db: Session, email: str, address: str, limits: Limits) -> Attempt:
    """Refuse (``Throttled``) or let the attempt through, counted as a failure for now."""
    pair_key, address_key = _key(PAIR, email, address), _key(ADDRESS, address)
    for tries in range(3):
        try:
            return _begin(db, pair_key, address_key, limits)
        except IntegrityError:  # two first attempts of one key at once: read it again
            db.rollback()
            if tries == 2:
                raise
    raise AssertionError("unreachable")


def _begin(db: Session, pair_key: str, address_key: str, limits: Limits) -> Attempt:
    now = utcnow()
    if db.get_bind().dialect.name == "sqlite":
        # take the write lock before reading, so two attempts never read the same count
        db.execute(update(LoginThrottle).where(LoginThrottle.id == -1).values(failures=0))
    rows = {
        PAIR: _row(db, PAIR, pair_key),
        ADDRESS: _row(db, ADDRESS, address_key),
    }
    if any(r.failures == 0 for r in rows.values()):  # a new key: drop the forgotten ones
        prune(db=db, limits=limits, keep=tuple(r.id for r in rows.values()))
    blocked = [r.blocked_until for r in rows.values() if r.blocked_until and r.blocked_until > now]
    if blocked:
        db.commit()
        wait = (max(blocked) - now).total_seconds()
        raise Throttled(max(1, math.ceil(wait)))
    before = {s: (r.failures, r.blocked_until) for s, r in rows.items()}
    for scope, row in rows.items():
        if row.failures and now - row.last_failure_at > timedelta(seconds=limits.forget_s):
            row.failures = 0
        row.failures += 1
        row.last_failure_at = now
        free = limits.free_pair if scope == PAIR else limits.free_address
        wait = limits.backoff_s(row.failures, free)
        row.blocked_until = now + timedelta(seconds=wait) if wait > 0 else None
    db.commit()
    return Attempt(pair_key, address_key, before[PAIR], before[ADDRESS])


def succeeded(*, db: Session, attempt: Attempt) -> None:
    """The password was right: clear the pair, take the attempt back from the address."""
    pair = _row(db, PAIR, attempt.pair_key)
    pair.failures, pair.blocked_until = 0, None
    address = _row(db, ADDRESS, attempt.address_key)
    if address.failures > 0:
        address.failures -= 1
    address.blocked_until = attempt.address_before[1]
    db.commit()

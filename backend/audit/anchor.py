"""Anchors of the audit chain's head, kept where the database cannot rewrite them.

Whoever can drop the append-only triggers can delete the newest audit rows, and the
chain that is left still verifies. So the API writes the head (its ``seq`` and
``hash``) as a signed line to a file under the data dir, every
``REHAB_AUDIT_ANCHOR_PERIOD_S`` and on shutdown, whichever process wrote the rows
(the API, a worker, ``rehab create-user``)::

    {"at":"2026-12-15T10:00:00.000000+00:00","by":"api host-4242",
     "hash":"9f...","seq":812,"sig":"5c..."}

(one line in the file).

``sig`` is HMAC-SHA256 (a key derived from ``REHAB_AUDIT_KEY``) over the other
fields: a line edited or written without the key is refused by ``rehab audit verify``,
which also fails when the chain no longer reaches the newest anchor. Rows written after
the last anchor are not covered until the next one. The file is append-only by use;
give it to the API's user only, and ship it off the host (log collection, backups) to
make it as hard to rewrite as the operator wants.
"""

from __future__ import annotations

import hashlib
import hmac
import json
import logging
import os
import socket
import threading
from dataclasses import dataclass
from pathlib import Path

from sqlalchemy import select
from sqlalchemy.orm import Session

from backend.audit.models import AuditEvent
from backend.config import get_settings
from backend.db import get_sessionmaker, utcnow

log = logging.getLogger(__name__)


class BadAnchor(Exception):
    """An anchor line that is malformed or whose signature does not match."""

    def __init__(self, message: str, seq: int | None = None) -> None:
        super().__init__(message)
        self.seq = seq


@dataclass(frozen=True)
class Anchor:
    seq: int
    hash: str
    at: str
    by: str


def anchor_key(secret: str | None = None) -> bytes:
    secret = get_settings().audit_key if secret is None else secret
    return hmac.new(secret.encode(), b"rehab audit anchor v1", hashlib.sha256).digest()


def _body(fields: dict[str, object]) -> bytes:
    return json.dumps(fields, sort_keys=True, separators=(",", ":")).encode()


def sign(anchor: Anchor, *, key: bytes) -> str:
    """The anchor as one signed JSON line (no newline)."""
    fields: dict[str, object] = {
        "seq": anchor.seq,
        "hash": anchor.hash,
        "at": anchor.at,
        "by": anchor.by,
    }
    sig = hmac.new(key, _body(fields), hashlib.sha256).hexdigest()
    return json.dumps({**fields, "sig": sig}, sort_keys=True, separators=(",", ":"))


def parse(line: str, *, key: bytes, lineno: int = 0) -> Anchor:
    try:
        fields = json.loads(line)
        sig = fields.pop("sig")
        anchor = Anchor(
            seq=int(fields["seq"]),
            hash=str(fields["hash"]),
            at=str(fields["at"]),
            by=str(fields["by"]),
        )
    except (ValueError, KeyError, TypeError, AttributeError):
        raise BadAnchor(f"anchor line {lineno} is malformed") from None
    expected = hmac.new(key, _body(fields), hashlib.sha256).hexdigest()
    if not isinstance(sig, str) or not hmac.compare_digest(sig, expected):
        raise BadAnchor(
            f"anchor line {lineno} (seq {anchor.seq}) has a wrong signature: the anchor "
            "file was edited, or it was signed with another audit key",
            anchor.seq,
        )
    return anchor


def read(path: Path, *, key: bytes) -> dict[int, Anchor]:
    """Every anchor in the file by seq (empty when there is no file yet)."""
    if not path.exists():
        return {}
    marks: dict[int, Anchor] = {}
    with path.open(encoding="utf-8") as f:
        for lineno, line in enumerate(f, start=1):
            if not line.strip():
                continue
            a = parse(line, key=key, lineno=lineno)
            known = marks.get(a.seq)
            if known is not None and known.hash != a.hash:
                raise BadAnchor(
                    f"anchor line {lineno}: seq {a.seq} was anchored with two hashes", a.seq
                )
            marks[a.seq] = a
    return marks


def head(db: Session) -> tuple[int, str] | None:
    """(seq, hash) of the newest audit row, or None on an empty trail."""
    row = db.execute(
        select(AuditEvent.seq, AuditEvent.hash).order_by(AuditEvent.seq.desc()).limit(1)
    ).first()
    return (int(row[0]), str(row[1])) if row is not None else None


def last_anchored(path: Path, *, key: bytes) -> int | None:
    """Seq of the file's last anchor (None when none or unreadable); reads only its tail,
    so a file that grew for years costs no more than a new one."""
    try:
        with path.open("rb") as f:
            f.seek(0, os.SEEK_END)
            f.seek(max(0, f.tell() - 4096))
            tail = f.read().decode("utf-8", errors="replace")
    except FileNotFoundError:
        return None
    lines = [line for line in tail.splitlines() if line.strip()]
    if not lines:
        return None
    try:
        return parse(lines[-1], key=key).seq
    except BadAnchor:
        return None


def write_anchor(path: Path | None = None, *, by: str | None = None) -> Anchor | None:
    """Append the current head to the anchor file, unless it is anchored already."""
    settings = get_settings()
    path = path or settings.audit_anchor_path
    key = anchor_key()
    with get_sessionmaker()() as db:
        current = head(db)
    if current is None:
        return None
    last = last_anchored(path, key=key)
    if last == current[0]:
        return None
    if last is not None and current[0] < last:
        # rows were deleted from the end: say so now; `rehab audit verify` names it
        log.error("audit chain ends at seq %s, before its anchor at seq %s", current[0], last)
        return None
    anchor = Anchor(
        seq=current[0],
        hash=current[1],
        at=utcnow().isoformat(timespec="microseconds"),
        by=by or f"api {socket.gethostname()}-{os.getpid()}",
    )
    path.parent.mkdir(parents=True, exist_ok=True)
    # one write() of one short line with O_APPEND: lines of two processes never interleave
    fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o600)
    try:
        os.write(fd, (sign(anchor, key=key) + "\n").encode())
        os.fsync(fd)
    finally:
        os.close(fd)
    return anchor


class Anchorer(threading.Thread):
    """In the API process: anchor the head every ``period_s`` and once more on stop."""

    def __init__(self, period_s: float) -> None:
        super().__init__(name="rehab-audit-anchor", daemon=True)
        self.period_s = period_s
        self._stop_event = threading.Event()

    def run(self) -> None:
        while not self._stop_event.wait(self.period_s):
            self._anchor()

    def _anchor(self) -> None:
        try:
            anchor = write_anchor()
        except Exception as exc:  # the database is away: the next period tries again
            log.warning("audit head not anchored: %s", exc)
            return
        if anchor is not None:
            log.info("audit head anchored", extra={"seq": anchor.seq, "hash": anchor.hash})

    def stop(self) -> None:
        self._stop_event.set()
        if self.is_alive():
            self.join(timeout=5)
        self._anchor()

"""The keyed audit chain (HMAC with REHAB_AUDIT_KEY) and its anchors outside the database.

On SQLite and PostgreSQL (the ``database_url`` fixture): an edit of any hashed column,
made with the append-only triggers dropped, is found and named; so is deleting the
newest rows once their head was anchored; a chain recomputed without the key fails;
rows written before migration 0008 (unkeyed, version 1) still verify after it.
"""

from __future__ import annotations

import hashlib
import json
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import pytest
import sqlalchemy as sa
from fastapi.testclient import TestClient

from tests.backend.clinic import Clinic, make_clinic


@pytest.fixture
def clinic(app_client: TestClient) -> Clinic:
    return make_clinic(app_client)


def _engine() -> sa.Engine:
    from backend.db import get_engine

    return get_engine()


def _tamper(conn: sa.Connection, statement: Any) -> None:
    """What an attacker with database access does: triggers off, edit, triggers on."""
    if conn.dialect.name == "postgresql":
        conn.execute(sa.text("ALTER TABLE audit_event DISABLE TRIGGER USER"))
        conn.execute(statement)
        conn.execute(sa.text("ALTER TABLE audit_event ENABLE TRIGGER USER"))
    else:
        conn.execute(sa.text("DROP TRIGGER IF EXISTS audit_event_no_update"))
        conn.execute(sa.text("DROP TRIGGER IF EXISTS audit_event_no_delete"))
        conn.execute(statement)


def _verify() -> Any:
    from backend.audit.service import verify
    from backend.db import get_sessionmaker

    with get_sessionmaker()() as db:
        return verify(db=db)


def _row(seq: int) -> dict[str, Any]:
    with _engine().connect() as conn:
        return dict(
            conn.execute(sa.text("SELECT * FROM audit_event WHERE seq = :s"), {"s": seq})
            .mappings()
            .one()
        )


#: every column the hash covers, and a value no clinic row has there
HASHED = {
    "at": datetime(2020, 1, 2, 3, 4, 5, tzinfo=UTC),
    "user_id": 987_654,
    "user_email": "someone.else@example.org",
    "action": "logout",
    "object_type": "tampered",
    "object_id": "987654",
    "site_id": 987_654,
    "old": {"forged": True},
    "new": {"forged": True},
    "detail": "edited afterwards",
    "prev_hash": "f" * 64,
    "hash": "e" * 64,
    "hash_version": 1,
    "seq": 1_000_000,
}


@pytest.mark.parametrize("column", sorted(HASHED))
def test_an_edit_of_any_hashed_column_is_found_and_named(
    app_client: TestClient, clinic: Clinic, capsys: pytest.CaptureFixture[str], column: str
) -> None:
    from backend.audit.models import AuditEvent
    from backend.cli import main

    assert _row(4)["hash_version"] == 2  # written through the API: keyed
    assert main(["audit", "verify"]) == 0
    assert "intact" in capsys.readouterr().out
    with _engine().begin() as conn:
        _tamper(
            conn, sa.update(AuditEvent).where(AuditEvent.seq == 4).values({column: HASHED[column]})
        )
    assert main(["audit", "verify"]) == 1
    err = capsys.readouterr().err
    # a changed seq leaves a gap at 4: the row after it is named
    assert ("seq 5" if column == "seq" else "seq 4") in err, err
    result = _verify()
    assert not result.ok
    expected = {
        "seq": "expected seq 4",
        "prev_hash": "prev_hash does not match",
        "hash_version": "unkeyed (version 1) row after keyed rows",
    }.get(column, "content does not match its hash")
    assert expected in result.reason, result


def _recompute_from(conn: sa.Connection, seq: int, hasher: Any) -> None:
    """Rewrite the hashes from ``seq`` on, as an attacker without the key would."""
    from backend.audit.models import AuditEvent
    from backend.db import get_sessionmaker

    with get_sessionmaker()(bind=conn) as db:
        rows = db.scalars(sa.select(AuditEvent).order_by(AuditEvent.seq)).all()
        prev = next(r.hash for r in rows if r.seq == seq - 1)
        for r in [r for r in rows if r.seq >= seq]:
            db.expunge(r)
            r.prev_hash = prev
            r.hash = hasher(r)
            conn.execute(
                sa.update(AuditEvent)
                .where(AuditEvent.seq == r.seq)
                .values(prev_hash=r.prev_hash, hash=r.hash)
            )
            prev = r.hash


@pytest.mark.parametrize("attacker_key", ["unkeyed", "a guessed key"])
def test_a_chain_recomputed_without_the_server_key_fails(
    app_client: TestClient, clinic: Clinic, attacker_key: str
) -> None:
    from backend.audit.models import AuditEvent
    from backend.audit.service import _canonical, chain_key, compute_hash

    def hasher(row: AuditEvent) -> str:
        if attacker_key == "unkeyed":
            return hashlib.sha256(_canonical(row)).hexdigest()
        return compute_hash(row, chain_key("a guessed key of thirty-two characters"))

    with _engine().begin() as conn:
        _tamper(conn, sa.update(AuditEvent).where(AuditEvent.seq == 4).values(detail="rewritten"))
        if conn.dialect.name == "postgresql":
            conn.execute(sa.text("ALTER TABLE audit_event DISABLE TRIGGER USER"))
        _recompute_from(conn, 4, hasher)
        if conn.dialect.name == "postgresql":
            conn.execute(sa.text("ALTER TABLE audit_event ENABLE TRIGGER USER"))
    result = _verify()
    assert not result.ok and result.bad_seq == 4, result
    assert "content does not match its hash" in result.reason


def test_deleting_the_newest_rows_is_found_once_their_head_was_anchored(
    app_client: TestClient, clinic: Clinic, capsys: pytest.CaptureFixture[str], tmp_path: Path
) -> None:
    from backend.audit.anchor import write_anchor
    from backend.cli import main

    anchor = write_anchor()
    assert anchor is not None
    assert write_anchor() is None  # the head is anchored already: no second line
    lines = (tmp_path / "audit-anchors.log").read_text().splitlines()
    assert len(lines) == 1 and json.loads(lines[0])["seq"] == anchor.seq
    result = _verify()
    assert result.ok and result.anchored_seq == anchor.seq == result.rows, result

    with _engine().begin() as conn:
        _tamper(
            conn,
            sa.text("DELETE FROM audit_event WHERE seq > :s").bindparams(s=anchor.seq - 3),
        )
    assert main(["audit", "verify"]) == 1
    err = capsys.readouterr().err
    assert f"seq {anchor.seq}" in err and "deleted from its end" in err, err
    result = _verify()
    assert result.rows == anchor.seq - 3


def test_rows_written_after_the_last_anchor_are_not_covered_until_the_next(
    app_client: TestClient, clinic: Clinic
) -> None:
    """The limit of anchoring, stated: the API anchors every REHAB_AUDIT_ANCHOR_PERIOD_S."""
    from backend.audit.anchor import Anchorer, write_anchor

    anchored = write_anchor()
    assert anchored is not None
    app_client.post(
        "/api/auth/login", json={"email": "nobody@example.org", "password": "wrong-password"}
    )
    with _engine().begin() as conn:
        _tamper(conn, sa.text("DELETE FROM audit_event WHERE seq > :s").bindparams(s=anchored.seq))
    assert _verify().ok  # the deleted row was never anchored
    app_client.post(
        "/api/auth/login", json={"email": "nobody@example.org", "password": "wrong-password"}
    )
    anchorer = Anchorer(period_s=3600.0)
    anchorer.start()
    anchorer.stop()  # stopping anchors the head once more (as the API does on shutdown)
    with _engine().begin() as conn:
        _tamper(conn, sa.text("DELETE FROM audit_event WHERE seq > :s").bindparams(s=anchored.seq))
    result = _verify()
    assert not result.ok and "deleted from its end" in result.reason, result


def test_an_edited_or_unsigned_anchor_line_is_refused(
    app_client: TestClient, clinic: Clinic, tmp_path: Path
) -> None:
    from backend.audit.anchor import write_anchor

    assert write_anchor() is not None
    path = tmp_path / "audit-anchors.log"
    line = json.loads(path.read_text())
    line["seq"] -= 2  # pretend the head was older, so that deleting rows goes unseen
    path.write_text(json.dumps(line) + "\n")
    result = _verify()
    assert not result.ok and "wrong signature" in result.reason, result


def test_production_refuses_the_default_audit_key(monkeypatch: pytest.MonkeyPatch) -> None:
    from pydantic import ValidationError

    from backend.config import DEFAULT_AUDIT_KEY, Settings

    monkeypatch.setenv("REHAB_ENV", "production")
    monkeypatch.setenv("REHAB_SECRET_KEY", "s" * 40)
    monkeypatch.setenv("REHAB_AUDIT_KEY", DEFAULT_AUDIT_KEY)
    with pytest.raises(ValidationError, match="REHAB_AUDIT_KEY"):
        Settings()


def test_rows_from_before_the_migration_still_verify_and_stay_protected(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path, database_url: str
) -> None:
    """Versioned, not re-keyed: version-1 rows keep their SHA-256; keyed rows follow."""
    from backend import config, db
    from backend.audit.models import AuditEvent
    from backend.audit.service import GENESIS, commit_with, compute_hash
    from backend.cli import migrate
    from tests.conftest import configure

    configure(monkeypatch, tmp_path, database_url)
    migrate("20261215_0007", url=database_url)
    typed: dict[str, Any] = {"at": db.UTCDateTime(), "old": sa.JSON(), "new": sa.JSON()}
    old = sa.table(  # audit_event as revision 0007 has it (no hash_version)
        "audit_event",
        *(
            sa.column(c, typed.get(c))
            for c in [
                "seq",
                "at",
                "user_id",
                "user_email",
                "action",
                "object_type",
                "object_id",
                "site_id",
                "old",
                "new",
                "detail",
                "prev_hash",
                "hash",
            ]
        ),
    )
    prev = GENESIS
    engine = db.get_engine()
    with engine.begin() as conn:
        for seq in (1, 2, 3):
            row = AuditEvent(
                seq=seq,
                at=datetime(2026, 12, 1, 8, seq, tzinfo=UTC),
                user_id=None,
                user_email="cli",
                action="create",
                object_type="user",
                object_id=str(seq),
                site_id=1,
                old=None,
                new={"email": f"u{seq}@example.org"},
                detail="",
                prev_hash=prev,
                hash_version=1,
            )
            row.hash = compute_hash(row)  # what the code before 0008 wrote
            conn.execute(sa.insert(old).values({c.name: getattr(row, c.name) for c in old.columns}))
            prev = row.hash
    engine.dispose()
    for fn in (config.get_settings, db.get_engine, db.get_sessionmaker):
        fn.cache_clear()
    migrate(url=database_url)
    with db.get_sessionmaker()() as s:
        commit_with(db=s, action="login", object_type="user", detail="after the upgrade")
        versions = list(s.scalars(sa.select(AuditEvent.hash_version).order_by(AuditEvent.seq)))
    assert versions == [1, 1, 1, 2]
    result = _verify()
    assert result.ok and result.rows == 4, result
    # an old row edited and its unkeyed hash recomputed: the keyed row 4 covers it
    with db.get_engine().begin() as conn:
        _tamper(conn, sa.update(AuditEvent).where(AuditEvent.seq == 3).values(detail="edited"))
        if conn.dialect.name == "postgresql":
            conn.execute(sa.text("ALTER TABLE audit_event DISABLE TRIGGER USER"))
        with db.get_sessionmaker()(bind=conn) as s:
            row3 = s.scalars(sa.select(AuditEvent).where(AuditEvent.seq == 3)).one()
            s.expunge(row3)
        conn.execute(
            sa.update(AuditEvent).where(AuditEvent.seq == 3).values(hash=compute_hash(row3))
        )
        if conn.dialect.name == "postgresql":
            conn.execute(sa.text("ALTER TABLE audit_event ENABLE TRIGGER USER"))
    result = _verify()
    assert not result.ok and result.bad_seq == 4, result
    assert "prev_hash does not match" in result.reason
    db.get_engine().dispose()
    for fn in (config.get_settings, db.get_engine, db.get_sessionmaker):
        fn.cache_clear()

"""Migrations: upgrade, downgrade to base, upgrade again, on SQLite and PostgreSQL;
and the migrated schema matches the models."""

from __future__ import annotations

import sqlalchemy as sa
from alembic.autogenerate import compare_metadata
from alembic.runtime.migration import MigrationContext

import backend.models  # noqa: F401
from backend.cli import migrate
from backend.db import Base, make_engine

TABLES = {
    "user_account",
    "auth_token",
    "patient",
    "rehab_session",
    "trial",
    "session_event",
    "site",
    "site_grant",
    "assessment",
    "assessment_version",
    "audit_event",
}


def tables(url: str) -> set[str]:
    engine = make_engine(url)
    try:
        return set(sa.inspect(engine).get_table_names()) - {"alembic_version"}
    finally:
        engine.dispose()


def test_upgrade_downgrade_upgrade(database_url: str) -> None:
    migrate(url=database_url)
    assert tables(database_url) >= TABLES
    migrate("base", down=True, url=database_url)
    assert tables(database_url) == set()
    migrate(url=database_url)
    assert tables(database_url) >= TABLES


def test_migrated_schema_matches_the_models(database_url: str) -> None:
    migrate(url=database_url)
    engine = make_engine(database_url)
    try:
        with engine.connect() as conn:
            ctx = MigrationContext.configure(conn, opts={"compare_type": False})
            diff = compare_metadata(ctx, Base.metadata)
    finally:
        engine.dispose()
    assert diff == []


def test_existing_users_and_patients_move_to_the_default_site(database_url: str) -> None:
    migrate("20261212_0002", url=database_url)
    engine = make_engine(database_url)
    try:
        with engine.begin() as conn:
            conn.execute(
                sa.text(
                    "INSERT INTO user_account (email, password_hash, role, is_active, created_at)"
                    " VALUES ('old@x.org', 'h', 'therapist', true, CURRENT_TIMESTAMP)"
                )
            )
            conn.execute(
                sa.text(
                    "INSERT INTO patient (code, affected_side, upper_arm_length_m,"
                    " forearm_length_m, created_at)"
                    " VALUES ('OLD-1', 'left', 0.31, 0.26, CURRENT_TIMESTAMP)"
                )
            )
        migrate("20261212_0003", url=database_url)
        with engine.connect() as conn:
            site = conn.execute(sa.text("SELECT id FROM site WHERE code = 'default'")).scalar_one()
            assert conn.execute(sa.text("SELECT site_id FROM user_account")).scalar_one() == site
            row = conn.execute(
                sa.text("SELECT site_id, hand_length_m, max_pulse_width_us FROM patient")
            ).one()
            assert row[0] == site and 0 < row[1] < 0.3 and row[2] == 300
        migrate("20261212_0002", down=True, url=database_url)
        with engine.connect() as conn:
            assert conn.execute(sa.text("SELECT code FROM patient")).scalar_one() == "OLD-1"
    finally:
        engine.dispose()

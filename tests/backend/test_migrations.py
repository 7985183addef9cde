"""Migrations: upgrade, downgrade to base, upgrade again, on SQLite and PostgreSQL;
and the migrated schema matches the models."""

from __future__ import annotations

import sqlalchemy as sa
from alembic.autogenerate import compare_metadata
from alembic.runtime.migration import MigrationContext

import backend.models  # noqa: F401
from backend.cli import migrate
from backend.db import Base, make_engine

TABLES = {"user_account", "auth_token", "patient", "rehab_session", "trial", "session_event"}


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

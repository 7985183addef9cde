"""simulated patient population parameters (virtual patients)

Revision ID: 20261215_0010
Revises: 20261215_0009
Create Date: 2026-12-15 09:40:00
"""

from __future__ import annotations

from collections.abc import Sequence

revision: str = "20261215_0010"
down_revision: str | None = "20261215_0009"
branch_labels: str | Sequence[str] | None = None
depends_on: str | Sequence[str] | None = None


def upgrade() -> None:
    pass


def downgrade() -> None:
    pass

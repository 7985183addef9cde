"""Rehabilitation sessions, their trials and their events.

``trial.samples`` is one compressed blob per trial: ``sim.samples.encode`` of the
station's columns (an ``.npz`` archive, one float array per column, all of equal
length); ``trial.sample_schema`` holds the column names with unit and meaning.
"""

from __future__ import annotations

from datetime import datetime
from typing import Any

from sqlalchemy import JSON, ForeignKey, LargeBinary, String, Text, UniqueConstraint
from sqlalchemy.orm import Mapped, mapped_column

from backend.db import Base, UTCDateTime, utcnow


class RehabSession(Base):
    __tablename__ = "rehab_session"

    id: Mapped[int] = mapped_column(primary_key=True)
    patient_id: Mapped[int] = mapped_column(ForeignKey("patient.id", ondelete="RESTRICT"))
    created_by_id: Mapped[int | None] = mapped_column(
        ForeignKey("user_account.id", ondelete="SET NULL"), default=None
    )
    kind: Mapped[str] = mapped_column(String(40))
    pacing: Mapped[str] = mapped_column(String(10))
    protocol: Mapped[dict[str, Any]] = mapped_column(JSON)
    status: Mapped[str] = mapped_column(String(20), default="queued", index=True)
    error_unit: Mapped[str] = mapped_column(String(20), default="")
    trials_total: Mapped[int]
    trials_done: Mapped[int] = mapped_column(default=0)
    current_trial: Mapped[int | None] = mapped_column(default=None)
    created_at: Mapped[datetime] = mapped_column(UTCDateTime, default=utcnow)
    started_at: Mapped[datetime | None] = mapped_column(UTCDateTime, default=None)
    finished_at: Mapped[datetime | None] = mapped_column(UTCDateTime, default=None)
    worker_id: Mapped[str | None] = mapped_column(String(200), default=None)
    lease_until: Mapped[datetime | None] = mapped_column(UTCDateTime, default=None, index=True)
    process_pid: Mapped[int | None] = mapped_column(default=None)
    viewer_address: Mapped[str | None] = mapped_column(String(200), default=None)
    control_address: Mapped[str | None] = mapped_column(String(200), default=None)
    #: the session process's key for signed control messages (see backend.worker.bus)
    control_secret: Mapped[str | None] = mapped_column(String(64), default=None)
    detail: Mapped[str | None] = mapped_column(Text, default=None)
    #: the status is written only by ``backend.sessions.lifecycle.transition``
    #: learning memory of the controllers after the last committed trial (npz bytes)
    controller_state: Mapped[bytes | None] = mapped_column(LargeBinary, default=None)


class Trial(Base):
    __tablename__ = "trial"
    __table_args__ = (UniqueConstraint("session_id", "index", name="session_index"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    session_id: Mapped[int] = mapped_column(
        ForeignKey("rehab_session.id", ondelete="CASCADE"), index=True
    )
    index: Mapped[int]
    label: Mapped[str] = mapped_column(String(40), default="assisted", server_default="assisted")
    #: where the trial sits in its session's plan (sim.station.BLOCKS) and its task key
    block: Mapped[str] = mapped_column(String(20), default="assisted", server_default="assisted")
    task: Mapped[str] = mapped_column(String(80), default="", server_default="")
    #: live trials: control-tick lateness (p50/p99/max ms) and missed deadlines
    timing: Mapped[dict[str, float] | None] = mapped_column(JSON, default=None)
    rms_error: Mapped[float]
    error_unit: Mapped[str] = mapped_column(String(20))
    joint_rms_error: Mapped[dict[str, float]] = mapped_column(JSON)
    metrics: Mapped[dict[str, float]] = mapped_column(JSON)
    duration_s: Mapped[float]
    started_at: Mapped[datetime] = mapped_column(UTCDateTime)
    ended_at: Mapped[datetime] = mapped_column(UTCDateTime)
    sample_schema: Mapped[dict[str, Any]] = mapped_column(JSON)
    samples: Mapped[bytes] = mapped_column(LargeBinary)


class SessionEvent(Base):
    __tablename__ = "session_event"

    id: Mapped[int] = mapped_column(primary_key=True)
    session_id: Mapped[int] = mapped_column(
        ForeignKey("rehab_session.id", ondelete="CASCADE"), index=True
    )
    at: Mapped[datetime] = mapped_column(UTCDateTime, default=utcnow)
    kind: Mapped[str] = mapped_column(String(40))
    detail: Mapped[str] = mapped_column(Text, default="")

"""Imports every domain's models so that Base.metadata knows all tables (Alembic, tests)."""

from backend.auth.models import AuthToken, User
from backend.identification.models import MuscleModel, RecoveryRecord
from backend.patients.models import Patient
from backend.sessions.models import RehabSession, SessionEvent, Trial

__all__ = [
    "AuthToken",
    "MuscleModel",
    "Patient",
    "RecoveryRecord",
    "RehabSession",
    "SessionEvent",
    "Trial",
    "User",
]

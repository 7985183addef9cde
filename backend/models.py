"""Imports every domain's models so that Base.metadata knows all tables (Alembic, tests)."""

from backend.assessments.models import Assessment, AssessmentVersion
from backend.audit.models import AuditEvent
from backend.auth.models import AuthToken, User
from backend.identification.models import MuscleModel, RecoveryRecord
from backend.patients.models import Patient
from backend.sessions.models import RehabSession, SessionEvent, Trial
from backend.sites.models import Site, SiteGrant
from backend.studies.models import Study, StudyPatient, StudySession
from backend.worker.models import WorkerHeartbeat

__all__ = [
    "Assessment",
    "AssessmentVersion",
    "AuditEvent",
    "AuthToken",
    "MuscleModel",
    "Patient",
    "RecoveryRecord",
    "RehabSession",
    "SessionEvent",
    "Site",
    "SiteGrant",
    "Study",
    "StudyPatient",
    "StudySession",
    "Trial",
    "User",
    "WorkerHeartbeat",
]

"""Password hashing (argon2), users and opaque tokens."""

from __future__ import annotations

import hashlib
import secrets
from dataclasses import dataclass
from datetime import timedelta

from argon2 import PasswordHasher
from argon2.exceptions import InvalidHashError, VerificationError
from sqlalchemy import func, select
from sqlalchemy.orm import Session

from backend.auth.models import ROLES, AuthToken, User
from backend.db import utcnow

_hasher = PasswordHasher()
# A real hash to verify against when the account does not exist, so timing says nothing.
_DUMMY_HASH = _hasher.hash("not-a-real-password")


def hash_token(token: str) -> str:
    return hashlib.sha256(token.encode()).hexdigest()


def normalize_email(email: str) -> str:
    return email.strip().lower()


def create_user(*, db: Session, email: str, password: str, role: str) -> User:
    if role not in ROLES:
        raise ValueError(f"role must be one of {', '.join(ROLES)}")
    if len(password) < 8:
        raise ValueError("password must be at least 8 characters")
    email = normalize_email(email)
    if "@" not in email:
        raise ValueError("email must contain @")
    if db.scalar(select(User).where(User.email == email)) is not None:
        raise ValueError(f"a user with email {email} exists")
    user = User(email=email, password_hash=_hasher.hash(password), role=role)
    db.add(user)
    db.commit()
    return user


def count_users(*, db: Session) -> int:
    return db.scalar(select(func.count()).select_from(User)) or 0


def authenticate(*, db: Session, email: str, password: str) -> User | None:
    user = db.scalar(select(User).where(User.email == normalize_email(email)))
    try:
        if user is None:
            _hasher.verify(_DUMMY_HASH, password)
            return None
        _hasher.verify(user.password_hash, password)
    except (VerificationError, InvalidHashError):
        return None
    if not user.is_active:
        return None
    return user


@dataclass(frozen=True)
class IssuedToken:
    access_token: str
    csrf_token: str
    row: AuthToken


def issue_token(*, db: Session, user: User, ttl_s: int) -> IssuedToken:
    access, csrf = secrets.token_urlsafe(32), secrets.token_urlsafe(24)
    row = AuthToken(
        user_id=user.id,
        token_hash=hash_token(access),
        csrf_hash=hash_token(csrf),
        expires_at=utcnow() + timedelta(seconds=ttl_s),
    )
    db.add(row)
    db.commit()
    return IssuedToken(access, csrf, row)


def resolve_token(*, db: Session, token: str) -> tuple[User, AuthToken] | None:
    row = db.scalar(select(AuthToken).where(AuthToken.token_hash == hash_token(token)))
    if row is None or row.revoked_at is not None or row.expires_at <= utcnow():
        return None
    user = db.get(User, row.user_id)
    if user is None or not user.is_active:
        return None
    return user, row


def revoke_token(*, db: Session, row: AuthToken) -> None:
    row.revoked_at = utcnow()
    db.commit()

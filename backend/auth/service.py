"""Password hashing (argon2), users and opaque tokens."""

from __future__ import annotations

import hashlib
import secrets
from dataclasses import dataclass
from datetime import timedelta

from argon2 import PasswordHasher
from argon2.exceptions import InvalidHashError, VerificationError
from sqlalchemy import delete, func, select
from sqlalchemy.orm import Session

from backend.auth.models import ROLES, AuthToken, User
from backend.auth.schemas import UserCreate, UserUpdate
from backend.db import utcnow
from backend.errors import Conflict, unprocessable
from backend.sites.models import DEFAULT_SITE_CODE, Site, SiteGrant

_hasher = PasswordHasher()
# A real hash to verify against when the account does not exist, so timing says nothing.
_DUMMY_HASH = _hasher.hash("not-a-real-password")


def hash_token(token: str) -> str:
    return hashlib.sha256(token.encode()).hexdigest()


def normalize_email(email: str) -> str:
    return email.strip().lower()


def site_by_code(*, db: Session, code: str) -> Site | None:
    return db.scalar(select(Site).where(Site.code == code))


def default_site(*, db: Session) -> Site:
    """The site created by the migration (so a fresh install works without choosing one)."""
    site = site_by_code(db=db, code=DEFAULT_SITE_CODE)
    if site is None:
        site = Site(code=DEFAULT_SITE_CODE, name="Default site")
        db.add(site)
        db.flush()
    return site


def create_user(
    *,
    db: Session,
    email: str,
    password: str,
    role: str,
    site_id: int | None = None,
    commit: bool = True,
) -> User:
    if role not in ROLES:
        raise ValueError(f"role must be one of {', '.join(ROLES)}")
    if len(password) < 8:
        raise ValueError("password must be at least 8 characters")
    email = normalize_email(email)
    if "@" not in email:
        raise ValueError("email must contain @")
    if db.scalar(select(User).where(User.email == email)) is not None:
        raise ValueError(f"a user with email {email} exists")
    if site_id is None:
        site_id = default_site(db=db).id
    elif db.get(Site, site_id) is None:
        raise ValueError(f"site {site_id} does not exist")
    user = User(email=email, password_hash=_hasher.hash(password), role=role, site_id=site_id)
    db.add(user)
    if commit:
        db.commit()
    else:
        db.flush()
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
    from backend.auth import cache

    row.revoked_at = utcnow()
    db.commit()
    cache.revoke(row.token_hash)  # every API process forgets it (README: token cache)


def granted_site_ids(*, db: Session, user_id: int) -> list[int]:
    return list(
        db.scalars(
            select(SiteGrant.site_id)
            .where(SiteGrant.user_id == user_id)
            .order_by(SiteGrant.site_id)
        )
    )


def granted_site_ids_of(*, db: Session, user_ids: list[int]) -> dict[int, list[int]]:
    """The granted sites of many users in one query (a list of users: no query per row)."""
    out: dict[int, list[int]] = {uid: [] for uid in user_ids}
    if user_ids:
        rows = db.execute(
            select(SiteGrant.user_id, SiteGrant.site_id)
            .where(SiteGrant.user_id.in_(user_ids))
            .order_by(SiteGrant.user_id, SiteGrant.site_id)
        )
        for uid, site_id in rows:
            out[uid].append(site_id)
    return out


def list_users(
    *, db: Session, site_id: int | None, limit: int, offset: int
) -> tuple[list[User], int]:
    stmt = select(User)
    if site_id is not None:
        stmt = stmt.where(User.site_id == site_id)
    count = db.scalar(select(func.count()).select_from(stmt.subquery())) or 0
    return list(db.scalars(stmt.order_by(User.email).limit(limit).offset(offset))), count


def _user_values(db: Session, user: User) -> dict[str, object]:
    return {
        "email": user.email,
        "role": user.role,
        "site_id": user.site_id,
        "is_active": user.is_active,
        "granted_site_ids": granted_site_ids(db=db, user_id=user.id),
    }


def _set_grants(db: Session, user: User, site_ids: list[int]) -> None:
    wanted = set(site_ids)
    missing = sorted(s for s in wanted if db.get(Site, s) is None)
    if missing:
        raise unprocessable("body", "granted_site_ids", msg=f"no site {missing}")
    if wanted and user.role != "researcher":
        raise unprocessable("body", "granted_site_ids", msg="only researchers get grants")
    db.execute(delete(SiteGrant).where(SiteGrant.user_id == user.id))
    for s in sorted(wanted):
        db.add(SiteGrant(user_id=user.id, site_id=s))


def create_user_audited(*, db: Session, body: UserCreate, by: User | None) -> User:
    from backend.audit import service as audit

    try:
        user = create_user(
            db=db,
            email=body.email,
            password=body.password,
            role=body.role,
            site_id=body.site_id,
            commit=False,
        )
    except ValueError as exc:
        db.rollback()
        if "exists" in str(exc):
            raise Conflict(str(exc)) from None
        field = "site_id" if "site" in str(exc) else "body"
        raise unprocessable("body", field, msg=str(exc)) from None
    _set_grants(db, user, body.granted_site_ids)
    db.flush()
    audit.commit_with(
        db=db,
        action="create",
        object_type="user",
        object_id=user.id,
        user=by,
        user_email=None if by else "cli",
        site_id=user.site_id,
        new=_user_values(db, user),
    )
    return user


def update_user_audited(*, db: Session, user: User, body: UserUpdate, by: User) -> User:
    from backend.audit import service as audit

    before = _user_values(db, user)
    values = body.model_dump(exclude_unset=True)
    for name in ("role", "is_active"):
        if name in values:
            if values[name] is None:
                raise unprocessable("body", name, msg=f"{name} cannot be null")
            setattr(user, name, values[name])
    if "site_id" in values:
        if values["site_id"] is None or db.get(Site, values["site_id"]) is None:
            raise unprocessable("body", "site_id", msg=f"no site {values['site_id']}")
        user.site_id = values["site_id"]
    if values.get("password") is not None:
        user.password_hash = _hasher.hash(values["password"])
    grants = values.get("granted_site_ids")
    if grants is not None:
        _set_grants(db, user, grants)
    elif user.role != "researcher":
        _set_grants(db, user, [])
    db.flush()
    old, new = audit.diff(before, _user_values(db, user))
    if values.get("password") is not None:
        new["password"] = "changed"
    audit.commit_with(
        db=db,
        action="update",
        object_type="user",
        object_id=user.id,
        user=by,
        site_id=user.site_id,
        old=old,
        new=new,
    )
    from backend.auth import cache

    cache.revoke_user(user.id)  # role, site or activity may have changed: look it up again
    return user

"""Site logic."""

from __future__ import annotations

from sqlalchemy import select
from sqlalchemy.orm import Session

from backend.audit import service as audit
from backend.auth.models import User
from backend.errors import Conflict
from backend.sites.models import Site
from backend.sites.schemas import SiteCreate, SiteUpdate
from backend.sites.time_zones import default_time_zone


def list_(*, db: Session, site_ids: frozenset[int] | None) -> list[Site]:
    stmt = select(Site).order_by(Site.code)
    if site_ids is not None:
        stmt = stmt.where(Site.id.in_(site_ids))
    return list(db.scalars(stmt))


def create(*, db: Session, body: SiteCreate, by: User) -> Site:
    if db.scalar(select(Site).where(Site.code == body.code)) is not None:
        raise Conflict(f"a site with code {body.code} exists")
    site = Site(code=body.code, name=body.name, time_zone=body.time_zone or default_time_zone())
    db.add(site)
    db.flush()
    audit.commit_with(
        db=db,
        action="create",
        object_type="site",
        object_id=site.id,
        user=by,
        site_id=site.id,
        new={**body.model_dump(), "time_zone": site.time_zone},
    )
    return site


def update(*, db: Session, site: Site, body: SiteUpdate, by: User) -> Site:
    changes = body.model_dump(exclude_none=True)
    old = {k: getattr(site, k) for k in changes}
    for k, v in changes.items():
        setattr(site, k, v)
    audit.commit_with(
        db=db,
        action="update",
        object_type="site",
        object_id=site.id,
        user=by,
        site_id=site.id,
        old=old,
        new=changes,
    )
    return site

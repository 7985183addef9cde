"""Site routes: everyone sees the sites they may read; admins create and rename."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Path, status

from backend.api_docs import CHANGE, LOGGED_IN
from backend.deps import AccessDep, Admin, SessionDep
from backend.errors import NotFound
from backend.sites import service
from backend.sites.models import Site
from backend.sites.schemas import SiteCreate, SiteList, SiteRead, SiteUpdate

router = APIRouter(prefix="/sites", tags=["sites"])


@router.get("", response_model=SiteList, responses=LOGGED_IN)
def list_sites(db: SessionDep, access: AccessDep) -> SiteList:
    """The sites whose records you may read."""
    rows = service.list_(db=db, site_ids=access.readable_site_ids)
    return SiteList(data=[SiteRead.model_validate(s) for s in rows], count=len(rows))


@router.post("", response_model=SiteRead, status_code=status.HTTP_201_CREATED, responses=CHANGE)
def create_site(body: SiteCreate, db: SessionDep, admin: Admin) -> Site:
    """Create a site (admins only)."""
    return service.create(db=db, body=body, by=admin)


@router.patch("/{site_id}", response_model=SiteRead, responses=CHANGE)
def update_site(
    site_id: Annotated[int, Path(ge=1, le=2**31 - 1)],
    body: SiteUpdate,
    db: SessionDep,
    admin: Admin,
) -> Site:
    """Rename a site (admins only)."""
    site = db.get(Site, site_id)
    if site is None:
        raise NotFound(f"site {site_id} not found")
    return service.update(db=db, site=site, body=body, by=admin)

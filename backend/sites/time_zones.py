"""Site time zones: stored times stay UTC; days and dates are shown in the site's zone."""

from __future__ import annotations

from datetime import UTC, date, datetime, time
from functools import lru_cache
from zoneinfo import ZoneInfo, ZoneInfoNotFoundError

DEFAULT_TIME_ZONE = "UTC"


@lru_cache(maxsize=256)
def zone(name: str) -> ZoneInfo:
    """The IANA zone called ``name``; ValueError for anything zoneinfo does not know."""
    if not name or name != name.strip() or name.startswith(("/", ".")) or ".." in name:
        raise ValueError(f"not an IANA time zone: {name!r}")
    try:
        return ZoneInfo(name)
    except (ZoneInfoNotFoundError, ValueError) as exc:
        raise ValueError(f"not an IANA time zone: {name!r} (e.g. Europe/Berlin)") from exc


def valid_time_zone(name: str) -> str:
    """``name`` if it is an IANA zone (pydantic validator and settings check)."""
    zone(name)
    return name


def default_time_zone() -> str:
    """A new site's zone: REHAB_SITE_TIME_ZONE, else UTC."""
    from backend.config import get_settings

    return valid_time_zone(get_settings().site_time_zone or DEFAULT_TIME_ZONE)


def local_day(moment: datetime, tz: str) -> date:
    """The calendar day of a stored (UTC) moment in the zone ``tz``."""
    if moment.tzinfo is None:  # SQLite hands back naive UTC in some paths
        moment = moment.replace(tzinfo=UTC)
    return moment.astimezone(zone(tz)).date()


def day_start(d: date, tz: str) -> datetime:
    """First instant of day ``d`` in the zone ``tz``, in UTC."""
    return datetime.combine(d, time.min, tzinfo=zone(tz)).astimezone(UTC)


def day_end(d: date, tz: str) -> datetime:
    """Last instant of day ``d`` in the zone ``tz``, in UTC."""
    return datetime.combine(d, time.max, tzinfo=zone(tz)).astimezone(UTC)


def labelled(d: date, tz: str) -> str:
    """``2026-03-01 (Europe/Berlin)``: a day that says which zone it is in."""
    return f"{d.isoformat()} ({tz})"

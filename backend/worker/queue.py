"""The Huey instance: SqliteHuey embedded, RedisHuey when scaled out."""

from __future__ import annotations

from huey import Huey, RedisHuey, SqliteHuey

from backend.config import Settings, get_settings


def make_huey(settings: Settings) -> Huey:
    if settings.redis_url:
        return RedisHuey("rehab", url=settings.redis_url)
    return SqliteHuey("rehab", filename=str((settings.data_dir / "queue.db").resolve()))


huey = make_huey(get_settings())

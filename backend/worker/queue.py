"""The Huey instance: SqliteHuey embedded, PriorityRedisHuey when scaled out.

Both take a task's priority (higher first, FIFO within one priority): a live session's
task (``LIVE_PRIORITY``) is taken before every queued study session
(``backend.studies.service.STUDY_PRIORITY``), however many of them wait.
"""

from __future__ import annotations

from huey import Huey, PriorityRedisHuey, SqliteHuey

from backend.config import Settings, get_settings

#: Huey priority of a clinical (live) session's task; a study session's is lower
LIVE_PRIORITY = 0


def make_huey(settings: Settings) -> Huey:
    if settings.redis_url:
        return PriorityRedisHuey("rehab", url=settings.redis_url)
    return SqliteHuey("rehab", filename=str((settings.data_dir / "queue.db").resolve()))


huey = make_huey(get_settings())

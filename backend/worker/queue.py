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
#: the scaled queue's name. PriorityRedisHuey keeps its queue in a sorted set where
#: RedisHuey (before priorities) kept a list under ``huey.redis.rehab``: a new name, so an
#: upgraded deployment never reads the old key as the wrong type. Tasks left in the old
#: list are not lost work: the database is the source of truth, and the reaper
#: re-enqueues every queued session the queue does not hold.
SCALED_QUEUE_NAME = "rehab-priority"


def make_huey(settings: Settings) -> Huey:
    if settings.redis_url:
        return PriorityRedisHuey(SCALED_QUEUE_NAME, url=settings.redis_url)
    return SqliteHuey("rehab", filename=str((settings.data_dir / "queue.db").resolve()))


huey = make_huey(get_settings())

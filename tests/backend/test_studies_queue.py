"""Queue priority (#16): with study sessions filling the queue, a live clinical session's
task is taken first, on the embedded queue (SqliteHuey) and the scaled one
(PriorityRedisHuey). The enqueueing functions are the application's own; the queue is
read the way a worker takes from it (``storage.dequeue``), one task at a time."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path
from types import SimpleNamespace
from typing import Any

import pytest
from huey import Huey, PriorityRedisHuey, SqliteHuey

from backend.studies import service as studies
from backend.worker import queue as queue_module
from backend.worker import tasks
from tests.conftest import REDIS_URL, redis_available, require

#: a Redis database no other test uses; only this huey's own keys are flushed
REDIS_DB_URL = REDIS_URL.rsplit("/", 1)[0] + "/9"


@pytest.fixture(params=["sqlite", "redis"])
def queue(
    request: pytest.FixtureRequest, tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> Iterator[Huey]:
    """The application's Huey, as ``make_huey`` builds it for the deployment, in use by the
    enqueueing functions (the module's instance and the task's binding)."""
    redis_url = None
    if request.param == "redis":
        require("redis", redis_available(), "nothing listens on 127.0.0.1:6379")
        redis_url = REDIS_DB_URL
    settings: Any = SimpleNamespace(redis_url=redis_url, data_dir=tmp_path)
    huey = queue_module.make_huey(settings)
    huey.flush()
    huey._registry.register(tasks.run_session.task_class)  # as the task module does
    monkeypatch.setattr(queue_module, "huey", huey)
    monkeypatch.setattr(tasks.run_session, "huey", huey)
    yield huey
    huey.flush()


def taken(huey: Huey) -> list[tuple[int, int]]:
    """Every task in the queue as a worker takes them: (session id, priority), in order."""
    out = []
    while (data := huey.storage.dequeue()) is not None:
        message = huey.serializer.deserialize(data)
        assert message.name.endswith("run_session")
        out.append((int(message.args[0]), int(message.priority or 0)))
    return out


def test_the_deployments_queue_orders_by_priority(tmp_path: Path) -> None:
    embedded = queue_module.make_huey(SimpleNamespace(redis_url=None, data_dir=tmp_path))  # type: ignore[arg-type]
    scaled = queue_module.make_huey(SimpleNamespace(redis_url=REDIS_DB_URL, data_dir=tmp_path))  # type: ignore[arg-type]
    assert isinstance(embedded, SqliteHuey) and isinstance(scaled, PriorityRedisHuey)
    assert embedded.storage.priority and scaled.storage.priority
    assert studies.STUDY_PRIORITY < queue_module.LIVE_PRIORITY


def test_a_live_session_is_taken_before_the_queued_study_sessions(queue: Huey) -> None:
    for sid in range(101, 109):  # a study's sessions fill the queue
        studies.enqueue(sid)
    tasks.enqueue_session(7)  # a therapist starts a clinical session
    studies.enqueue(109)  # the study goes on chaining
    tasks.enqueue_session(8)  # a second clinical session
    assert queue.pending_count() == 11
    order = taken(queue)
    live, study = queue_module.LIVE_PRIORITY, studies.STUDY_PRIORITY
    # both live sessions first, in the order they came; then the study's, in theirs
    assert order == [(7, live), (8, live)] + [(sid, study) for sid in range(101, 110)]


def test_a_study_session_retried_later_keeps_its_low_priority(queue: Huey) -> None:
    from backend.studies import execution

    execution._retry_later(42)  # its worker's study slots were full
    tasks.enqueue_session(7)
    # the retry waits for its time (eta) with the study's priority: behind the live session
    [(first, _), (sid, priority)] = taken(queue)
    assert (first, sid, priority) == (7, 42, studies.STUDY_PRIORITY)
    execution._retry_later(43)
    [task] = queue.pending()
    assert task.eta is not None and task.priority == studies.STUDY_PRIORITY

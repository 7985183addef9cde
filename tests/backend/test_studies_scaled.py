"""A study in scaled mode (PostgreSQL + Redis, two workers of one thread): one worker is
killed mid-study; no session is lost or duplicated, the study completes, and its result
tables equal those of the same study on SQLite with one worker."""

from __future__ import annotations

import random
import secrets
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import redis
import sqlalchemy as sa

from tests.backend.test_studies import E2E_OUTCOMES, check_completed, run_study, study_body
from tests.conftest import (
    PG_ADMIN_URL,
    REDIS_URL,
    postgres_available,
    redis_available,
    require,
    start_server,
    wait_for,
)


def _scaled_run(data_dir: Path, db_url: str, redis_url: str) -> dict[str, Any]:
    srv = start_server(
        data_dir,
        database_url=db_url,
        redis_url=redis_url,
        workers=2,
        extra_env={"REHAB_WORKER_THREADS": "1", "REHAB_STUDY_SESSIONS_PER_WORKER": "1"},
    )
    try:
        admin = srv.client()
        site = admin.post("/api/sites", json={"code": "RES", "name": "Research"}).json()
        r = admin.post(
            "/api/users",
            json={
                "email": "r@example.org",
                "password": "research-password-1",
                "role": "researcher",
                "site_id": site["id"],
            },
        )
        assert r.status_code == 201, r.text
        c = srv.client("r@example.org", "research-password-1")
        body = study_body(outcomes=E2E_OUTCOMES)
        for arm in body["arms"]:
            arm["protocol"]["unassisted_tracking"] = False
        sid = c.post("/api/studies", json=body).json()["id"]
        wait_for(
            lambda: c.get(f"/api/studies/{sid}").json()["progress"]["sessions_done"] >= 3,
            timeout=600,
            interval=0.5,
            what="three sessions done",
        )
        srv.workers[0].kill()  # with whatever session it holds; the other one carries on
        study = wait_for(
            lambda: (s := c.get(f"/api/studies/{sid}").json())["status"] == "completed" and s,
            timeout=900,
            interval=1.0,
            what="the study to complete on the remaining worker",
        )
        out = c.get(f"/api/studies/{sid}/results").json()
        csv_text = c.get(f"/api/studies/{sid}/results.csv").text
        # no session lost or duplicated: one session per (patient, number), each with its
        # planned trials exactly once
        engine = sa.create_engine(db_url)
        try:
            with engine.connect() as conn:
                links = conn.execute(
                    sa.text(
                        "SELECT ss.patient_id, ss.number, s.status, s.trials_total, "
                        "(SELECT count(*) FROM trial t WHERE t.session_id = s.id), "
                        "(SELECT count(DISTINCT t.index) FROM trial t WHERE t.session_id = s.id) "
                        "FROM study_session ss JOIN rehab_session s ON s.id = ss.session_id "
                        "WHERE ss.study_id = :sid"
                    ),
                    {"sid": sid},
                ).all()
                sessions_of_study_patients = conn.execute(
                    sa.text(
                        "SELECT count(*) FROM rehab_session s JOIN patient p "
                        "ON p.id = s.patient_id WHERE p.study_id = :sid"
                    ),
                    {"sid": sid},
                ).scalar_one()
        finally:
            engine.dispose()
        return {
            "study": study,
            "results": out,
            "csv": csv_text,
            "links": links,
            "sessions": sessions_of_study_patients,
        }
    finally:
        srv.stop()


def test_a_study_survives_a_killed_worker_and_matches_sqlite(tmp_path: Path) -> None:
    require("redis", redis_available(), "nothing listens on 127.0.0.1:6379")
    require("postgres", postgres_available(), "nothing listens on 127.0.0.1:5432")
    name = f"rehab_study_{secrets.token_hex(4)}"
    admin = sa.create_engine(PG_ADMIN_URL, isolation_level="AUTOCOMMIT")
    with admin.connect() as conn:
        conn.execute(sa.text(f'CREATE DATABASE "{name}"'))
    db_url = PG_ADMIN_URL.rsplit("/", 1)[0] + f"/{name}"
    redis_url = REDIS_URL.rsplit("/", 1)[0] + f"/{random.randint(1, 15)}"
    redis.Redis.from_url(redis_url).flushdb()
    try:
        with ThreadPoolExecutor(2) as pool:
            scaled = pool.submit(_scaled_run, tmp_path / "scaled", db_url, redis_url)
            plain = pool.submit(run_study, tmp_path / "sqlite")
            got, (_study, csv_sqlite, out_sqlite) = scaled.result(), plain.result()
    finally:
        redis.Redis.from_url(redis_url).flushdb()
        with admin.connect() as conn:
            conn.execute(
                sa.text(
                    "SELECT pg_terminate_backend(pid) FROM pg_stat_activity WHERE datname = :n"
                ),
                {"n": name},
            )
            conn.execute(sa.text(f'DROP DATABASE IF EXISTS "{name}"'))
        admin.dispose()
    check_completed(got["study"], got["results"])
    links = got["links"]
    assert sorted((p, n) for p, n, *_ in links) == sorted({(p, n) for p, n, *_ in links})  # unique
    assert len(links) == 12 and got["sessions"] == 12
    assert all(status == "completed" for _p, _n, status, *_ in links)
    assert all(total == count == distinct for *_x, total, count, distinct in links)
    assert got["csv"] == csv_sqlite
    assert got["results"]["summaries"] == out_sqlite["summaries"]
    assert got["results"]["comparisons"] == out_sqlite["comparisons"]

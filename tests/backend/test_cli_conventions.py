"""`rehab` command-line conventions: --version, passwords never in argv, --json that
means something, progress quiet in pipes, benchmarks' own Redis database, the first
admin's password in a 0600 file (not the log), every environment variable documented."""

from __future__ import annotations

import io
import json
import re
import stat
import subprocess
import sys
from importlib.metadata import version
from pathlib import Path

import pytest
from fastapi.testclient import TestClient

from backend.cli import main
from tests.conftest import configure, redis_available, require

ROOT = Path(__file__).resolve().parent.parent.parent


def _stdin(monkeypatch: pytest.MonkeyPatch, text: str, *, tty: bool = False) -> None:
    class Stdin(io.StringIO):
        def isatty(self) -> bool:
            return tty

    monkeypatch.setattr("sys.stdin", Stdin(text))


def test_version_prints_the_installed_package_version() -> None:
    out = subprocess.run(
        [sys.executable, "-m", "backend.cli", "--version"],
        capture_output=True,
        text=True,
        check=True,
    ).stdout
    assert out.strip() == f"rehab {version('rehab-station')}"


def test_create_user_refuses_a_password_in_argv(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        main(["create-user", "--email", "a@b.org", "--password", "secret-123", "--role", "admin"])
    assert exc.value.code == 2
    assert "--password-stdin" in capsys.readouterr().err


def test_create_user_reads_stdin_and_prints_json(
    app_client: TestClient,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    _stdin(monkeypatch, "from-stdin-pw-1\n")
    assert main(["create-user", "--email", "j@b.org", "--password-stdin", "--role", "therapist",
                 "--json"]) == 0  # fmt: skip
    created = json.loads(capsys.readouterr().out)
    assert created["email"] == "j@b.org" and created["role"] == "therapist"
    assert created["site"] == "default" and isinstance(created["id"], int)
    r = app_client.post("/api/auth/login", json={"email": "j@b.org", "password": "from-stdin-pw-1"})
    assert r.status_code == 200, r.text


def test_create_user_prompts_twice_on_a_terminal(
    app_client: TestClient,
    monkeypatch: pytest.MonkeyPatch,
    capsys: pytest.CaptureFixture[str],
) -> None:
    import getpass

    _stdin(monkeypatch, "", tty=True)
    typed = iter(["prompt-pw-123", "prompt-pw-123", "one-password", "another-one"])
    monkeypatch.setattr(getpass, "getpass", lambda _prompt="": next(typed))
    assert main(["create-user", "--email", "p@b.org", "--role", "researcher"]) == 0
    assert "created researcher p@b.org" in capsys.readouterr().out
    assert main(["create-user", "--email", "q@b.org", "--role", "researcher"]) == 2
    assert "differ" in capsys.readouterr().err
    login = app_client.post(
        "/api/auth/login", json={"email": "p@b.org", "password": "prompt-pw-123"}
    )
    assert login.status_code == 200


def test_create_user_without_a_terminal_or_stdin_flag_says_how(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    _stdin(monkeypatch, "piped-but-not-asked\n", tty=False)
    assert main(["create-user", "--email", "n@b.org", "--role", "therapist"]) == 2
    assert "--password-stdin" in capsys.readouterr().err
    _stdin(monkeypatch, "")
    assert main(["create-user", "--email", "n@b.org", "--password-stdin", "--role", "admin"]) == 2
    assert "empty" in capsys.readouterr().err


def test_audit_verify_json_has_the_result_and_the_exit_code(
    app_client: TestClient, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    _stdin(monkeypatch, "audited-pw-1\n")
    assert main(["create-user", "--email", "v@b.org", "--password-stdin", "--role", "admin"]) == 0
    capsys.readouterr()
    assert main(["audit", "verify", "--json"]) == 0
    result = json.loads(capsys.readouterr().out)
    assert result["ok"] is True and result["rows"] >= 1
    assert main(["audit", "verify"]) == 0
    assert "intact" in capsys.readouterr().out


def test_fuzzy_surface_is_a_table_by_default_and_the_grid_with_json(
    capsys: pytest.CaptureFixture[str],
) -> None:
    assert main(["fuzzy-surface"]) == 0
    text = capsys.readouterr().out
    assert "e \\ ec" in text and len(text.splitlines()) == 2 + 9
    assert main(["fuzzy-surface", "--json"]) == 0
    grid = json.loads(capsys.readouterr().out)
    assert len(grid["u"]) == 41 and all(len(row) == 41 for row in grid["u"])


def test_bench_without_json_prints_aligned_lines_of_the_same_document(
    monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    import backend.bench

    doc = {"benchmark": "x", "metrics": {"estop_ms": {"value": 3.5, "unit": "ms", "sd": 0.5}}}

    def fake_run(_args: object) -> int:  # the suites' one JSON document, as they print it
        print(json.dumps(doc))
        return 0

    monkeypatch.setattr(backend.bench, "run_bench", fake_run)
    assert main(["bench"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert any(re.fullmatch(r"metrics\.estop_ms\s+3\.5 ms \(sd 0\.5\)", ln) for ln in lines), lines
    assert main(["bench", "--json"]) == 0
    assert json.loads(capsys.readouterr().out) == doc


def test_demo_progress_is_a_bar_on_a_terminal_and_one_plain_line_in_a_pipe() -> None:
    from backend.reports.demo import _progress

    class Tty(io.StringIO):
        def isatty(self) -> bool:
            return True

    pipe, tty = io.StringIO(), Tty()
    for done in range(4):
        _progress(pipe, done, 3, "step", 0.0)
        _progress(tty, done, 3, "step", 0.0)
    assert "\r" not in pipe.getvalue() and pipe.getvalue().startswith("3/3 sessions")
    assert tty.getvalue().count("\r") == 4 and "3/3 [" in tty.getvalue()  # tqdm's bar


def test_bench_claims_an_empty_redis_database_and_never_flushes_a_foreign_one() -> None:
    require("redis", redis_available(), "nothing listens on 127.0.0.1:6379")
    import redis

    from backend.bench import CLAIM_KEY, claim_redis_db, release_redis_db

    client = redis.Redis.from_url("redis://127.0.0.1:6379/13")
    foreign = bool(client.dbsize()) and client.get(CLAIM_KEY) is None
    # never flush someone's data; under REHAB_TEST_REQUIRE=all this fails instead of skipping
    require("redis", not foreign, "Redis database 13 holds data this test did not write")
    client.flushdb()  # the benchmark's own (claimed or empty)
    try:
        client.set("someone-else", "precious")
        with pytest.raises(SystemExit, match="will not flush"):
            claim_redis_db(client)
        assert client.get("someone-else") == b"precious"
        client.delete("someone-else")
        claimed = claim_redis_db(client)
        claimed.set("bench-data", "1")
        release_redis_db(claimed)
        # flushed, and still marked as the benchmark's: a session process that closes
        # after the flush may write a key, and the next run must still know the database
        assert client.keys("*") == [CLAIM_KEY.encode()]
        # a claim left by an interrupted run is the benchmark's own again
        client.set(CLAIM_KEY, "1")
        client.set("old-bench-data", "1")
        release_redis_db(claim_redis_db(client))
        assert client.keys("*") == [CLAIM_KEY.encode()]
        client.set("closing-session-key", "1")  # written after the flush
        release_redis_db(claim_redis_db(client))  # the next run takes it
        assert client.keys("*") == [CLAIM_KEY.encode()]
    finally:
        client.delete("someone-else")
        client.close()


def test_first_start_writes_the_admin_password_to_a_0600_file_not_the_log(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    from backend import config, db
    from backend.auth.service import authenticate
    from backend.cli import _bootstrap_admin, migrate

    data = tmp_path / "data"
    configure(monkeypatch, data, f"sqlite:///{tmp_path / 'rehab.db'}")
    migrate()
    path = _bootstrap_admin()
    out = capsys.readouterr().out
    assert path is not None and path == (data / "initial-admin-password").resolve()
    assert stat.S_IMODE(path.stat().st_mode) == 0o600
    email, password = path.read_text().splitlines()
    assert email == "admin@localhost" and len(password) >= 16
    assert password not in out and str(path) in out
    with db.get_sessionmaker()() as s:
        assert authenticate(db=s, email=email, password=password) is not None
    assert _bootstrap_admin() is None  # users exist: nothing new, no file rewritten
    db.get_engine().dispose()
    for fn in (config.get_settings, db.get_engine, db.get_sessionmaker):
        fn.cache_clear()


def _documented() -> set[str]:
    readme = (ROOT / "README.md").read_text()
    return set(re.findall(r"REHAB_[A-Z0-9_]+", readme))


def test_every_environment_variable_is_in_the_readme() -> None:
    from backend.config import Settings

    used: set[str] = set()
    for tree in ("backend", "sim"):
        for path in (ROOT / tree).rglob("*.py"):
            used |= set(re.findall(r"\bREHAB_[A-Z0-9_]*[A-Z0-9]\b", path.read_text()))
    prefix = Settings.model_config.get("env_prefix", "")
    used |= {f"{prefix}{name}".upper() for name in Settings.model_fields}
    missing = sorted(used - _documented())
    assert not missing, f"README's configuration table lacks {missing}"

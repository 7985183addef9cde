"""The e-stop path's parts, each against the hand mutation that survived the route-level
tests (tests/mutation/estop_mutants.py, docs/SAFETY.md): the fast path's permission and
route checks, delivery and its retry, the audit rows held in order while the database is
down, the control endpoint's verifier, the session process's e-stop handler and protective
stop, and an e-stop after the last tick of a trial."""

from __future__ import annotations

import threading
import time
from collections.abc import Iterator
from types import SimpleNamespace
from typing import Any

import numpy as np
import pytest
from sqlalchemy.exc import OperationalError

from backend.auth.cache import CachedLogin
from backend.auth.models import AuthToken, User
from backend.errors import Conflict, Unavailable
from backend.sessions import estop
from backend.worker import bus

# ------------------------------------------------------------------ may_control


def login(role: str, site_id: int = 1, *, active: bool = True) -> CachedLogin:
    user = User(id=3, email=f"{role}@example.org", role=role, site_id=site_id, is_active=active)
    return CachedLogin(user=user, token=AuthToken(user_id=3), at=0.0)


@pytest.mark.parametrize(
    ("who", "site_id", "allowed"),
    [
        (login("therapist", 1), 1, True),
        (login("therapist", 1), 2, False),  # another site's session
        (login("therapist", 1), None, False),
        (login("admin", 1), 1, True),
        (login("admin", 1), 2, True),  # an admin controls every site's sessions
        (login("researcher", 1), 1, False),
        (login("therapist", 1, active=False), 1, False),  # deactivated, still cached
        (login("admin", 1, active=False), 1, False),
    ],
)
def test_may_control_is_the_write_permission_of_a_clinician(
    who: CachedLogin, site_id: int | None, allowed: bool
) -> None:
    assert estop.may_control(who, site_id) is allowed


# ------------------------------------------------------------------ Route.deliverable


def route(status: str = "running", **changes: Any) -> estop.Route:
    fields: dict[str, Any] = {
        "session_id": 11,
        "site_id": 1,
        "status": status,
        "control_address": "127.0.0.1:9",
        "control_secret": "ab" * 16,
        "read": None,
        "at": 0.0,
    }
    return estop.Route(**{**fields, **changes})


@pytest.mark.parametrize(
    ("status", "deliverable"),
    [
        ("running", True),
        ("paused", True),
        ("queued", False),
        ("starting", False),
        ("estopped", False),
        ("completed", False),
    ],
)
def test_only_a_running_or_paused_session_is_deliverable(status: str, deliverable: bool) -> None:
    assert route(status).deliverable is deliverable


def test_a_route_without_a_secret_or_without_any_way_there_is_not_deliverable(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.setattr(estop, "get_settings", lambda: SimpleNamespace(redis_url=None))
    assert not route(control_secret=None).deliverable
    assert not route(control_secret="").deliverable
    assert not route(control_address=None).deliverable  # embedded, no endpoint yet
    monkeypatch.setattr(estop, "get_settings", lambda: SimpleNamespace(redis_url="redis://x"))
    assert route(control_address=None).deliverable  # scaled: through Redis
    assert not route(control_address=None, control_secret=None).deliverable


# ------------------------------------------------------------------ deliver


class Sender:
    """Stands in for ``estop._send``: the routes it was given, its answers in order."""

    def __init__(self, *answers: bus.Ack | Exception) -> None:
        self.answers = list(answers)
        self.routes: list[estop.Route] = []

    def __call__(self, r: estop.Route, who: CachedLogin) -> bus.Ack:
        self.routes.append(r)
        answer = self.answers.pop(0)
        if isinstance(answer, Exception):
            raise answer
        return answer


def test_deliver_returns_the_ack_of_an_accepted_estop(monkeypatch: pytest.MonkeyPatch) -> None:
    send = Sender({"ok": True, "status": "estopped"})
    monkeypatch.setattr(estop, "_send", send)
    assert estop.deliver(route(), login("therapist")) == {"ok": True, "status": "estopped"}
    assert send.routes == [route()]


def test_deliver_refuses_what_the_process_refused(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(estop, "_send", Sender({"ok": False, "error": "cannot estop a stopped"}))
    with pytest.raises(Conflict, match="cannot estop a stopped"):
        estop.deliver(route(), login("therapist"))
    monkeypatch.setattr(estop, "_send", Sender({"status": "running"}))
    with pytest.raises(Conflict, match="command refused"):
        estop.deliver(route(), login("therapist"))


def test_a_stale_route_is_looked_up_and_the_estop_sent_to_the_fresh_one(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    stale = route(control_address="127.0.0.1:1", control_secret="00" * 16)
    fresh = route()
    send = Sender(bus.BusError("connection refused"), {"ok": True, "status": "estopped"})
    monkeypatch.setattr(estop, "_send", send)
    monkeypatch.setattr(estop, "load_route", lambda sid: fresh if sid == 11 else None)
    assert estop.deliver(stale, login("therapist"))["ok"] is True
    assert send.routes == [stale, fresh]


@pytest.mark.parametrize(
    "fresh",
    [
        None,  # the session is gone
        route("completed"),  # it ended meanwhile: not deliverable, whatever its secret
        route(control_secret="00" * 16),  # the same secret: the same process, not reached
    ],
)
def test_a_failed_delivery_with_no_better_route_is_not_retried(
    monkeypatch: pytest.MonkeyPatch, fresh: estop.Route | None
) -> None:
    stale = route(control_secret="00" * 16)
    send = Sender(bus.BusError("connection refused"), {"ok": True})
    monkeypatch.setattr(estop, "_send", send)
    monkeypatch.setattr(estop, "load_route", lambda sid: fresh)
    with pytest.raises(Unavailable, match=r"e-stop not delivered.*connection refused"):
        estop.deliver(stale, login("therapist"))
    assert send.routes == [stale]


def test_a_retry_that_fails_too_is_not_delivered(monkeypatch: pytest.MonkeyPatch) -> None:
    send = Sender(bus.BusError("first"), bus.BusError("second"))
    monkeypatch.setattr(estop, "_send", send)
    monkeypatch.setattr(estop, "load_route", lambda sid: route())
    with pytest.raises(Unavailable, match="second"):
        estop.deliver(route(control_secret="00" * 16), login("therapist"))
    assert len(send.routes) == 2


# ------------------------------------------------------------------ audit after delivery


class Database:
    """Stands in for ``estop._write_audit``: down or up, the rows written in order."""

    def __init__(self) -> None:
        self.up = threading.Event()
        self.rows: list[str] = []

    def __call__(self, entry: dict[str, Any]) -> None:
        if not self.up.is_set():
            raise OperationalError("INSERT", {}, Exception("database unreachable"))
        self.rows.append(entry["name"])


@pytest.fixture
def database(monkeypatch: pytest.MonkeyPatch) -> Iterator[Database]:
    estop.reset()
    if estop._flusher is not None:  # an earlier test's flusher ends once nothing is held
        estop._flusher.join(10)
    db = Database()
    monkeypatch.setattr(estop, "_write_audit", db)
    yield db
    db.up.set()
    estop.reset()


def test_an_audit_row_is_written_at_once_while_the_database_is_up(database: Database) -> None:
    database.up.set()
    assert estop.audit_after_delivery({"name": "a"}) == "written"
    assert database.rows == ["a"] and estop.pending_audit_rows() == 0


def test_held_audit_rows_are_written_in_order_and_a_new_one_waits_behind_them(
    database: Database, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setattr(estop, "_start_flusher", lambda: None)  # this test flushes itself
    assert [estop.audit_after_delivery({"name": n}) for n in "ab"] == ["queued", "queued"]
    assert estop.flush_pending() == 2  # still down: both held
    assert estop.flush_pending(retries=3) == 2
    assert database.rows == []
    database.up.set()
    assert estop.audit_after_delivery({"name": "c"}) == "queued"  # after a and b, not before
    assert database.rows == []
    assert estop.flush_pending() == 0
    assert database.rows == ["a", "b", "c"]
    assert estop.flush_pending() == 0


def test_the_flusher_writes_the_held_rows_when_the_database_returns(database: Database) -> None:
    assert estop.audit_after_delivery({"name": "a"}) == "queued"
    assert estop.audit_after_delivery({"name": "b"}) == "queued"
    assert estop._flusher is not None and estop._flusher.is_alive()
    database.up.set()
    estop._flusher.join(30)  # it ends once every held row is written
    assert not estop._flusher.is_alive()
    assert database.rows == ["a", "b"] and estop.pending_audit_rows() == 0


# ------------------------------------------------------------------ the control verifier


SECRET = bus.new_secret()


def signed(*, age_s: float = 0.0, user: str = "9", nonce: str = "n1") -> dict[str, str]:
    ts = repr(time.time() - age_s)
    mac = bus._mac("control", 5, "estop", user, ts, nonce, secret=SECRET)
    return {"user": user, "ts": ts, "nonce": nonce, "mac": mac}


def test_a_signed_command_is_authentic_once_and_names_its_user() -> None:
    verify = bus._Verifier(5, SECRET)
    fields = bus.sign(SECRET, op="control", session_id=5, command="estop", user_id=9)
    assert verify.check("control", "estop", fields) == (True, 9)
    assert verify.check("control", "estop", fields) == (False, None)  # replayed
    assert verify.check("control", "estop", signed(user="", nonce="n2")) == (True, None)


def test_a_command_signed_for_something_else_is_refused() -> None:
    verify = bus._Verifier(5, SECRET)
    fields = signed()
    assert verify.check("control", "reset", fields) == (False, None)  # another command
    assert bus._Verifier(6, SECRET).check("control", "estop", fields) == (False, None)
    assert bus._Verifier(5, bus.new_secret()).check("control", "estop", fields) == (False, None)
    assert verify.check("control", "estop", {**fields, "user": "1"}) == (False, None)
    assert verify.check("control", "estop", {**fields, "mac": "0" * 64}) == (False, None)
    for bad in ({k: v for k, v in fields.items() if k != "mac"}, {**fields, "ts": "soon"}):
        assert verify.check("control", "estop", bad) == (False, None)
    assert verify.check("control", "estop", fields) == (True, 9)  # none of that used it up


@pytest.mark.parametrize(("age_s", "ok"), [(bus.MAX_AGE_S - 2, True), (bus.MAX_AGE_S + 2, False)])
def test_a_command_older_or_newer_than_the_max_age_is_refused(age_s: float, ok: bool) -> None:
    verify = bus._Verifier(5, SECRET)
    assert verify.check("control", "estop", signed(age_s=age_s))[0] is ok
    assert verify.check("control", "estop", signed(age_s=-age_s, nonce="n2"))[0] is ok


def test_every_recent_nonce_is_remembered() -> None:
    verify = bus._Verifier(5, SECRET)
    first, second = signed(nonce="n1"), signed(nonce="n2")
    assert verify.check("control", "estop", first)[0]
    assert verify.check("control", "estop", second)[0]
    assert verify.check("control", "estop", first) == (False, None)
    assert verify.check("control", "estop", second) == (False, None)


# ------------------------------------------------------------------ the session process


def _run(app_client: Any) -> Any:
    from backend.config import get_settings
    from backend.worker.session_process import SessionRun
    from sim.kinds import make_station
    from sim.patient import ArmAnthropometrics

    run = SessionRun(1, "worker-test", get_settings())
    run.station = make_station("planar_hybrid", {"trials": 1}, ArmAnthropometrics())
    run.station.begin_trial(0)
    for _ in range(20):  # commands on the motors
        run.station.tick()
    run._lease_ok_at = time.monotonic()
    run._record = lambda *_a, **_k: None  # type: ignore[method-assign,assignment]
    return run


def test_the_estop_handler_zeroes_reads_back_and_changes_the_state(app_client: Any) -> None:
    run = _run(app_client)
    assert any(v != 0.0 for v in run.station.read_back_commands().values())
    ack = run.on_control("estop", 7)
    assert ack["ok"] is True and ack["status"] == "estopped" and run.state == "estopped"
    assert run.station.estopped and run.station.supervisor.cause == "estop"
    assert ack["commands"] == run.station.read_back_commands()
    assert set(ack["commands"]) == {"tau1_nm", "tau2_nm"}
    assert all(v == 0.0 for v in ack["commands"].values())
    assert ack["zeroed_at"] >= ack["received_at"]


def test_a_read_back_with_one_command_left_is_not_zeroed(app_client: Any) -> None:
    run = _run(app_client)
    run.station.read_back_commands = lambda: {"tau1_nm": 0.0, "tau2_nm": 0.4}  # type: ignore[method-assign]
    ack = run.on_control("estop", 7)
    assert ack["commands"] == {"tau1_nm": 0.0, "tau2_nm": 0.4}
    assert "zeroed_at" not in ack


def test_pause_is_not_an_estop(app_client: Any) -> None:
    run = _run(app_client)
    ack = run.on_control("pause", 7)
    assert ack == {"ok": True, "status": "paused"}
    assert not run.station.estopped


class Recorder:
    """Stands in for the session process's sessionmaker: counts what would be written."""

    def __init__(self) -> None:
        self.opened = 0

    def __call__(self) -> Any:
        self.opened += 1
        raise OperationalError("SELECT", {}, Exception("not here"))


@pytest.mark.parametrize(("cause", "writes"), [("lease lost", 0), ("bus lost", 1)])
def test_a_protective_stop_writes_nothing_once_the_lease_is_lost(
    app_client: Any, cause: str, writes: int
) -> None:
    run = _run(app_client)
    run.db = Recorder()
    run.protective_stop(cause)
    assert run.state == "estopped" and run.stop_cause == cause
    assert all(v == 0.0 for v in run.station.read_back_commands().values())
    assert run.db.opened == writes


# ------------------------------------------------------------------ the station


def test_an_estop_after_the_last_tick_of_a_trial_keeps_it_from_teaching() -> None:
    from sim.kinds import make_station
    from sim.patient import ArmAnthropometrics

    station = make_station(
        "planar_fes",
        {"trials": 2, "identification": "never", "unassisted_tracking": False},
        ArmAnthropometrics(),
    )
    before = station.get_state()
    station.begin_trial(0)
    while not station.trial_finished:
        station.tick()
    station.estop()  # after the last tick, before the trial is scored
    result = station.end_trial()
    assert result.metrics["ilc_updated"] == 0.0
    after = station.get_state()
    for name in set(before) - {"muscle_fitness"}:
        assert np.array_equal(before[name], after[name]), name

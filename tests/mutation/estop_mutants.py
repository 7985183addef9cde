"""Hand mutations of the e-stop path: each one a single changed line, each run against the
tests that guard it in a throwaway copy of the repository.

    .venv/bin/python tests/mutation/estop_mutants.py            # every mutant
    .venv/bin/python tests/mutation/estop_mutants.py --only E03 P01
    .venv/bin/python tests/mutation/estop_mutants.py --list

The copy is ``git archive <ref>`` (default HEAD) in a temporary directory: the shared tree
is never modified, and only committed tests count. Each mutant replaces one exact line of
one file (``old``, matched after stripping indentation, exactly once after ``anchor``),
runs the named tests there with ``PYTHONPATH=<copy>`` and no bytecode cache, and restores
the line. A mutant is *killed* when a test fails (or the run times out), *survived* when
every test passes. The unmutated copy must pass first. Results go to ``--out`` as JSON
(entries of mutants not run this time are kept from the file's previous content).

Not a test module (pytest collects ``test_*.py`` only); docs/SAFETY.md has the table.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tarfile
import tempfile
import time
from dataclasses import asdict, dataclass
from io import BytesIO
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]

#: the fast tests: the e-stop route with a real session endpoint, the session process's
#: guard and control handler in-process, this suite's own additions, latched trials (the
#: slowest, and the only ones that can see a mutant of sim/ alone), stopping at the first
#: failure (a mutant killed by test_estop_mutants.py passed the two route-level files)
FAST = [
    "tests/backend/test_estop_path.py",
    "tests/backend/test_guard.py",
    "tests/backend/test_estop_mutants.py",
    "tests/sim/test_latched_trials.py",
    "tests/backend/test_study_permissions.py",
    "-k",
    "not postgres",
]
#: real `rehab serve` processes (about a minute): for the session process's mutants only
PROCESSES = ["tests/backend/test_fail_safe.py", "-k", "every_moment or refuses"]


@dataclass(frozen=True)
class Mutant:
    id: str
    file: str
    old: str
    new: str
    what: str
    anchor: str = ""
    processes: bool = False  # also run PROCESSES when FAST lets it live


ESTOP = "backend/sessions/estop.py"
PROC = "backend/worker/session_process.py"
BUS = "backend/worker/bus.py"
STATION = "sim/station.py"

MUTANTS = [
    # ---- backend/sessions/estop.py: permission, route, delivery, audit
    Mutant(
        "E01",
        ESTOP,
        "if not login.user.is_active:",
        "if False:",
        "may_control lets an inactive account e-stop",
    ),
    Mutant(
        "E02",
        ESTOP,
        'if role == "admin":',
        'if role != "admin":',
        "may_control: admin test inverted",
    ),
    Mutant(
        "E03",
        ESTOP,
        "return True",
        "return False",
        "may_control refuses an admin",
        anchor="def may_control(",
    ),
    Mutant(
        "E04",
        ESTOP,
        'return role == "therapist" and site_id is not None and site_id == login.user.site_id',
        'return role == "therapist" and site_id is not None',
        "may_control ignores the site",
    ),
    Mutant(
        "E05",
        ESTOP,
        'return role == "therapist" and site_id is not None and site_id == login.user.site_id',
        'return role in ("therapist", "researcher") and site_id is not None'
        " and site_id == login.user.site_id",
        "may_control lets a researcher e-stop",
    ),
    Mutant(
        "E41",
        ESTOP,
        "return may_control_study_session(Access(login.user, frozenset()), site_id, study_id)",
        "return True",
        "may_control lets a researcher e-stop any study's session, whatever its site",
    ),
    Mutant(
        "E42",
        ESTOP,
        'if role == "researcher" and study_id is not None:',
        'if role in ("researcher", "therapist") and study_id is not None:',
        "may_control takes a therapist for a researcher on a study session (refused)",
    ),
    Mutant(
        "E06",
        ESTOP,
        'return self.status in ("running", "paused") and bool(',
        'return self.status in ("running",) and bool(',
        "Route.deliverable: a paused session is not delivered on the fast path",
    ),
    Mutant(
        "E07",
        ESTOP,
        "self.control_secret and (self.control_address or get_settings().redis_url)",
        "self.control_address or get_settings().redis_url",
        "Route.deliverable without a control secret",
    ),
    Mutant(
        "E08",
        ESTOP,
        'if not ack.get("ok"):',
        "if False:",
        "deliver: a refused ack is taken as delivered",
    ),
    Mutant(
        "E09",
        ESTOP,
        'raise Conflict(str(ack.get("error", "command refused")))',
        "return ack",
        "deliver: a refused ack is returned",
    ),
    Mutant(
        "E10",
        ESTOP,
        "if fresh is None or not fresh.deliverable"
        " or fresh.control_secret == route.control_secret:",
        "if True:",
        "deliver: a stale route is never looked up again",
    ),
    Mutant(
        "E11",
        ESTOP,
        "if fresh is None or not fresh.deliverable"
        " or fresh.control_secret == route.control_secret:",
        "if fresh is None or fresh.control_secret == route.control_secret:",
        "deliver: the fresh route is used even when it is not deliverable",
    ),
    Mutant(
        "E12",
        ESTOP,
        "ack = _send(fresh, login)",
        "ack = _send(route, login)",
        "deliver: the retry goes to the stale route",
    ),
    Mutant(
        "E13",
        ESTOP,
        "if not waiting:",
        "if True:",
        "audit_after_delivery writes a new row before the held ones",
    ),
    Mutant(
        "E14",
        ESTOP,
        "_pending.append(entry)",
        "_pending.appendleft(entry)",
        "audit_after_delivery queues a row ahead of older ones",
    ),
    Mutant(
        "E15",
        ESTOP,
        'return "queued"',
        'return "written"',
        "audit_after_delivery says written when it queued",
    ),
    Mutant(
        "E16",
        ESTOP,
        "_start_flusher()",
        "pass",
        "audit_after_delivery starts no flusher",
        anchor="def audit_after_delivery(",
    ),
    Mutant(
        "E17", ESTOP, "_pending.popleft()", "_pending.pop()", "flush_pending writes out of order"
    ),
    Mutant(
        "E18",
        ESTOP,
        "return pending_audit_rows()",
        "return 0",
        "flush_pending says all written while the database is down",
        anchor="def flush_pending(",
    ),
    Mutant(
        "E19",
        ESTOP,
        "_write_audit(entry)",
        "pass",
        "flush_pending drops the held rows",
        anchor="def flush_pending(",
    ),
    # ---- backend/worker/session_process.py: on_control's e-stop branch, protective_stop
    Mutant(
        "P01",
        PROC,
        "self.station.estop()  # zeroes every command now; no tick is in flight",
        "pass",
        "on_control does not call station.estop()",
        processes=True,
    ),
    Mutant(
        "P02",
        PROC,
        "if all(v == 0.0 for v in read_back.values()):",
        "if True:",
        "on_control: zeroed_at whatever the read-back",
        processes=True,
    ),
    Mutant(
        "P03",
        PROC,
        "if all(v == 0.0 for v in read_back.values()):",
        "if any(v == 0.0 for v in read_back.values()):",
        "on_control: one zero command is enough",
        processes=True,
    ),
    Mutant(
        "P04",
        PROC,
        "read_back = self.station.read_back_commands()",
        "read_back = {k: 0.0 for k in self.station.read_back_commands()}",
        "on_control reports zeros instead of reading back",
        processes=True,
    ),
    Mutant(
        "P05",
        PROC,
        'self.state = "stopping" if command == "stop" else lifecycle.target(event)',
        'self.state = "stopping" if command == "stop" else current',
        "on_control: the state does not change",
        processes=True,
    ),
    Mutant(
        "P06",
        PROC,
        'if command == "estop":',
        'if command == "pause":',
        "on_control: the e-stop branch runs for pause, not estop",
        anchor="zeroed_at = None",
        processes=True,
    ),
    Mutant(
        "P07",
        PROC,
        "self.station.estop()",
        "pass",
        "protective_stop does not zero",
        anchor="def protective_stop(",
        processes=True,
    ),
    Mutant(
        "P08",
        PROC,
        'if self.state != "stopping":',
        "if False:",
        "protective_stop leaves the state as it was",
        anchor="def protective_stop(",
        processes=True,
    ),
    Mutant(
        "P09",
        PROC,
        "if cause in ENDING_CAUSES:",
        "if True:",
        "protective_stop: every cause ends the session",
        anchor="def protective_stop(",
        processes=True,
    ),
    Mutant(
        "P10",
        PROC,
        "return  # fencing: another worker may hold the session now; write nothing",
        "pass",
        "protective_stop writes after the lease is lost",
        anchor="def protective_stop(",
        processes=True,
    ),
    # ---- backend/worker/bus.py: _Verifier.check
    Mutant(
        "B01",
        BUS,
        "if not hmac.compare_digest(want, mac) or age > MAX_AGE_S:",
        "if age > MAX_AGE_S:",
        "check: the MAC is not checked",
    ),
    Mutant(
        "B02",
        BUS,
        "if not hmac.compare_digest(want, mac) or age > MAX_AGE_S:",
        "if not hmac.compare_digest(want, mac):",
        "check: the age is not checked",
    ),
    Mutant(
        "B03",
        BUS,
        "age = abs(time.time() - float(ts))",
        "age = time.time() - float(ts)",
        "check: a time stamp from the future is accepted",
    ),
    Mutant(
        "B04",
        BUS,
        "if nonce in self._seen:",
        "if False:",
        "check: a replayed nonce is accepted",
    ),
    Mutant(
        "B05",
        BUS,
        "self._seen[nonce] = time.monotonic()",
        "pass",
        "check: nonces are not remembered",
    ),
    Mutant(
        "B06",
        BUS,
        "while len(self._seen) > 10000:",
        "while len(self._seen) > 1:",
        "check: the nonce memory keeps one",
    ),
    Mutant(
        "B07",
        BUS,
        "return True, int(user) if user else None",
        "return True, None",
        "check: the user id is lost",
    ),
    # ---- sim/station.py: BaseStation.estop, read_back_commands
    Mutant(
        "S01",
        STATION,
        "self._zero_commands()",
        "pass",
        "estop latches but does not zero the plant now",
        anchor="def estop(self)",
    ),
    Mutant(
        "S02",
        STATION,
        "self.supervisor.estop(float(self._i * self.control_period_s))",
        "pass",
        "estop zeroes once but does not latch",
    ),
    Mutant(
        "S03",
        STATION,
        "self._tripped = self._tripped or self._active",
        "pass",
        "estop during a trial does not mark it tripped",
    ),
    Mutant(
        "S04",
        STATION,
        "return dict(self.applied_commands())",
        "return {k: 0.0 for k in self.applied_commands()}",
        "read_back_commands reports zeros",
    ),
]


def export(ref: str, dest: Path) -> None:
    """``git archive ref`` of the repository into ``dest``."""
    data = subprocess.run(
        ["git", "-C", str(ROOT), "archive", "--format=tar", ref], capture_output=True, check=True
    ).stdout
    with tarfile.open(fileobj=BytesIO(data)) as tar:
        tar.extractall(dest, filter="data")


def apply(copy: Path, mutant: Mutant) -> str:
    """Write the mutant into the copy; returns the file's original text."""
    path = copy / mutant.file
    text = path.read_text()
    lines = text.splitlines(keepends=True)
    start = 0
    if mutant.anchor:
        anchored = [i for i, line in enumerate(lines) if mutant.anchor in line]
        if not anchored:
            raise SystemExit(f"{mutant.id}: anchor {mutant.anchor!r} not in {mutant.file}")
        start = anchored[0]
    hits = [i for i in range(start, len(lines)) if lines[i].strip() == mutant.old.strip()]
    if not hits or (not mutant.anchor and len(hits) > 1):
        raise SystemExit(f"{mutant.id}: {len(hits)} lines {mutant.old!r} in {mutant.file}")
    i = hits[0]
    indent = lines[i][: len(lines[i]) - len(lines[i].lstrip())]
    lines[i] = indent + mutant.new.strip() + "\n"
    path.write_text("".join(lines))
    return text


def pytest(copy: Path, args: list[str], timeout: float) -> tuple[bool, str]:
    """(passed, last lines of the output) of one pytest run in the copy."""
    env = {**os.environ, "PYTHONPATH": str(copy), "PYTHONDONTWRITEBYTECODE": "1"}
    # a test file the exported commit does not have yet is left out
    present = [a for a in args if not a.endswith(".py") or (copy / a).exists()]
    cmd = [sys.executable, "-m", "pytest", "-q", "-x", "-p", "no:cacheprovider", *present]
    try:
        proc = subprocess.run(
            cmd, cwd=copy, env=env, capture_output=True, text=True, timeout=timeout
        )
    except subprocess.TimeoutExpired:
        return False, f"timed out after {timeout:.0f} s"
    tail = "\n".join((proc.stdout + proc.stderr).strip().splitlines()[-3:])
    return proc.returncode == 0, tail


def failed_test(tail: str) -> str:
    for line in tail.splitlines():
        if line.startswith(("FAILED", "ERROR")):
            return line.split(" - ")[0]
    return tail.splitlines()[-1] if tail else ""


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--ref", default="HEAD", help="the commit to export (default HEAD)")
    parser.add_argument("--only", nargs="+", metavar="ID", help="run these mutants only")
    parser.add_argument("--list", action="store_true", help="list the mutants and exit")
    parser.add_argument("--out", type=Path, default=ROOT / "var" / "estop_mutants.json")
    parser.add_argument("--timeout", type=float, default=900.0, help="per pytest run, s")
    args = parser.parse_args(argv)

    known = {m.id for m in MUTANTS}
    if len(known) != len(MUTANTS):
        raise SystemExit("mutant ids are not unique")
    chosen = [m for m in MUTANTS if not args.only or m.id in args.only]
    unknown = set(args.only or ()) - known
    if unknown:
        print(f"unknown mutant ids: {', '.join(sorted(unknown))}", file=sys.stderr)
        return 2
    if args.list:
        for m in MUTANTS:
            print(f"{m.id}  {m.file}: {m.what}")
        return 0

    # SIGTERM unwinds like Ctrl+C: the running pytest is killed, the copy removed
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(143))
    commit = subprocess.run(
        ["git", "-C", str(ROOT), "rev-parse", args.ref], capture_output=True, text=True, check=True
    ).stdout.strip()
    results: dict[str, dict[str, object]] = {}
    if args.out.exists():
        results = {r["id"]: r for r in json.loads(args.out.read_text())["mutants"]}
    with tempfile.TemporaryDirectory(prefix="estop-mutants-") as tmp:
        copy = Path(tmp)
        export(commit, copy)
        probe = subprocess.run(
            [sys.executable, "-c", "import backend, sim; print(backend.__file__, sim.__file__)"],
            cwd=copy,
            env={**os.environ, "PYTHONPATH": str(copy)},
            capture_output=True,
            text=True,
            check=True,
        ).stdout
        if not all(p.startswith(str(copy)) for p in probe.split()):
            raise SystemExit(f"the copy is not what is imported: {probe}")
        baseline: dict[str, bool] = {}

        def passes_unmutated(name: str, group: list[str]) -> bool:
            """The unmutated copy passes ``group`` (run once, when first needed)."""
            if name not in baseline:
                ok, tail = pytest(copy, group, args.timeout)
                if not ok:
                    print(f"the unmutated copy fails {group}:\n{tail}", file=sys.stderr)
                baseline[name] = ok
            return baseline[name]

        if not passes_unmutated("fast", FAST):
            return 1
        for m in chosen:
            started = time.monotonic()
            original = apply(copy, m)
            try:
                ok, tail = pytest(copy, FAST, args.timeout)
                ran = ["fast"]
                if ok and m.processes:
                    (copy / m.file).write_text(original)
                    if not passes_unmutated("processes", PROCESSES):
                        return 1
                    apply(copy, m)
                    ok, tail = pytest(copy, PROCESSES, args.timeout)
                    ran.append("processes")
            finally:
                (copy / m.file).write_text(original)
            result = "survived" if ok else "killed"
            results[m.id] = {
                **asdict(m),
                "result": result,
                "by": "" if ok else failed_test(tail),
                "tests": ran,
                "seconds": round(time.monotonic() - started, 1),
                "commit": commit,
            }
            print(f"{m.id} {result:8} {m.what}" + ("" if ok else f"  [{failed_test(tail)}]"))
            sys.stdout.flush()
            args.out.parent.mkdir(parents=True, exist_ok=True)
            args.out.write_text(json.dumps(_report(results, commit), indent=2) + "\n")
    survived = [r["id"] for r in results.values() if r["result"] == "survived"]
    print(f"{len(results) - len(survived)} killed, {len(survived)} survived: {survived}")
    return 0


def _report(results: dict[str, dict[str, object]], commit: str) -> dict[str, object]:
    order = {m.id: i for i, m in enumerate(MUTANTS)}
    rows = sorted(results.values(), key=lambda r: order.get(str(r["id"]), len(order)))
    return {
        "commit": commit,  # of the last run; each row has its own
        "killed": sum(r["result"] == "killed" for r in rows),
        "survived": sum(r["result"] == "survived" for r in rows),
        "mutants": rows,
    }


if __name__ == "__main__":
    sys.exit(main())

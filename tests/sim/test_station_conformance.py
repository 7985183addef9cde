"""The contract every station kind keeps, checked on each registered kind.

In the spirit of mujoco_menagerie's model test: every test here is parametrized over
the kinds in :func:`sim.kinds.kinds` (built-ins and plugins), so a new kind is checked
by registering it, with no edit here. The test-only plugin kind ``toy_joint``
(:mod:`tests.plugins.toy_kind`) is registered for this module too, so the contract is
also checked on a station written from :class:`sim.station.BaseStation` alone.

Per kind: the plant compiles and steps without MuJoCo warnings; a trial runs and is
the plan's; the e-stop zeroes every command at once and holds; no pulse width exceeds
the protocol's maximum; the learning memory round-trips; replay poses come from the
samples; what is emitted (metrics, commands, telemetry, sample columns, unassisted
trials) is what the kind declares.

Protocols are the kind's defaults with one assisted trial. ``SHORTER`` and
``QUICK_ONLY`` shorten or drop trials for speed only; a kind without an entry runs
its defaults.
"""

from __future__ import annotations

import functools
import math
from collections.abc import Iterator
from typing import Any

import mujoco
import numpy as np
import pydantic
import pytest

import sim.kinds
from sim.kinds import StationKind, get_kind, kinds, register
from sim.patient import ArmAnthropometrics
from sim.protocol import BaseProtocol
from sim.runner import BatchSink, run_session
from sim.safety import SafetyEvent
from sim.station import BLOCKS, BaseStation, Tick, TrialResult, run_trial
from tests.plugins import toy_kind

ARM = ArmAnthropometrics()
KIND_NAMES = sorted({*kinds(), toy_kind.KIND.name})
#: shorter trials where a kind has such fields (speed only)
SHORTER: dict[str, dict[str, Any]] = {"exo3d_fes": {"movement_s": 2.0, "padding_s": 0.5}}
#: trials the quick checks leave out (speed only; the whole-plan checks keep them)
QUICK_ONLY: dict[str, dict[str, Any]] = {"planar_fes": {"identification": "never"}}
#: the pulse-width maximum of the pulse-width check, where a kind's protocol allows it
LOW_PULSE_WIDTH_US = 120.0
PHASES = ("wait", "move", "hold")
WARNINGS = [w for name, w in mujoco.mjtWarning.__members__.items() if name != "mjNWARNING"]


@pytest.fixture(scope="module", autouse=True)
def _toy_kind_registered() -> Iterator[None]:
    """Register the toy plugin kind for this module; leave the registry as found."""
    added = toy_kind.KIND.name not in kinds()
    register(toy_kind.KIND)  # idempotent for the same object
    yield
    if added:
        sim.kinds._registry.pop(toy_kind.KIND.name, None)


@pytest.fixture(params=KIND_NAMES)
def kind(request: pytest.FixtureRequest) -> StationKind:
    return get_kind(request.param)


def short_protocol(kind: StationKind, *, whole_plan: bool = False, **fields: Any) -> BaseProtocol:
    """One assisted trial; with ``whole_plan`` every kind of trial the kind plans."""
    data: dict[str, Any] = {"trials": 1, **SHORTER.get(kind.name, {})}
    if whole_plan:
        data["unassisted_tracking"] = bool(kind.unassisted_tasks)
    else:
        data.update(unassisted_tracking=False, **QUICK_ONLY.get(kind.name, {}))
    return kind.validate({**data, **fields})


def mujoco_warnings(station: BaseStation) -> dict[str, int]:
    """The plant's MuJoCo warnings raised so far (name -> count), only those raised."""
    counts = {w.name: int(station.data.warning[int(w)].number) for w in WARNINGS}
    return {name: n for name, n in counts.items() if n}


class Recorder(BatchSink):
    """A batch run that keeps every tick and the plant's warnings at each trial's end."""

    def __init__(self) -> None:
        super().__init__()
        self.ticks: dict[int, list[Tick]] = {}
        self.warnings: list[dict[str, int]] = []

    def trial_started(self, index: int) -> None:
        self.ticks[index] = []

    def on_tick(self, index: int, tick: Tick, tripped: bool) -> None:
        self.ticks[index].append(tick)

    def trial_ended(
        self, station: BaseStation, result: TrialResult, events: list[SafetyEvent]
    ) -> None:
        super().trial_ended(station, result, events)
        self.warnings.append(mujoco_warnings(station))  # before the next trial resets them


def run(kind: StationKind, protocol: BaseProtocol) -> tuple[BaseStation, Recorder]:
    station = kind.build(protocol, ARM)
    sink = Recorder()
    assert run_session(station, sink) == "completed"
    assert len(sink.results) == station.planned_trials
    return station, sink


@functools.cache
def whole_session(name: str) -> tuple[BaseStation, Recorder]:
    """The whole plan of ``name``'s short protocol, run once for the tests that read it."""
    kind = get_kind(name)
    return run(kind, short_protocol(kind, whole_plan=True))


def assisted_result(sink: Recorder) -> TrialResult:
    return next(r for r in sink.results if r.block == "assisted")


# ---------------------------------------------------------------- the declaration
def test_the_declaration_is_complete_and_matches_the_station(kind: StationKind) -> None:
    assert issubclass(kind.protocol, BaseProtocol)
    for name, field in kind.protocol.model_fields.items():
        assert field.description, name
    for group in (kind.metrics, kind.commands, kind.telemetry):
        names = [q.name for q in group]
        assert len(names) == len(set(names)), names
        for q in group:
            assert q.unit and q.label, q
    commands = {q.name for q in kind.commands}
    assert not commands & {q.name for q in kind.telemetry}
    # the supervisor clips pulse widths (*_us) and torques (*_nm); anything else passes
    assert all(name.endswith(("_us", "_nm")) for name in commands), commands
    if kind.muscles:
        assert any(name.endswith("_us") for name in commands)
    for name, (unit, meaning) in kind.samples.items():
        assert unit and meaning, name

    protocol = short_protocol(kind)
    station = kind.build(protocol, ARM)
    assert station.kind == kind.name
    assert station.error_unit == kind.error_unit
    assert dict(station.sample_schema) == dict(kind.samples)
    assert station.plan == kind.planned(protocol)
    assert station.planned_trials == len(station.plan) >= 1
    assert isinstance(station.model, mujoco.MjModel)


# ---------------------------------------------------------------- trials
def test_a_trial_runs_as_planned_and_the_plant_raises_no_warning(kind: StationKind) -> None:
    station = kind.build(short_protocol(kind), ARM)
    planned = station.plan[0]
    result, _ = run_trial(station, 0)
    assert (result.index, result.label, result.block, result.task) == (
        0,
        planned.label,
        planned.block,
        planned.task,
    )
    assert mujoco_warnings(station) == {}
    lengths = {len(col) for col in result.samples.values()}
    assert len(lengths) == 1 and lengths.pop() > 0
    for name, col in result.samples.items():
        assert np.all(np.isfinite(col)), name
    assert math.isfinite(result.rms_error) and result.duration_s > 0


def test_the_whole_plan_runs_with_unassisted_tests_at_start_and_end(kind: StationKind) -> None:
    station, sink = whole_session(kind.name)
    assert station.plan == kind.planned(station.protocol)
    for result, planned, warnings in zip(sink.results, station.plan, sink.warnings, strict=True):
        assert (result.label, result.block, result.task) == (
            planned.label,
            planned.block,
            planned.task,
        )
        assert result.block in BLOCKS
        assert warnings == {}, (result.index, warnings)
        for tick in sink.ticks[result.index]:
            assert tick.phase in PHASES and math.isfinite(tick.error)
    unassisted = [r for r in sink.results if r.label == "unassisted"]
    assert bool(unassisted) == bool(kind.unassisted_tasks)
    for r in unassisted:
        assert r.task in kind.unassisted_tasks and r.block in ("start", "end")
        # no assistance: nothing is applied to the plant
        assert all(v == 0.0 for t in sink.ticks[r.index] for v in t.commands.values())
    for block in ("start", "end"):
        tasks = {r.task for r in unassisted if r.block == block}
        assert tasks == set(kind.unassisted_tasks), block


def test_emitted_metrics_commands_telemetry_and_columns_are_the_declared_ones(
    kind: StationKind,
) -> None:
    station, sink = whole_session(kind.name)
    declared = {q.name for q in kind.metrics}
    emitted: set[str] = set()
    for r in sink.results:
        assert set(r.metrics) <= declared, set(r.metrics) - declared
        assert all(math.isfinite(v) for v in r.metrics.values()), r.metrics
        emitted |= set(r.metrics)
        assert set(r.samples) == set(kind.samples) == set(station.sample_schema)
    # the whole plan with the kind's defaults emits every metric it declares
    assert emitted == declared, declared - emitted
    ticks = [t for ts in sink.ticks.values() for t in ts]
    commands = {q.name for q in kind.commands}
    telemetry = {q.name for q in kind.telemetry}
    for t in ticks:
        assert set(t.commands) <= commands, set(t.commands) - commands
        assert set(t.telemetry) <= telemetry, set(t.telemetry) - telemetry
    assert set().union(*(t.commands for t in ticks)) == commands
    assert set().union(*(t.telemetry for t in ticks)) == telemetry


# ---------------------------------------------------------------- safety
def _all_zero(values: dict[str, float]) -> bool:
    return all(v == 0.0 for v in values.values())


def _tick_until_applied(station: BaseStation) -> None:
    """Tick until the controller applies a command (there is something to stop)."""
    for _ in range(300):
        if not _all_zero(station.tick().commands):
            assert not station.commands_zeroed()
            return
    raise AssertionError("no command in 300 ticks: nothing to stop")


def _assert_zeroed(station: BaseStation) -> None:
    assert station.commands_zeroed()
    assert _all_zero(station.read_back_commands()), station.read_back_commands()


def test_estop_zeroes_every_command_at_once_and_holds(kind: StationKind) -> None:
    station = kind.build(short_protocol(kind), ARM)
    # every declared command is read back, so none escapes the checks below
    assert {q.name for q in kind.commands} <= set(station.read_back_commands())
    station.begin_trial(0)
    _tick_until_applied(station)
    station.estop()
    assert station.estopped
    _assert_zeroed(station)  # in the call itself, before any further tick
    causes = []
    while not station.trial_finished:  # the rest of the trial, latched
        tick = station.tick()
        causes += [e.cause for e in tick.events]
        assert _all_zero(tick.commands), tick.commands
        _assert_zeroed(station)
    assert causes == ["estop"]
    assert station.end_trial().index == 0  # an e-stopped trial is still scored
    _assert_zeroed(station)
    station.reset_estop()
    assert not station.estopped
    _assert_zeroed(station)  # a reset never starts motion by itself


def test_an_estop_mid_trial_then_abort_and_reset_lets_the_trial_run_again(
    kind: StationKind,
) -> None:
    station = kind.build(short_protocol(kind), ARM)
    station.begin_trial(0)
    _tick_until_applied(station)
    station.estop()
    _assert_zeroed(station)
    station.abort_trial()  # what a held session does
    _assert_zeroed(station)
    station.reset_estop()
    _assert_zeroed(station)
    result, events = run_trial(station, 0)  # the same index runs again
    assert result.index == 0 and "estop" not in [e.cause for e in events]


def test_no_pulse_width_exceeds_the_protocol_maximum(kind: StationKind) -> None:
    try:
        protocol = short_protocol(kind, trials=2, max_pulse_width_us=LOW_PULSE_WIDTH_US)
    except pydantic.ValidationError:  # a kind without stimulation fixes it (at 0)
        protocol = short_protocol(kind, trials=2)
    limit = protocol.max_pulse_width_us
    _, sink = run(kind, protocol)
    peak = 0.0
    for ticks in sink.ticks.values():
        for tick in ticks:
            for name, value in tick.commands.items():
                if name.endswith("_us"):
                    assert 0.0 <= value <= limit, (name, value, limit)
                    peak = max(peak, value)
    for r in sink.results:
        for name, col in r.samples.items():
            if name.startswith("pw_") or name.endswith("_us"):
                assert col.max(initial=0.0) <= limit, (r.index, name, col.max(), limit)
    if kind.muscles:
        assert peak > 0.0  # it did stimulate
    else:
        assert peak == 0.0


# ---------------------------------------------------------------- memory and replay
def test_the_learning_memory_round_trips_into_a_fresh_station(kind: StationKind) -> None:
    protocol = short_protocol(kind, trials=2)
    station = kind.build(protocol, ARM)
    run_trial(station, 0)
    state = station.get_state()
    fresh = kind.build(protocol, ARM)
    fresh.set_state(state)
    again = fresh.get_state()
    assert set(again) == set(state)
    for key, value in state.items():
        assert value.dtype == np.float64 and np.all(np.isfinite(value)), key
        assert np.array_equal(again[key], value), key
    if state:
        key = next(iter(state))
        with pytest.raises(ValueError):
            fresh.set_state({**state, key: np.full_like(state[key], np.nan)})


def test_replay_poses_come_from_the_samples(kind: StationKind) -> None:
    station, sink = whole_session(kind.name)
    samples = assisted_result(sink).samples
    last = len(samples["t"]) - 1
    qpos, xpos = station.data.qpos.copy(), station.data.xpos.copy()
    first = station.pose_from_samples(samples, 0)
    end = station.pose_from_samples(samples, last)
    assert np.array_equal(station.data.qpos, qpos)  # on a data of their own
    assert np.array_equal(station.data.xpos, xpos)
    names = [station.model.body(b).name for b in station.pose_bodies]
    for poses in (first, end):
        assert [p.name for p in poses] == names
        for p in poses:
            assert p.position.shape == (3,) and np.all(np.isfinite(p.position))
            assert np.linalg.norm(p.wxyz) == pytest.approx(1.0)
    # a body turning about its own origin changes only its orientation
    moved = max(
        float(np.max(np.abs(np.concatenate([a.position - b.position, a.wxyz - b.wxyz]))))
        for a, b in zip(first, end, strict=True)
    )
    assert moved > 1e-4
    again = station.pose_from_samples(samples, 0)  # nothing carried over between calls
    for a, b in zip(first, again, strict=True):
        np.testing.assert_array_equal(a.position, b.position)
        np.testing.assert_array_equal(a.wxyz, b.wxyz)
    with pytest.raises(KeyError):
        station.pose_from_samples({}, 0)

"""planar_hybrid: RecoveryState drives the active subject, and effort changes the next session."""

from __future__ import annotations

from typing import Any

import pytest

from sim.patient import ArmAnthropometrics
from sim.population import draw
from sim.protocol import PlanarHybridProtocol
from sim.station import run_trial
from sim.stations.planar_hybrid import PlanarHybridStation

#: chronic_stroke seed 2: good prognosis, weak participation (a 0.5 N load: a weak subject
#: is pushed back by paper 001's 10 N)
SEED = 2


def _station(
    overrides: dict[str, Any] | None = None,
    recovery: dict[str, Any] | None = None,
    *,
    preset: str = "chronic_stroke",
    **fields: Any,
) -> PlanarHybridStation:
    patient = draw(preset, SEED, overrides)
    context: dict[str, Any] = {"virtual_patient": patient.record()}
    if recovery is not None:
        context["recovery"] = recovery
    protocol = PlanarHybridProtocol(
        **{"trials": 2, "mode": "active", "trajectory": "straight", "load_n": 0.5, **fields}
    )
    return PlanarHybridStation(protocol, patient.arm(), seed=1, context=context)


def _session(station: PlanarHybridStation) -> list[dict[str, float]]:
    return [run_trial(station, k)[0].metrics for k in range(len(station.plan))]


def test_capacity_and_participation_scale_the_active_subject() -> None:
    patient = draw("chronic_stroke", SEED)
    station = _station()
    capacity = patient.recovery().capacity(patient.impairment)
    assert station.voluntary_capacity == pytest.approx(capacity)
    assert station.voluntary_drive == pytest.approx(capacity * patient.participation)
    # paper 001's unimpaired subjects move when asked: full drive
    assert _station(preset="unimpaired").voluntary_drive == 1.0
    # everything else equal, the more impaired subject moves slower against the load
    mild = _session(_station({"impairment": 0.2, "participation_mode": "full"}, trials=1))
    severe = _session(_station({"impairment": 0.85, "participation_mode": "full"}, trials=1))
    assert severe[0]["voluntary_capacity"] < mild[0]["voluntary_capacity"]
    assert severe[0]["mean_speed_cm_s"] < 0.8 * mild[0]["mean_speed_cm_s"]


def test_recovery_carries_over_to_the_next_session() -> None:
    first = _station()
    start = first.voluntary_capacity
    metrics = _session(first)
    state = first.recovery_state
    assert state is not None and state["trials"] == 2 and state["slow"] > 0.0
    assert all(m["voluntary_share"] > 0.9 for m in metrics)  # resisted: nearly all their own
    second = _station(recovery=state)
    assert second.recovery.sessions == 1 and second.recovery.fast == 0.0
    assert second.voluntary_capacity > start
    # no prognosis: the same practice changes nothing
    flat = _station({"recoverable": 0.0})
    _session(flat)
    again = _station({"recoverable": 0.0}, recovery=flat.recovery_state)
    assert again.voluntary_capacity == pytest.approx(flat.voluntary_capacity)


def test_the_subjects_own_effort_sets_the_next_sessions_capacity() -> None:
    resisted = _station(load_kind="resist")
    assisted = _station(load_kind="assist")
    shares = [m["voluntary_share"] for m in _session(assisted)]
    _session(resisted)
    assert all(0.0 < s < 1.0 for s in shares)  # the robot did part of the work
    after_resisted = _station(recovery=resisted.recovery_state).voluntary_capacity
    after_assisted = _station(recovery=assisted.recovery_state).voluntary_capacity
    assert after_resisted > after_assisted


def test_passive_trials_are_not_practice_and_a_plain_station_has_no_recovery() -> None:
    passive = _station(mode="passive")
    _session(passive)
    state = passive.recovery_state
    assert state is not None and state["trials"] == 0
    plain = PlanarHybridStation(
        PlanarHybridProtocol(trials=1, mode="active", trajectory="straight"),
        ArmAnthropometrics(),
    )
    assert plain.recovery_state is None and plain.voluntary_drive == 1.0

"""ILC warm start: a session's learning starts from an earlier session's learned input.

The application hands the earlier session's ``get_state()`` to the station in its
context (``WARM_START_CONTEXT_KEY``); the station keeps only the learned input of each
task whose reference is today's (``sim.station.carried_input``), nothing else.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from sim.patient import ArmAnthropometrics
from sim.protocol import Exo3dFesProtocol, PlanarFesProtocol, PlanarTask
from sim.runner import BatchSink, run_session
from sim.station import (
    REFERENCE_PREFIX,
    WARM_START_CONTEXT_KEY,
    WARM_START_REFERENCE_TOLERANCE_RAD,
    BaseStation,
    TrialResult,
    carried_input,
    run_trial,
)
from sim.stations.exo3d_fes import MAX_REFERENCE_SHIFT_RAD, Exo3dFesStation
from sim.stations.planar_fes import PlanarFesStation

ARM = ArmAnthropometrics()
#: a fixed patient: a legacy exoskeleton patient of the protocol's impairment, seed 3
EXO = Exo3dFesProtocol(
    movement_s=4.0, padding_s=1.0, trials=3, rest_s=0.0, seed=3, ilc_warm_start=True
)
PLANAR = PlanarFesProtocol(
    trials=3,
    rest_s=0.0,
    unassisted_tracking=False,
    identification="never",
    seed=3,
    ilc_warm_start=True,
)


def _session(station: BaseStation) -> list[TrialResult]:
    sink = BatchSink()
    run_session(station, sink)
    return sink.results


def _learned(station: BaseStation) -> dict[str, Any]:
    """The memory a completed session leaves (what the application stores)."""
    _session(station)
    return station.get_state()


@pytest.fixture(scope="module")
def exo_memory() -> dict[str, Any]:
    return _learned(Exo3dFesStation(EXO, ARM, 0))


@pytest.fixture(scope="module")
def planar_memory() -> dict[str, Any]:
    return _learned(PlanarFesStation(PLANAR, ARM, 0))


def test_exo3d_warm_start_lowers_the_first_trial_error_on_the_same_patient(
    exo_memory: dict[str, Any],
) -> None:
    cold = Exo3dFesStation(EXO, ARM, 0)
    warm = Exo3dFesStation(EXO, ARM, 0, context={WARM_START_CONTEXT_KEY: exo_memory})
    assert cold.warm_start_notes[0].startswith("ILC cold start on front_0.8")
    assert warm.warm_start_notes[0].startswith("ILC warm start on front_0.8")
    cold_first = run_trial(cold, 0)[0]
    warm_first = run_trial(warm, 0)[0]
    # the cold first trial is PD feedback alone; the warm one starts from what was learned
    assert cold_first.samples["ilc_v_e"] == pytest.approx(cold_first.samples["q_ref_e"])
    np.testing.assert_allclose(warm_first.samples["ilc_v_e"], exo_memory["ilc_v"][:, 4])
    assert warm_first.rms_error < 0.6 * cold_first.rms_error
    assert warm_first.metrics["hand_rms_error_m"] < 0.6 * cold_first.metrics["hand_rms_error_m"]


def test_exo3d_carries_the_learned_input_only(exo_memory: dict[str, Any]) -> None:
    tired = {**exo_memory, "muscle_fitness": np.array([0.5, 0.5])}
    warm = Exo3dFesStation(EXO, ARM, 0, context={WARM_START_CONTEXT_KEY: tired})
    fresh = Exo3dFesStation(EXO, ARM, 0)
    state, fresh_state = warm.get_state(), fresh.get_state()
    np.testing.assert_array_equal(state["ilc_v"], exo_memory["ilc_v"])
    assert state["trials_learned"][0] == 0.0  # a new session: no trial learned yet
    np.testing.assert_array_equal(state["muscle_fitness"], fresh_state["muscle_fitness"])
    assert not warm.estopped
    assert warm.plan == fresh.plan


def test_exo3d_another_task_or_another_length_starts_cold(exo_memory: dict[str, Any]) -> None:
    for change, why in (
        ({"task": "side"}, "the earlier session trained another task (front_0.8)"),
        ({"movement_s": 5.0}, "the earlier session's reference had 241 samples, today's has 281"),
    ):
        protocol = EXO.model_copy(update=change)
        station = Exo3dFesStation(protocol, ARM, 0, context={WARM_START_CONTEXT_KEY: exo_memory})
        assert station.warm_start_notes[0].startswith("ILC cold start")
        assert why in station.warm_start_notes[0]
        np.testing.assert_array_equal(station.get_state()["ilc_v"], station.assisted_reference.q)


def test_exo3d_option_off_and_memory_without_a_reference_start_cold(
    exo_memory: dict[str, Any],
) -> None:
    off = Exo3dFesStation(
        EXO.model_copy(update={"ilc_warm_start": False}),
        ARM,
        0,
        context={WARM_START_CONTEXT_KEY: exo_memory},
    )
    assert off.warm_start_notes == ["ILC cold start on front_0.8: ilc_warm_start is off"]
    np.testing.assert_array_equal(off.get_state()["ilc_v"], off.assisted_reference.q)
    old = {k: v for k, v in exo_memory.items() if not k.startswith(REFERENCE_PREFIX)}
    legacy = Exo3dFesStation(EXO, ARM, 0, context={WARM_START_CONTEXT_KEY: old})
    assert "names no task reference" in legacy.warm_start_notes[0]


def test_exo3d_warm_start_stays_under_the_pulse_width_limit(exo_memory: dict[str, Any]) -> None:
    low = EXO.model_copy(update={"max_pulse_width_us": 60.0})
    station = Exo3dFesStation(low, ARM, 0, context={WARM_START_CONTEXT_KEY: exo_memory})
    assert station.warm_start_notes[0].startswith("ILC warm start")
    result = run_trial(station, 0)[0]
    assert result.metrics["peak_pulse_width_us"] <= 60.0


def test_a_resume_replaces_the_warm_start(exo_memory: dict[str, Any]) -> None:
    """set_state (the same session taken up again) wins over the context's memory."""
    own = Exo3dFesStation(EXO, ARM, 0)
    run_trial(own, 0)
    resumed = Exo3dFesStation(EXO, ARM, 0, context={WARM_START_CONTEXT_KEY: exo_memory})
    resumed.set_state(own.get_state())
    np.testing.assert_array_equal(resumed.get_state()["ilc_v"], own.get_state()["ilc_v"])


def test_planar_warm_start_per_task(planar_memory: dict[str, Any]) -> None:
    cold = PlanarFesStation(PLANAR, ARM, 0)
    warm = PlanarFesStation(PLANAR, ARM, 0, context={WARM_START_CONTEXT_KEY: planar_memory})
    assert warm.warm_start_notes[0].startswith("ILC warm start on a20_slow")
    cold_first = run_trial(cold, 0)[0]
    warm_first = run_trial(warm, 0)[0]
    np.testing.assert_allclose(warm_first.samples["ilc_v"], planar_memory["ilc_v_a20_slow"])
    assert warm_first.rms_error < 0.85 * cold_first.rms_error

    # a session on two tasks: the one trained before carries over, the new one starts cold
    two = PLANAR.model_copy(
        update={"tasks": [PlanarTask(angle_deg=40, speed="slow"), PlanarTask()]}
    )
    mixed = PlanarFesStation(two, ARM, 0, context={WARM_START_CONTEXT_KEY: planar_memory})
    notes = mixed.warm_start_notes
    assert len(notes) == 2
    assert notes[0].startswith("ILC cold start on a40_slow")
    assert "another task (a20_slow)" in notes[0]
    assert notes[1].startswith("ILC warm start on a20_slow")
    state = mixed.get_state()
    assert "ilc_v_a40_slow" not in state  # created from the reference when its block begins
    np.testing.assert_array_equal(state["ilc_v_a20_slow"], planar_memory["ilc_v_a20_slow"])
    assert state["trials_learned"][0] == 0.0


def test_planar_state_round_trip_keeps_each_tasks_reference(
    planar_memory: dict[str, Any],
) -> None:
    fresh = PlanarFesStation(PLANAR, ARM, 0)
    fresh.set_state(planar_memory)
    again = fresh.get_state()
    np.testing.assert_array_equal(
        again[REFERENCE_PREFIX + "a20_slow"], planar_memory[REFERENCE_PREFIX + "a20_slow"]
    )


def test_carried_input_keeps_the_shift_on_todays_reference_within_the_tolerance() -> None:
    ref_then = np.linspace(0.0, 1.0, 11)
    v = ref_then + 0.3
    state = {"v": v, REFERENCE_PREFIX + "t": ref_then}
    close = ref_then + 0.8 * WARM_START_REFERENCE_TOLERANCE_RAD
    carried, note = carried_input("t", state, "v", close, 0.2)
    assert carried is not None and note.startswith("ILC warm start on t")
    np.testing.assert_allclose(carried, close + 0.2)  # the shift, clipped to 0.2
    far = ref_then + 1.5 * WARM_START_REFERENCE_TOLERANCE_RAD
    carried, note = carried_input("t", state, "v", far, MAX_REFERENCE_SHIFT_RAD)
    assert carried is None and "differs from today's by up to" in note


def test_warm_start_refuses_memory_that_is_not_finite(exo_memory: dict[str, Any]) -> None:
    bad = {**exo_memory, "ilc_v": np.full_like(exo_memory["ilc_v"], np.nan)}
    with pytest.raises(ValueError, match="ilc_v must be finite"):
        Exo3dFesStation(EXO, ARM, 0, context={WARM_START_CONTEXT_KEY: bad})

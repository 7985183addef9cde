"""A trial begun while the e-stop latch is held moves nothing and teaches the controllers
nothing: every station with a learning memory keeps it as it was."""

from __future__ import annotations

import numpy as np
import pytest

from sim.kinds import kinds, make_station
from sim.patient import ArmAnthropometrics
from sim.station import run_trial

SMALL = {
    "exo3d_fes": {"trials": 2, "movement_s": 2.0, "padding_s": 0.5},
    "planar_fes": {"trials": 2, "identification": "never", "unassisted_tracking": False},
}


@pytest.mark.parametrize("kind", sorted(SMALL))
def test_a_trial_run_while_latched_leaves_the_learning_memory_unchanged(kind: str) -> None:
    assert kind in kinds()
    station = make_station(kind, SMALL[kind], ArmAnthropometrics())
    run_trial(station, 0)  # one trial that learns, so the memory is not the initial one
    before = station.get_state()
    station.estop()
    result, _ = run_trial(station, 1)  # the latch is held the whole trial
    after = station.get_state()
    assert set(before) == set(after)
    # the muscles rest before the trial (fatigue recovers): physiology, not learning
    for name in set(before) - {"muscle_fitness"}:
        assert np.array_equal(before[name], after[name]), name
    assert result.metrics["ilc_updated"] == 0.0
    assert all(v == 0.0 for v in station.read_back_commands().values())


@pytest.mark.parametrize("kind", [*sorted(SMALL), "planar_hybrid"])
def test_abort_zeroes_every_command_without_an_estop(kind: str) -> None:
    """A stop (not an e-stop) discards the trial: the plant's commands go to zero with it."""
    station = make_station(kind, SMALL.get(kind, {"trials": 1}), ArmAnthropometrics())
    station.begin_trial(0)
    ticks = int(0.6 * station.trial_duration_s / station.control_period_s)
    for _ in range(ticks):  # well into the movement: the controllers drive the plant
        station.tick()
    assert any(v != 0.0 for v in station.read_back_commands().values())
    station.abort_trial()
    assert not station.estopped
    assert all(v == 0.0 for v in station.read_back_commands().values())

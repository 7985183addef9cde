"""Excitation signals of Fig. S1 and the Hammerstein fit: IRC inverse round trip,
known parameters recovered from clean and noisy isometric data."""

from __future__ import annotations

import numpy as np
import pytest

from sim.identify import (
    EXCITATIONS,
    excitation,
    fit_hammerstein,
    settling_time_s,
    staircase,
    triangular_ramp,
    vaf_percent,
)
from sim.muscle import FatigueModel, HammersteinMuscle, SpasticReflex

DT = 0.025
TRUE = {
    "peak_torque_nm": 6.2,
    "threshold_us": 52.0,
    "saturation_us": 235.0,
    "natural_frequency_rad_s": 2.9,
    "delay_s": 0.018,
}


def record(u: np.ndarray, noise: float = 0.0, seed: int = 0) -> np.ndarray:
    muscle = HammersteinMuscle.from_params(TRUE)
    y = np.array([muscle.step(float(x), DT) for x in u])
    return y + noise * np.random.default_rng(seed).standard_normal(y.shape)


def test_irc_inverse_round_trip() -> None:
    muscle = HammersteinMuscle.from_params(TRUE)
    w = np.linspace(0.01, 0.99, 50)
    np.testing.assert_allclose(muscle.recruitment(muscle.inverse_recruitment(w)), w, atol=1e-9)
    assert float(muscle.inverse_recruitment(0.0)) == 0.0


def test_isometric_response_matches_step_by_step_simulation() -> None:
    u = staircase(20.0, DT, 0.5, seed=3)
    muscle = HammersteinMuscle.from_params(TRUE)
    np.testing.assert_allclose(muscle.isometric_response(u, DT), record(u), atol=1e-3)


@pytest.mark.parametrize("kind", EXCITATIONS)
def test_excitations_span_the_range_and_stay_within_it(kind: str) -> None:
    u = excitation(kind, 30.0, DT, tau_s=settling_time_s(2.7) / 4, seed=1)
    assert u.shape == (1200,)
    assert u.min() >= 0.0 and u.max() <= 300.0
    assert u.max() - u.min() > 200.0


def test_staircase_uses_mixed_step_widths() -> None:
    tau = 0.5
    u = staircase(60.0, DT, tau, seed=2)
    changes = np.flatnonzero(np.diff(u) != 0) + 1
    widths = set(np.diff(np.concatenate([[0], changes])).tolist())
    assert {20, 40, 60} & widths == {20, 40, 60}


def test_fit_recovers_known_parameters_from_clean_data() -> None:
    u = staircase(30.0, DT, settling_time_s(2.9) / 4, seed=5)
    fit = fit_hammerstein(u, record(u), DT)
    for key in ("peak_torque_nm", "threshold_us", "saturation_us", "natural_frequency_rad_s"):
        assert fit.params[key] == pytest.approx(TRUE[key], rel=0.02), key
    assert fit.vaf_percent > 99.9


def test_fit_recovers_known_parameters_from_noisy_data() -> None:
    u = staircase(30.0, DT, settling_time_s(2.9) / 4, seed=6)
    fit = fit_hammerstein(u, record(u, noise=0.1, seed=1), DT)
    assert fit.params["peak_torque_nm"] == pytest.approx(TRUE["peak_torque_nm"], rel=0.05)
    assert fit.params["threshold_us"] == pytest.approx(TRUE["threshold_us"], abs=8.0)
    assert fit.params["natural_frequency_rad_s"] == pytest.approx(2.9, rel=0.1)
    assert 90.0 < fit.vaf_percent < 100.0


def test_fit_from_triangular_ramp_recovers_the_irc() -> None:
    u = triangular_ramp(30.0, DT)
    fit = fit_hammerstein(u, record(u), DT, excitation_kind="triangular_ramp")
    grid = np.linspace(0, 300, 61)
    true_curve = HammersteinMuscle.from_params(TRUE).torque_curve(grid)
    assert np.max(np.abs(fit.muscle().torque_curve(grid) - true_curve)) < 0.1
    assert fit.as_dict()["excitation"] == "triangular_ramp"


def test_vaf_is_100_for_a_perfect_prediction_and_refuses_bad_input() -> None:
    y = np.sin(np.linspace(0, 5, 100))
    assert vaf_percent(y, y) == pytest.approx(100.0)
    with pytest.raises(ValueError):
        fit_hammerstein(np.zeros(10), np.zeros(10), DT)


def test_fatigue_falls_under_stimulation_and_recovers_in_rest() -> None:
    fatigue = FatigueModel()
    for _ in range(400):
        fatigue.step(1.0, DT)  # 10 s of full activation
    tired = fatigue.fitness
    assert 0.2 < tired < 0.85
    assert fatigue.rest(60.0) > tired + 0.3 * (1 - tired)


def test_spastic_reflex_is_velocity_dependent_and_delayed() -> None:
    reflex = SpasticReflex(gain_nm_s_per_rad=2.0, threshold_rad_s=0.2, delay_s=0.1)
    out = [reflex.step(1.0, DT) for _ in range(8)]
    assert out[:4] == [0.0] * 4  # 100 ms latency
    assert out[-1] == pytest.approx(-1.6)
    slow = SpasticReflex(gain_nm_s_per_rad=2.0, threshold_rad_s=0.2, delay_s=0.0)
    assert slow.step(0.1, DT) == 0.0

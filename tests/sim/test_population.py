"""Virtual patients of sim.population: reproducible draws, presets, overrides, sources' ranges."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim.identify import fit_hammerstein, identification_error, settling_time_s, staircase
from sim.muscle import HammersteinMuscle
from sim.population import LAD_RANGE_RAD_S, PRESETS, draw, from_record


def test_a_draw_is_reproducible_from_preset_seed_and_overrides() -> None:
    a = draw("chronic_stroke", 7, {"impairment": 0.6})
    b = from_record(a.record())
    assert b is not None
    assert a.as_dict() == b.as_dict()
    assert draw("chronic_stroke", 8).as_dict() != draw("chronic_stroke", 7).as_dict()


def test_an_override_changes_only_its_field() -> None:
    base = draw("chronic_stroke", 3).as_dict()
    moved = draw("chronic_stroke", 3, {"triceps": {"peak_torque_nm": 2.0}}).as_dict()
    assert moved["muscles"]["triceps"]["peak_torque_nm"] == 2.0
    assert moved["muscles"]["deltoid"] == base["muscles"]["deltoid"]
    assert moved["impairment"] == base["impairment"]
    assert moved["height_m"] == base["height_m"]


@pytest.mark.parametrize(
    "preset, overrides, match",
    [
        ("nobody", {}, "unknown population preset"),
        ("unimpaired", {"wings": 2}, "unknown virtual-patient override"),
        ("unimpaired", {"impairment": 1.5}, "impairment must lie"),
        ("unimpaired", {"triceps": {"colour": 1}}, "unknown triceps override"),
        ("unimpaired", {"participation_mode": "eager"}, "participation_mode"),
    ],
)
def test_bad_draws_are_refused(preset: str, overrides: dict, match: str) -> None:
    with pytest.raises(ValueError, match=match):
        draw(preset, 0, overrides)


def test_unimpaired_patients_give_no_voluntary_help_and_do_not_recover() -> None:
    for seed in range(10):
        p = draw("unimpaired", seed)
        assert p.participation == 0.0 and p.participation_mode == "none"
        assert p.spasticity == 0.0 and p.impairment == 0.0 and p.recoverable == 0.0
        assert 0.05 <= p.involuntary_noise_nm <= 0.6


def test_chronic_stroke_has_every_prognosis_and_participation_mode() -> None:
    patients = [draw("chronic_stroke", seed) for seed in range(60)]
    assert {p.prognosis for p in patients} == {"good", "slow", "poor"}
    assert {p.participation_mode for p in patients} == {"weak", "full", "slacking"}
    assert all(0.35 <= p.impairment <= 0.9 for p in patients)


def test_muscles_span_the_published_activation_range_and_stay_stimulable() -> None:
    wn = [
        draw(preset, seed).muscles[m].natural_frequency_rad_s
        for preset in PRESETS
        for seed in range(40)
        for m in ("deltoid", "triceps")
    ]
    lo, hi = LAD_RANGE_RAD_S
    assert lo <= min(wn) < 4.0 and 12.0 < max(wn) <= hi
    assert hi == pytest.approx(2 * math.pi * 2.8)
    # electrode drift over 30 sessions never leaves the stimulator's range
    p = draw("chronic_stroke", 5)
    for session in range(30):
        for m in p.session(session).muscles.values():
            assert 0 <= m.threshold_us < m.saturation_us <= 300.0


def test_electrodes_drift_between_sessions_not_within_one() -> None:
    p = draw("chronic_stroke", 2)
    assert p.session(0).muscles == p.muscles
    assert p.session(1).muscles["triceps"] != p.muscles["triceps"]
    assert p.session(1).muscles == p.session(1).muscles


def test_anthropometrics_follow_height() -> None:
    short = draw("unimpaired", 1, {"height_m": 1.55}).arm()
    tall = draw("unimpaired", 1, {"height_m": 1.90}).arm()
    assert tall.upper_arm_length_m / short.upper_arm_length_m == pytest.approx(1.90 / 1.55)
    assert short.upper_arm_length_m == pytest.approx(0.186 * 1.55)


def test_the_true_recruitment_is_not_the_form_the_identification_fits() -> None:
    truth = draw("unimpaired", 4).muscles["triceps"].muscle(fatigue=False)
    assert truth.recruitment_shape == "logistic"
    w = np.linspace(0.01, 0.99, 25)
    assert np.allclose(truth.recruitment(truth.inverse_recruitment(w)), w, atol=1e-9)
    u = staircase(20.0, 0.025, settling_time_s(2.7) / 4, max_us=280.0, seed=1)
    y = truth.isometric_response(u, 0.025)
    fit = fit_hammerstein(u, y, 0.025)
    err = identification_error(truth, fit.muscle(), 280.0)
    # noise-free data, yet the smoothstep cannot match the logistic: a real model error
    assert err.irc_error_percent > 0.5
    same_form = HammersteinMuscle.from_params(truth.params())
    assert identification_error(same_form, same_form).irc_error_percent == 0.0

"""``rehab bench sensitivity``: Morris screening, checked on known functions, then a
two-trajectory run of each station (the benchmark uses four)."""

from __future__ import annotations

import argparse
import json

import numpy as np
import pytest

from backend.bench_sensitivity import run_sensitivity
from backend.cli import main
from sim.analysis.sensitivity import PARAMETERS, morris, morris_trajectories


def test_trajectories_move_one_factor_at_a_time_inside_the_cube() -> None:
    points, steps = morris_trajectories(5, 3, levels=4, seed=7)
    assert points.shape == (3 * 6, 5)
    assert points.min() >= 0.0 and points.max() <= 1.0
    for t, moves in enumerate(steps):
        assert sorted(i for i, _ in moves) == list(range(5))  # every factor once
        for j, (i, d) in enumerate(moves):
            diff = points[t * 6 + j + 1] - points[t * 6 + j]
            assert abs(d) == pytest.approx(4 / 6)
            np.testing.assert_allclose(diff, np.eye(5)[i] * d, atol=1e-12)


def test_morris_recovers_the_effects_of_a_known_function() -> None:
    """Linear in x0 and x1 (exact effects 5 and -1, no spread), x2 inert, x3 interacts."""

    def f(x: np.ndarray) -> dict[str, float]:
        return {"y": 5.0 * x[0] - x[1] + 4.0 * x[3] * x[0]}

    res = morris(f, 4, 12, seed=3)["figures"]["y"]
    assert res["mu_star"][1] == pytest.approx(1.0) and res["sigma"][1] == pytest.approx(0.0)
    assert res["mu_star"][2] == 0.0
    assert res["mu_star"][0] > 5.0 and res["sigma"][0] > 0.0  # the interaction spreads x0's
    assert res["sigma"][3] > 0.0
    assert np.argmax(res["mu_star"]) == 0


def _run(station: str, trials: int, capsys: pytest.CaptureFixture[str]) -> dict:
    ns = argparse.Namespace(station=station, json=True, trajectories=2, sensitivity_trials=trials)
    assert run_sensitivity(ns) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["benchmark"] == f"sensitivity.{station}"
    return doc["metrics"]


def _check_structure(res: dict, station: str) -> None:
    names = [f.name for f in PARAMETERS[station]]
    assert [f["name"] for f in res["factors"]] == names
    assert res["evaluations"] == 2 * 2 * (len(names) + 1)
    for fig in res["figures"].values():
        assert fig["most_sensitive_to"] in names
        assert fig["range"][0] <= fig["range"][1]
        assert -1.0 <= fig["rank_spearman_across_seeds"] <= 1.0
        for seed in fig["seeds"]:
            assert sorted(v["rank"] for v in seed["factors"].values()) == list(
                range(1, len(names) + 1)
            )


def test_planar_hybrid_names_what_each_figure_hinges_on(
    capsys: pytest.CaptureFixture[str],
) -> None:
    res = _run("planar_hybrid", 1, capsys)
    _check_structure(res, "planar_hybrid")
    figs = res["figures"]
    assert set(figs) == {
        "robot_alone_fuzzy_path_error_cm",
        "passive_fuzzy_path_error_cm",
        "passive_pi_path_error_cm",
        "passive_pi_over_fuzzy",
        "active_10n_straight_path_error_cm",
    }
    # the PI/fuzzy ratio of Fig. 10 hinges on the K_s the paper does not give, on both seeds
    ratio = figs["passive_pi_over_fuzzy"]
    assert ratio["most_sensitive_to"] == "k_s_pi_n_per_m"
    assert ratio["top_factor_agrees_across_seeds"]
    assert ratio["range"][1] / ratio["range"][0] > 5.0
    # K_s does not reach the fuzzy controller: no effect on its robot-alone error
    robot = figs["robot_alone_fuzzy_path_error_cm"]["seeds"][0]["factors"]
    assert robot["k_s_pi_n_per_m"]["mu_star"] == 0.0


def test_planar_fes_runs_and_ranks(capsys: pytest.CaptureFixture[str]) -> None:
    res = _run("planar_fes", 2, capsys)
    _check_structure(res, "planar_fes")
    assert set(res["figures"]) == {"first_trial_rms_mm", "last_trial_rms_mm", "last_over_first"}


def test_exo3d_fes_learning_parameters_cannot_move_the_first_trial(
    capsys: pytest.CaptureFixture[str],
) -> None:
    res = _run("exo3d_fes", 2, capsys)
    _check_structure(res, "exo3d_fes")
    figs = res["figures"]
    assert set(figs) == {
        "first_trial_rms_shoulder_rad",
        "first_trial_rms_elbow_rad",
        "best_rms_shoulder_rad",
        "best_rms_elbow_rad",
    }
    # the ILC's gain, lead and filter act from the second trial on: no effect on the first
    # trial, an effect on the best one (the plant's parameters move both)
    for seed in figs["first_trial_rms_shoulder_rad"]["seeds"]:
        first = seed["factors"]
        for name in ("ilc_gain", "ilc_lead_samples", "ilc_cutoff_hz"):
            assert first[name]["mu_star"] == 0.0, name
        assert first["deltoid_peak_torque_nm"]["mu_star"] > 0.0
    best = figs["best_rms_shoulder_rad"]["seeds"][0]["factors"]
    assert best["ilc_gain"]["mu_star"] > 0.0


def test_an_unknown_or_missing_station_is_refused(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["bench", "sensitivity", "--station", "nope"]) == 2
    assert "--station must be one of" in capsys.readouterr().err
    assert main(["bench", "sensitivity"]) == 2

"""Cohort fidelity (issue 15): the tests on summary statistics, convergence, 3-patient cohorts."""

from __future__ import annotations

import itertools
import json
import math

import pytest
from scipy import stats

from sim.fidelity import cohort
from sim.fidelity.cohort import convergence_trial, share_test, value_in_ci, welch


def test_welch_on_summary_statistics_matches_scipy_and_its_ci_brackets_the_difference() -> None:
    res = welch(0.03, 0.01, 9, 0.148, 0.016, 9)
    ref = stats.ttest_ind_from_stats(0.03, 0.01, 9, 0.148, 0.016, 9, equal_var=False)
    assert res["p"] == pytest.approx(ref.pvalue) and res["t"] == pytest.approx(ref.statistic)
    assert res["difference"] == pytest.approx(-0.118)
    assert res["difference_ci_low"] < -0.118 < res["difference_ci_high"] < 0.0
    assert res["verdict"] == "disagree"
    # the CI excludes 0 exactly when p < 0.05
    same = welch(9.0, 5.0, 30, 9.41, 5.67, 18)
    assert same["verdict"] == "agree"
    assert same["difference_ci_low"] < 0.0 < same["difference_ci_high"]
    # Welch-Satterthwaite df: equal variances and n give 2 n - 2
    assert welch(1.0, 1.0, 10, 0.0, 1.0, 10)["df"] == pytest.approx(18.0)


def test_value_and_share_tests_use_the_95_percent_intervals() -> None:
    values = [4.0, 5.0, 6.0, 5.0, 4.5, 5.5]
    assert value_in_ci(values, 5.0)["verdict"] == "agree"
    assert value_in_ci(values, 3.2)["verdict"] == "disagree"
    # all 30 of 30: 1.0 is inside; 25 of 30: the exact upper bound is below 1
    assert share_test([True] * 30, 1.0)["verdict"] == "agree"
    low = share_test([True] * 25 + [False] * 5, 1.0)
    assert low["verdict"] == "disagree" and low["ci_high"] < 1.0


def test_convergence_is_within_ten_percent_of_the_final_rms_from_trial_n_on() -> None:
    # falls strictly over trials 1-5 but is still 20 % above the final RMS at trial 5:
    # the old "monotone over 1-5" rule said converged, this one says trial 8
    slow = [21.7, 17.4, 13.9, 11.1, 10.4, 8.3, 6.6, 5.1, 4.9, 4.7]
    assert all(b < a for a, b in itertools.pairwise(slow[:5]))
    assert convergence_trial(slow) == 8
    assert convergence_trial([10.0, 5.0, 5.2, 4.9, 5.0]) == 2
    assert convergence_trial([5.0, 5.0, 5.0]) == 1
    # a late excursion above 10 % moves n past it
    assert convergence_trial([9.0, 5.0, 5.0, 6.0, 5.0]) == 5


def test_run_cohort_refuses_bad_input() -> None:
    with pytest.raises(ValueError, match="no cohort benchmark"):
        cohort.run_cohort("nope", 3)
    with pytest.raises(ValueError, match="at least 2 patients"):
        cohort.run_cohort("planar_fes", 1)
    with pytest.raises(ValueError, match="unknown population preset"):
        cohort.run_cohort("planar_fes", 3, preset="nope")


def _check_figures(doc: dict[str, object], names: set[str]) -> None:
    metrics = doc["metrics"]
    assert isinstance(metrics, dict)
    assert names <= set(metrics)
    for name in names:
        fig = metrics[name]
        assert {"definition", "value", "sd", "ci_low", "ci_high", "paper", "verdict"} <= set(fig)
        assert fig["verdict"] in ("agree", "disagree", "no published value"), name
        assert {"samples", "trials", "paper"} <= set(fig["definition"]), name
        assert fig["ci_low"] <= fig["value"] <= fig["ci_high"], name
        assert fig["whole_trial"]["n"] == fig["n"], name
        if fig.get("test") == "welch":
            p = stats.ttest_ind_from_stats(
                *(
                    (fig["value"], fig["sd"], fig["n"])
                    if "patient0_trials_mean" not in fig
                    else (fig["patient0_trials_mean"], fig["patient0_trials_sd"], doc["trials"])
                ),
                fig["paper"],
                fig["paper_sd"],
                fig["paper_n"],
                equal_var=False,
            ).pvalue
            assert fig["p"] == pytest.approx(p), name
            assert fig["verdict"] == ("agree" if p >= 0.05 else "disagree"), name


def test_planar_fes_cohort_of_three() -> None:
    doc = cohort.run_cohort("planar_fes", 3, trials=6)
    assert doc["patients"] == 3 and doc["preset"] == "unimpaired"
    names = {f"table1_last_rms_mm_{c}" for c in ("slow_20", "slow_40", "fast_20", "fast_40")}
    names |= {
        "fig11_adjoint_converged_within_5_slow",
        "fig11_adjoint_converged_within_5_fast",
        "fig8_phase_lead_min_rms_mm",
        "fig8_lambda_sweep_best_last_rms_mm",
        "fig10_first_trial_peak_pulse_width_us",
    }
    _check_figures(doc, names)
    fig = doc["metrics"]["table1_last_rms_mm_slow_20"]
    assert fig["paper_n"] == 18 and fig["paper"] == 9.41
    # the wait adds samples of small error: movement-only RMS above the whole trial's
    assert fig["value"] > fig["whole_trial"]["value"]
    sweep = doc["metrics"]["fig8_lambda_sweep_best_last_rms_mm"]
    assert set(sweep["sweep"]) == {str(x) for x in cohort.LAMBDAS}


def test_planar_hybrid_cohort_of_three_through_the_cli(capsys: pytest.CaptureFixture[str]) -> None:
    from backend.cli import main

    assert main(["bench", "fidelity", "--station", "planar_hybrid", "--cohort", "1", "--json"]) == 2
    assert "at least 2 patients" in capsys.readouterr().err
    doc = cohort.run_cohort("planar_hybrid", 3, trials=3)
    names = {
        f"fig10_{m}_{c}_path_error_cm" for m in ("robot_alone", "passive") for c in ("fuzzy", "pi")
    }
    names |= {"fig12_circle_max_path_error_cm", "fig12_figure_eight_tangential_force_n"}
    names |= {
        f"fig10_{m}_speed_{f}_fuzzy_minus_pi"
        for m in ("robot_alone", "passive")
        for f in ("adjust_rate", "adjust_amplitude")
    }
    names |= {
        f"fig12_{s}_{f}"
        for s in ("circle", "figure_eight")
        for f in ("mean_speed_cm_s", "normal_force_at_reversals_ratio")
    }
    names |= {
        f"departure_feedforward_{m}_{c}_cm"
        for m in ("robot_alone", "passive")
        for c in ("fuzzy", "pi")
    }
    names |= {"fig9_force_loop_stable_range_vs_k_e"}
    names |= {
        f"departure_subject_reads_controller_index_{k}_cm"
        for k in ("active_left_oblique", "circle_ccw")
    }
    _check_figures(doc, names)
    m = doc["metrics"]
    # the feedforward off: the force loop alone holds less of the 10 N load
    ff = m["departure_feedforward_active_left_oblique_tangential_force_n"]
    assert ff["without_feedforward"]["value"] > ff["with_feedforward"]["value"]
    # Fig. 9 in station form: the simulated boundary within the analysis's stated tolerance,
    # the largest stable K_P falling as K_E grows
    fig9 = m["fig9_force_loop_stable_range_vs_k_e"]
    assert fig9["boundary_within_tolerance"] is True and fig9["verdict"] == "agree"
    grid = {row["k_e_n_per_m"]: row for row in fig9["grid"]}
    assert grid[30.0]["stable_simulated"] and not grid[3000.0]["stable_simulated"]
    fig = doc["metrics"]["fig10_robot_alone_fuzzy_path_error_cm"]
    assert fig["paper"] == 0.148 and fig["paper_n"] == 9
    assert 0.0 <= fig["share_of_patients_agreeing"] <= 1.0
    json.dumps(doc)  # the CLI prints it
    # the README table: where any tested figure disagrees, its first line says so
    table = cohort.markdown(doc).splitlines()
    verdicts = [m["verdict"] for m in doc["metrics"].values() if "verdict" in m]
    assert table[0].startswith("**We disagree") == ("disagree" in verdicts)
    assert sum(1 for line in table if line.startswith("| `")) == len(verdicts)


def test_exo3d_fes_cohort_of_three() -> None:
    doc = cohort.run_cohort("exo3d_fes", 3, trials=6)
    names = {
        f"table2_{s}_rms_{j}_rad_{t}"
        for s in ("best", "first6")
        for j in ("shoulder", "elbow")
        for t in ("front", "side")
    }
    names |= {
        f"fig21_newton_{t}_{j}_last_over_first"
        for t in ("long", "medium")
        for j in ("shoulder", "elbow")
    }
    names |= {f"fig21_newton_{t}_convergence_trial" for t in ("long", "medium")}
    _check_figures(doc, names)
    fig21 = doc["metrics"]["fig21_newton_long_shoulder_last_over_first"]
    assert len(fig21["by_trial"]) == doc["trials"]
    assert fig21["n"] == fig21["first_trial_rms_rad"]["n"] == doc["patients"]
    assert fig21["value"] > 0.0 and fig21["test"] == "our 95 % CI of the ratio wholly below 1"
    assert 1 <= doc["metrics"]["fig21_newton_long_convergence_trial"]["value"] <= doc["trials"]
    fig = doc["metrics"]["table2_best_rms_shoulder_rad_front"]
    assert fig["paper_n"] == 6 and math.isclose(fig["paper"], 0.2415)
    assert fig["value"] <= doc["metrics"]["table2_first6_rms_shoulder_rad_front"]["value"]


def test_the_guide_force_loop_switch_is_off_by_default_and_changes_the_trial() -> None:
    import numpy as np

    from sim.patient import ArmAnthropometrics
    from sim.protocol import PlanarHybridProtocol
    from sim.station import run_trial
    from sim.stations.planar_hybrid import PlanarHybridStation

    def trial(loop_on: bool) -> dict[str, np.ndarray]:
        protocol = PlanarHybridProtocol(trials=1, mode="robot_alone", trajectory="left_oblique")
        station = PlanarHybridStation(protocol, ArmAnthropometrics(), seed=1)
        assert station.guide_force_loop is False
        station.guide_force_loop = loop_on
        return run_trial(station, 0)[0].samples

    off, off_again, on = trial(False), trial(False), trial(True)
    n = min(off["x"].shape[0], on["x"].shape[0])
    assert np.array_equal(off["x"], off_again["x"])  # deterministic: the switch is the change
    assert not np.allclose(off["x"][:n], on["x"][:n], rtol=0.0, atol=1e-9)

"""`rehab bench fidelity`: the JSON document, paper 001's metric names, bad arguments."""

from __future__ import annotations

import json

import pytest

from backend.cli import main
from sim.fidelity import planar_hybrid

#: The names issue #4 asks of the planar_hybrid bench.
PLANAR_HYBRID_METRICS = {
    "robot_alone_fuzzy_path_error_cm",
    "robot_alone_pi_path_error_cm",
    "passive_fuzzy_path_error_cm",
    "passive_pi_path_error_cm",
    "active_10n_path_error_cm",
    "circle_max_path_error_cm",
    "figure_eight_max_path_error_cm",
    "tangential_force_error_n",
    "step_rise_time_fuzzy_s",
    "step_rise_time_pi_s",
    "step_overshoot_fuzzy_pct",
    "step_overshoot_pi_pct",
    "controller_tick_us",
    "trial_realtime_factor",
}


def test_planar_hybrid_bench_prints_every_metric_beside_the_paper(
    capsys: pytest.CaptureFixture[str],
) -> None:
    assert main(["bench", "fidelity", "--station", "planar_hybrid", "--json"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["benchmark"] == "fidelity.planar_hybrid"
    assert {"cpu", "python"} <= set(doc["machine"])
    metrics = doc["metrics"]
    _check_format(metrics, PLANAR_HYBRID_METRICS)
    assert all("paper" in metrics[name] for name in PLANAR_HYBRID_METRICS)
    # Fig. 10 side by side: ten trials each, the ratio next to the paper's
    for mode in ("robot_alone", "passive"):
        pi = metrics[f"{mode}_pi_path_error_cm"]
        assert pi["trials"] == planar_hybrid.TRIALS
        assert pi["ratio_to_fuzzy"] == pytest.approx(
            pi["value"] / metrics[f"{mode}_fuzzy_path_error_cm"]["value"], rel=0.01
        )
    assert metrics["passive_pi_path_error_cm"]["paper_ratio"] == pytest.approx(11.79)
    # the identification scan brackets the default K_s with values outside the paper's sd
    ident = metrics["pi_k_s_identified_n_per_m"]
    fits = {row["k_s_n_per_m"]: row["within_paper_sd"] for row in ident["scan"]}
    assert fits[ident["value"]] is True
    assert fits[min(fits)] is False and fits[max(fits)] is False
    # Fig. 9: the sampled loop turns unstable as K_E grows; the continuous check cannot
    sampled = metrics["stable_sampled"]
    assert "describing_function_stable_fraction" not in metrics
    assert sampled["by_k_e"]["30.0"] is True and sampled["by_k_e"]["3000.0"] is False
    assert 30.0 < sampled["boundary_k_e_n_per_m"] < 3000.0
    assert 0.0 < sampled["value"] < 1.0
    assert metrics["stable_continuous_describing_function"]["value"] == 1.0


#: The names issue #5 asks of the planar_fes bench (per condition where suffixed).
PLANAR_FES_METRICS = {
    f"{name}_{cond}"
    for name in (
        "adjoint_converged_within_5_share",
        "adjoint_last_rms_mm",
        "phase_lead_last_rms_mm",
        "phase_lead_min_rms_mm",
    )
    for cond in ("slow_20", "slow_40", "fast_20", "fast_40")
} | {
    "pulse_width_first_trial_us",
    "pulse_width_last_trial_us",
    "irc_identification_error_pct",
    "norm_optimal_update_ms",
    "trial_realtime_factor",
}

#: The names issue #6 asks of the exo3d_fes bench.
EXO3D_FES_METRICS = {
    "newton_trials_to_0_05_rad",
    "phase_lead_trials_to_0_05_rad",
    "newton_best_rms_shoulder_rad",
    "newton_best_rms_elbow_rad",
    "phase_lead_best_rms_shoulder_rad",
    "phase_lead_best_rms_elbow_rad",
    "newton_update_s",
    "trial_realtime_factor",
}


def _check_format(metrics: dict[str, dict[str, object]], names: set[str]) -> None:
    """The benchmark format: a number and its unit (``sd``, ``paper`` where they apply)."""
    assert set(metrics) >= names
    for name, m in metrics.items():
        assert isinstance(m["value"], int | float), name
        assert isinstance(m["unit"], str), name


def test_planar_fes_bench_has_the_metrics_of_its_issue() -> None:
    from sim.fidelity import planar_fes

    _check_format(planar_fes.run(subjects=2), PLANAR_FES_METRICS)


def test_exo3d_fes_bench_has_the_metrics_of_its_issue() -> None:
    from sim.fidelity import exo3d_fes

    _check_format(exo3d_fes.run(participants=1, trials=2, processes=1), EXO3D_FES_METRICS)


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["bench", "fidelity", "--json"], "give --station"),
        (["bench", "fidelity", "--station", "nope", "--json"], "no fidelity benchmark"),
    ],
)
def test_bench_fidelity_refuses_a_missing_or_unknown_station(
    argv: list[str], message: str, capsys: pytest.CaptureFixture[str]
) -> None:
    assert main(argv) == 2
    captured = capsys.readouterr()
    assert message in captured.err and captured.out == ""

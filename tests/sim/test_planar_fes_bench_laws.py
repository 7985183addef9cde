"""planar_fes benches: the baselines of ``sim/ilc_extra.py`` beside the paper's laws.

The benches' protocol fields select the laws they name (with their gains), and the
cohort rows of the baselines are computed from the patients' series by their definitions
(last trial, paired difference from adjoint, the 10 % convergence rule).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from sim.fidelity import planar_fes as bench
from sim.fidelity.cohort import convergence_trial
from sim.ilc_extra import PType, RobustNormOptimal
from sim.patient import ArmAnthropometrics
from sim.stations.planar_fes import NOMINAL_MUSCLE, PlanarFesStation

CONDS = [f"{s}_{a}" for s, a in bench.CONDITIONS]


def test_bench_protocols_select_the_baseline_laws_with_their_parameters() -> None:
    assert set(bench.BASELINE_LAWS) <= set(bench.LAWS)
    assert {"phase_lead", "adjoint", "norm_optimal"} <= set(bench.LAWS)  # the others stay
    for law, fields in bench.BASELINE_LAWS.items():
        protocol = bench._protocol(0, identification="never", ilc_law=law, **fields)
        station = PlanarFesStation(
            protocol,
            ArmAnthropometrics(),
            context={"muscle_model": {"params": NOMINAL_MUSCLE, "age_days": 0.0}},
        )
        built = station._law("a20_slow", 500)
        if law == "p_type":
            assert isinstance(built, PType) and built.gain == fields["ilc_gain"]
        else:
            assert isinstance(built, RobustNormOptimal)
            assert built.beta == fields["robust_beta"]
            assert built.inner.Q[0, 0] == fields["norm_optimal_q"]
        assert bench.BASELINE_DEFINITIONS[law]  # every baseline is defined for the JSON


def _series(rng: np.random.Generator, trials: int, start: float) -> dict[str, list[float]]:
    move = start * np.exp(-0.3 * np.arange(trials)) + rng.uniform(0.0, 1.0, trials)
    return {"movement": [float(x) for x in move], "whole": [float(x) * 0.9 for x in move]}


def test_cohort_baseline_figures_follow_their_definitions() -> None:
    rng = np.random.default_rng(0)
    trials = 7
    rows: list[dict[str, Any]] = []
    for k in range(5):
        row: dict[str, Any] = {"patient": k}
        for cond in CONDS:
            for law in ("adjoint", *bench.BASELINE_LAWS):
                row[f"{law}_{cond}"] = _series(rng, trials, 20.0 + k)
        rows.append(row)
    figs = bench.cohort_baseline_figures(rows, trials, "movement only")
    assert set(figs) == {f"{law}_last_rms_mm_{c}" for law in bench.BASELINE_LAWS for c in CONDS}
    for law in bench.BASELINE_LAWS:
        for cond in CONDS:
            fig = figs[f"{law}_last_rms_mm_{cond}"]
            last = [r[f"{law}_{cond}"]["movement"][-1] for r in rows]
            adj = [r[f"adjoint_{cond}"]["movement"][-1] for r in rows]
            assert fig["value"] == pytest.approx(np.mean(last))
            assert fig["sd"] == pytest.approx(np.std(last, ddof=1))
            assert fig["ci_low"] <= fig["value"] <= fig["ci_high"] and fig["n"] == 5
            assert fig["whole_trial"]["value"] == pytest.approx(0.9 * np.mean(last))
            assert fig["vs_adjoint_mm"]["value"] == pytest.approx(np.mean(last) - np.mean(adj))
            n_conv = [convergence_trial(r[f"{law}_{cond}"]["movement"]) for r in rows]
            assert fig["convergence_trial"]["value"] == pytest.approx(np.mean(n_conv))
            assert len(fig["by_trial"]) == trials
            assert fig["by_trial"][0] == pytest.approx(
                np.mean([r[f"{law}_{cond}"]["movement"][0] for r in rows])
            )
            assert fig["paper"] is None and fig["verdict"] == "no published value"
            assert {"paper", "law", "samples", "trials"} <= set(fig["definition"])
            assert bench.BASELINE_DEFINITIONS[law] == fig["definition"]["law"]

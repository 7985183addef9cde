"""One-joint force loop of paper 001 (Fig. 4, eq. 9) and its describing function (eqs. 10-13)."""

from __future__ import annotations

import numpy as np
import pytest

from sim.analysis.force_loop import (
    ForceLoopParams,
    describing_function,
    saturation_df,
    step_metrics,
    step_response,
)


def test_pi_step_settles_on_the_set_point() -> None:
    resp = step_response(fuzzy=False, duration_s=40.0)
    assert resp.force[-1] == pytest.approx(10.0, rel=0.02)


def test_fuzzy_tuner_makes_the_step_faster_with_less_overshoot() -> None:
    fuzzy = step_metrics(step_response(fuzzy=True))
    pi = step_metrics(step_response(fuzzy=False))
    assert fuzzy["rise_time_s"] < pi["rise_time_s"]
    assert fuzzy["overshoot_pct"] < pi["overshoot_pct"]


def test_disturbance_is_seeded_and_raises_the_error() -> None:
    a = step_response(disturbance_sd_nm=2.0, seed=3, duration_s=30.0)
    b = step_response(disturbance_sd_nm=2.0, seed=3, duration_s=30.0)
    np.testing.assert_array_equal(a.force, b.force)
    quiet = step_metrics(step_response(duration_s=30.0))["rms_error_late_n"]
    assert step_metrics(a)["rms_error_late_n"] > quiet


def test_fuzzy_tuner_lowers_the_error_under_gaussian_disturbance() -> None:
    """Fig. 8: with the tuner the loop holds the force better against a 2 Nm disturbance."""

    def late_rms(fuzzy: bool) -> float:
        runs = [
            step_response(fuzzy=fuzzy, disturbance_sd_nm=2.0, seed=s, duration_s=30.0)
            for s in range(6)
        ]
        return float(np.mean([step_metrics(r)["rms_error_late_n"] for r in runs]))

    assert late_rms(True) < 0.9 * late_rms(False)


def test_saturation_describing_function_of_eq13() -> None:
    assert saturation_df(2.0) == 1.0  # amplitude below the limit: linear
    assert saturation_df(1.0) == pytest.approx(1.0)
    # large amplitude: 4 S / (pi a) asymptotically
    assert saturation_df(0.001) == pytest.approx(4 * 0.001 / np.pi, rel=1e-3)


def test_describing_function_data_of_fig9() -> None:
    df = describing_function(contact_stiffnesses=(1.0, 5.0))
    assert np.asarray(df["n_re"]).shape == (13, 13)
    assert set(df["minus_inv_g"]) == {"1.0", "5.0"}  # type: ignore[arg-type]
    assert all(df["stable"].values())  # type: ignore[attr-defined]
    # a stiffer contact brings -1/G closer to the controller's curve (less margin)
    dist = df["min_distance"]
    assert dist["5.0"] < dist["1.0"]  # type: ignore[index]


def test_bad_parameters_are_refused() -> None:
    with pytest.raises(ValueError):
        ForceLoopParams(h11=-1.0)
    with pytest.raises(ValueError):
        step_response(disturbance_sd_nm=float("nan"))

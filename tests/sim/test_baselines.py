"""Fair baselines: planar_fes's P-type and robust norm-optimal ILC beside phase lead and
adjoint, the phase-lead condition on the true plant, and planar_hybrid's PI/PID rules."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim.ilc import NormOptimal, StateSpace
from sim.ilc_extra import (
    PType,
    RobustNormOptimal,
    compare_laws,
    per_patient_phase_lead,
    phase_lead_condition,
    true_plant,
)
from sim.patient import ArmAnthropometrics
from sim.protocol import PlanarFesProtocol
from sim.stations.planar_fes import PlanarFesStation


@pytest.fixture(scope="module")
def station() -> PlanarFesStation:
    return PlanarFesStation(PlanarFesProtocol(), ArmAnthropometrics(), seed=0)


def _first_order(pole: float = 0.9, gain: float = 1.0) -> StateSpace:
    return StateSpace([[pole]], [[gain * (1.0 - pole)]], [[1.0]], [[0.0]])


def test_p_type_is_phase_lead_without_lead() -> None:
    u, e = np.zeros(5), np.arange(5.0)
    np.testing.assert_allclose(PType(0.5).update(u, e), 0.5 * e)
    with pytest.raises(ValueError):
        PType(-1.0)
    with pytest.raises(ValueError):
        PType(1.0).update(np.zeros(3), np.zeros(4))


def test_robust_norm_optimal_is_the_norm_optimal_step_times_beta() -> None:
    a, b, c, d = _first_order().at(0)
    e = np.random.default_rng(0).standard_normal(30)
    u = np.zeros(30)
    full = NormOptimal(a, b, c, d, 10.0, 1.0, n_samples=30).update(u, e)
    relaxed = RobustNormOptimal(a, b, c, d, 10.0, 1.0, beta=0.4, n_samples=30).update(u, e)
    np.testing.assert_allclose(relaxed, 0.4 * full, atol=1e-12)
    with pytest.raises(ValueError):
        RobustNormOptimal(a, b, c, d, 10.0, 1.0, beta=0.0)


def test_the_relaxation_buys_robustness_to_a_gain_error() -> None:
    """True plant 3x the model: full norm-optimal overshoots (not monotone), beta=0.5 is not.

    ``||I - beta G_t L||`` is 1 at best here: with ``D = 0`` the first sample's
    error cannot be changed by any input.
    """
    nominal = _first_order()
    truth = _first_order(gain=3.0)
    a, b, c, d = nominal.at(0)
    g_true = truth.lifted(40)
    q = 1e3  # a tight (high-gain) design
    full = RobustNormOptimal(a, b, c, d, q, 1.0, beta=1.0, n_samples=40).monotone_on(g_true)
    half = RobustNormOptimal(a, b, c, d, q, 1.0, beta=0.5, n_samples=40).monotone_on(g_true)
    assert full > 1.5
    assert half <= 1.0 + 1e-9


def test_phase_lead_condition_is_the_published_inequality() -> None:
    plant = _first_order(0.5)  # P = 0.5 / (z - 0.5): one sample of delay
    # a lead of one sample cancels it: z P = 0.5 / (1 - 0.5 / z) has Re > 0 at every w,
    # so |1 - 0.2 z P| < 1 over the whole band
    cond = phase_lead_condition(plant, 0.2, 1, dt=0.025)
    assert cond["max_modulus"] < 1.0
    assert cond["first_violation_hz"] == math.inf
    # no lead: at Nyquist P = -1/3 and |1 + 0.2 / 3| > 1
    none = phase_lead_condition(plant, 0.2, 0, dt=0.025)
    assert none["max_modulus"] == pytest.approx(1.0 + 0.2 / 3.0, rel=1e-6)
    bad = phase_lead_condition(plant, 0.2, 10, dt=0.025)  # far more lead than lag
    assert bad["max_modulus"] > 1.0 and bad["first_violation_hz"] < 20.0


def test_true_plant_differs_from_the_nominal_and_the_condition_is_checked_on_it(
    station: PlanarFesStation,
) -> None:
    tp = true_plant(station)
    assert tp["gain_p10"] <= tp["gain_median"] <= tp["gain_p90"]
    assert tp["gain_median"] > 0
    true_cond = phase_lead_condition(tp["plant"], 0.2, 35, band_hz=2.0)
    nominal_cond = phase_lead_condition(tp["nominal"], 0.2, 35, band_hz=2.0)
    assert true_cond["max_modulus"] != pytest.approx(nominal_cond["max_modulus"], abs=1e-4)


def test_per_patient_phase_lead_condition_over_a_cohort() -> None:
    rows = per_patient_phase_lead("chronic_stroke", 3)
    assert len(rows) == 3
    for row in rows:
        for key in ("plant", "plant_low", "plant_high", "nominal"):
            assert 0.0 <= row[key]["fraction_below_one"] <= 1.0
        # paper 003's L = 0.2, lambda = 35 violates the condition somewhere below 2 Hz
        # on every true plant drawn (slowly: |.| < 1.1, the high-frequency growth the
        # paper notes), while holding over the low band the reference lives in
        assert not row["holds_in_band"]
        assert 1.0 < row["plant"]["max_modulus"] < 1.1
        assert row["plant"]["first_violation_hz"] > 0.3


def test_all_five_laws_learn_on_the_true_plant(station: PlanarFesStation) -> None:
    tp = true_plant(station)
    rms = compare_laws(tp["plant"], tp["nominal"], tp["reference"], trials=8)
    assert set(rms) == {"phase_lead", "p_type", "adjoint", "norm_optimal", "robust_norm_optimal"}
    for name, series in rms.items():
        assert len(series) == 8, name
        assert series[-1] < series[0], name
    # the relaxed norm-optimal learns more slowly than the full one on this plant
    assert rms["robust_norm_optimal"][2] > rms["norm_optimal"][2]


# ----------------------------------------------------------------- planar_hybrid
def test_the_rule_matches_the_fuzzy_controllers_small_error_slopes() -> None:
    from sim.analysis.baselines import fuzzy_small_error_gains, matched_gains
    from sim.control.hybrid import HybridGains

    g = HybridGains()
    fz = fuzzy_small_error_gains(g)
    # the rule table's slopes at the origin (Fig. 3(b): ZE row and column step by one label)
    assert fz["du_de"] == pytest.approx(1.0) and fz["du_dec"] == pytest.approx(1.0)
    assert fz["stiffness_n_per_m"] == pytest.approx(4.0 * 2.4 * 250.0)
    assert fz["damping_n_s_per_m"] == pytest.approx(4.0 * 2.8 * 250.0 * 0.02)
    m = matched_gains(g)
    assert m["pi"].kp == 0.6 and m["pi"].ki / m["pi"].kp == pytest.approx(0.1)
    assert m["pi"].kp * m["pi"].k_s_baseline == pytest.approx(fz["stiffness_n_per_m"])
    assert m["pid"].kd_position * m["pid"].k_s_baseline == pytest.approx(fz["damping_n_s_per_m"])
    # the fuzzy controller's own inputs are untouched by the rule
    assert m["pi"].k_s == g.k_s and m["pi"].position_error_scale == g.position_error_scale


def test_pid_controller_adds_damping_on_the_normal_error() -> None:
    from sim.control.hybrid import HybridController, HybridGains
    from sim.paths import planar_path
    from sim.plants.five_bar import FiveBarParams, inverse_kinematics

    robot = FiveBarParams()
    path = planar_path("straight", "cw")
    g = HybridGains(k_s_baseline=4000.0, kd_position=0.014, friction_b_f=0.0, friction_tau_c=0.0)
    th = inverse_kinematics(path.start + 0.002 * path.normals[0], robot)
    out = {}
    for name in ("pi", "pid"):
        ctl = HybridController(path, robot, name, g)  # type: ignore[arg-type]
        ctl.step(inverse_kinematics(path.start, robot), (0.0, 0.0), (0.0, 0.0), 0.0)
        out[name] = ctl.step(th, (0.0, 0.0), (0.0, 0.0), 0.0, force_loop=False).tau
    assert not np.allclose(out["pi"], out["pid"])  # the derivative of the 2 mm step
    with pytest.raises(ValueError):
        HybridController(path, robot, "pd")  # type: ignore[arg-type]


def test_fair_comparison_and_its_sensitivity_to_k_s() -> None:
    from sim.analysis.baselines import K_S_FACTORS, compare

    res = compare(trials=2, modes=("passive",))
    rows = res["modes"]["passive"]
    fuzzy = rows["fuzzy"]["mean_path_error_cm"]
    # the calibrated K_s (250 N/m) makes the PI 16x softer than the fuzzy controller:
    # its error ratio is large; at the rule's K_s the ratio falls near 1
    assert rows["pi_calibrated"]["ratio_to_fuzzy"] > 5.0
    assert 0.5 < rows["pi_rule"]["ratio_to_fuzzy"] < 2.0
    assert rows["pid_rule"]["mean_path_error_cm"] < rows["pi_rule"]["mean_path_error_cm"]
    scan = rows["pi_k_s_scan"]
    assert [s["k_s_n_per_m"] for s in scan] == pytest.approx(
        [res["k_s_rule_n_per_m"] * f for f in K_S_FACTORS]
    )
    errs = [s["mean_path_error_cm"] for s in scan]
    assert errs == sorted(errs, reverse=True)  # stiffer PI, smaller passive error
    assert errs[0] / errs[-1] > 5.0  # the ratio hinges on K_s
    assert fuzzy > 0

"""Paper 001's force loop with sampling (ZOH, 50 Hz) against the MuJoCo station's own loop.

The old continuous-time check (``describing_function(...)["stable"]``) says
"stable" at every contact stiffness; the station's PI loop at 50 Hz diverges
past a few hundred N/m. These tests compare each predictor with the simulated
station over a sweep of ``K_E`` and require the sampled analysis to agree and
the old check to fail the same comparison.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest

from sim.analysis.force_loop import ForceLoopParams, describing_function, step_response
from sim.analysis.sampled_stability import (
    BOUNDARY_TOLERANCE,
    analysis_stable,
    max_stable_kp,
    one_joint_spectral_radius,
    simulate_station_contact,
    simulated_stable,
    stability_boundary,
    station_spectral_radius,
)

SWEEP = (30.0, 100.0, 300.0, 1000.0, 2400.0)


@pytest.fixture(scope="module")
def simulated() -> dict[float, bool]:
    """The MuJoCo station's verdict per ``K_E`` of the sweep (no Coulomb, no compensation)."""
    return {k_e: simulated_stable(k_e) for k_e in SWEEP}


@pytest.fixture(scope="module")
def simulated_boundary() -> float:
    return stability_boundary(simulated_stable, 10.0, 1e4, rel_tol=0.03, n_scan=9)


def _mismatches(predict: Callable[[float], bool], simulated: dict[float, bool]) -> list[float]:
    return [k_e for k_e, ok in simulated.items() if predict(k_e) != ok]


def _old_check(k_e: float) -> bool:
    return bool(describing_function(contact_stiffnesses=(k_e,))["stable"][str(k_e)])  # type: ignore[index]


def test_the_simulated_station_loop_turns_unstable_as_the_contact_stiffens(
    simulated: dict[float, bool],
) -> None:
    assert simulated[30.0] and simulated[100.0] and simulated[300.0]
    assert not simulated[1000.0] and not simulated[2400.0]
    run = simulate_station_contact(1000.0, compensation=False, coulomb_nm=0.0)
    assert run.diverged and run.growth_per_s > 0.0


def test_the_sampled_analysis_matches_the_sweep_and_the_old_check_fails_it(
    simulated: dict[float, bool],
) -> None:
    assert _mismatches(analysis_stable, simulated) == []
    # the old continuous check: K_E cancels, so it is "stable" everywhere, 1e6 included
    assert _old_check(1e6)
    assert _mismatches(_old_check, simulated) == [1000.0, 2400.0]
    # the sampled analysis says unstable at 1e6
    assert station_spectral_radius(1e6, compensation=False) > 1.0


def test_predicted_and_simulated_boundaries_agree_within_the_stated_tolerance(
    simulated_boundary: float,
) -> None:
    predicted = stability_boundary(analysis_stable, 10.0, 1e4)
    assert 300.0 < simulated_boundary < 1000.0
    assert abs(predicted - simulated_boundary) / simulated_boundary < BOUNDARY_TOLERANCE
    assert predicted < simulated_boundary  # conservative: the station's integrator dissipates


def test_with_fine_integration_the_boundary_is_within_ten_percent() -> None:
    """RK4 at 1 ms removes the 4 ms implicit step's dissipation; the sensor lag is then 1 ms."""

    def sim(k_e: float) -> bool:
        run = simulate_station_contact(
            k_e, compensation=False, coulomb_nm=0.0, fine_integration=True
        )
        return not run.diverged

    def pred(k_e: float) -> bool:
        return station_spectral_radius(k_e, compensation=False, sensor_lag_s=0.001) < 1.0

    simulated = stability_boundary(sim, 10.0, 1e4, rel_tol=0.03, n_scan=9)
    predicted = stability_boundary(pred, 10.0, 1e4)
    assert abs(predicted - simulated) / simulated < 0.10


def test_the_stable_range_of_kp_shrinks_as_k_e_grows_fig9() -> None:
    k_es = (150.0, 600.0, 2400.0)
    predicted = [max_stable_kp(k, analysis_stable) for k in k_es]
    simulated = [
        max_stable_kp(k, simulated_stable, kp_lo=0.02, kp_hi=8.0, rel_tol=0.04, n_scan=7)
        for k in k_es
    ]
    assert predicted[0] > predicted[1] > predicted[2]
    assert simulated[0] > simulated[1] > simulated[2]
    for p, s in zip(predicted, simulated, strict=True):
        assert abs(p - s) / s < BOUNDARY_TOLERANCE


def test_one_joint_model_of_fig4_sampled_matches_its_own_simulation() -> None:
    """The paper's one-joint model (K_E in N/rad, no reaction): PI boundary near 25 N/rad."""

    def sim(k_e: float) -> bool:
        r = step_response(ForceLoopParams(k_e=k_e), fuzzy=False, duration_s=30.0)
        e = np.abs(r.force - 10.0)
        return bool(np.all(np.isfinite(e))) and e[-250:].max() < min(5.0, e[250:500].max())

    predicted = stability_boundary(lambda k: one_joint_spectral_radius(k) < 1.0, 0.1, 1e4)
    simulated = stability_boundary(sim, 0.1, 1e4)
    assert abs(predicted - simulated) / simulated < 0.10
    df = describing_function(contact_stiffnesses=(1.0, 100.0, 1e6))
    assert all(df["stable"].values())  # type: ignore[attr-defined]
    assert df["stable_sampled"] == {"1.0": True, "100.0": False, "1000000.0": False}


def test_full_friction_compensation_leaves_no_damping_along_the_path() -> None:
    """Compensating all the viscous friction cancels it: linearly unstable at any K_E.

    The analysis's ``compensation=True`` is that full compensation; the station
    compensates a quarter (``HybridGains.friction_viscous_share``, measured in
    tests/sim/test_planar_hybrid_friction_loop.py).
    """
    assert station_spectral_radius(30.0, compensation=True) > 1.0
    assert station_spectral_radius(30.0, compensation=False) < 1.0


def test_bad_input_is_refused() -> None:
    with pytest.raises(ValueError):
        station_spectral_radius(-1.0)
    with pytest.raises(ValueError):
        simulate_station_contact(0.0)
    with pytest.raises(ValueError):
        stability_boundary(lambda k: False, 1.0, 10.0)
    assert stability_boundary(lambda k: True, 1.0, 10.0) == math.inf

"""planar_hybrid: the force loop with the station's identified friction compensation.

Issue 15: with the identified friction compensated in full, the station's 50 Hz force
loop pushing on a contact spring diverged at K_E 30 and 300 N/m but held at 100, a
non-monotone boundary. The cause: the compensation cancels the joints' viscous damping
along the path (the fit is good: within a few per cent of the test's true friction), so
the linear sampled loop has no damping at any K_E (spectral radius above 1 from 30 N/m
up) and whether an oscillation grows is left to the robot's Coulomb friction, a slow
undamped oscillation at 30 N/m (envelope growth +0.03/s), decaying at 100, the sampled
loop's own divergence from about 150 N/m. The controller now compensates the viscous
friction on the joint speeds low-passed over 0.5 s (``HybridGains.friction_viscous_time_s``):
the steady motion's friction is still taken away, the damping at the loop's oscillation
frequencies stays.
"""

from __future__ import annotations

from dataclasses import replace

import pytest

from sim.analysis.sampled_stability import simulate_station_contact, station_spectral_radius
from sim.control.hybrid import HybridGains
from sim.patient import ArmAnthropometrics
from sim.protocol import PlanarHybridProtocol
from sim.stations.planar_hybrid import PlanarHybridStation


@pytest.fixture(scope="module")
def identified() -> HybridGains:
    """The gains a station gives its controller: friction from its own identification test."""
    protocol = PlanarHybridProtocol(trials=1, mode="robot_alone", trajectory="straight")
    station = PlanarHybridStation(protocol, ArmAnthropometrics(), seed=0)
    fit = station.friction_fit
    assert fit is not None
    b1, b2, c1, c2 = station._test_friction()
    # the fit is not the problem: within 5 % of the test's true friction
    assert fit.joint_b_f == pytest.approx((b1, b2), rel=0.05)
    assert fit.joint_tau_c == pytest.approx((c1, c2), rel=0.05)
    return station.controller.gains


def test_full_viscous_compensation_leaves_the_loop_undamped(identified: HybridGains) -> None:
    full = replace(identified, friction_viscous_time_s=0.0)
    verdicts = {
        k_e: simulate_station_contact(k_e, gains=full).diverged for k_e in (30.0, 100.0, 300.0)
    }
    assert verdicts == {30.0: True, 100.0: False, 300.0: True}  # the pattern
    # linearly no damping left at any K_E; uncompensated the loop is stable there
    for k_e in (30.0, 100.0, 300.0):
        assert station_spectral_radius(k_e, compensation=True) > 1.0
        assert station_spectral_radius(k_e, compensation=False) < 1.0


@pytest.mark.parametrize("controller", ["pi", "fuzzy"])
def test_the_station_loop_is_stable_at_30_100_300_with_identified_friction(
    identified: HybridGains, controller: str
) -> None:
    assert identified.friction_viscous_time_s == 0.5
    for k_e in (30.0, 100.0, 300.0):
        run = simulate_station_contact(k_e, gains=identified, controller=controller)
        assert not run.diverged, (k_e, run.growth_per_s)
        assert run.growth_per_s < -0.03


def test_the_boundary_is_monotone_and_near_the_uncompensated_limit(
    identified: HybridGains,
) -> None:
    """PI: stable up to 450 N/m, diverged from 600 (the uncompensated loop's sampled limit
    without Coulomb friction: 474 N/m predicted, 580 simulated)."""
    k_es = (100.0, 300.0, 450.0, 600.0, 1000.0, 2000.0)
    verdicts = [simulate_station_contact(k_e, gains=identified).diverged for k_e in k_es]
    assert verdicts == [False, False, False, True, True, True]


def test_the_share_is_bounded() -> None:
    with pytest.raises(ValueError):
        HybridGains(friction_viscous_share=1.5)
    with pytest.raises(ValueError):
        HybridGains(friction_viscous_share=-0.1)

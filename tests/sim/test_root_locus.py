"""Paper 001's Fig. 5 (root locus of the one-joint force loop against K_P at K_E = 1)."""

from __future__ import annotations

import cmath
import math

import numpy as np
import pytest

from sim.analysis.force_loop import ForceLoopParams
from sim.analysis.root_locus import (
    KI_OVER_KP,
    continuous_poles,
    fig5,
    root_locus,
    sampled_poles,
)

P = ForceLoopParams(k_e=1.0)


@pytest.mark.parametrize("kp", [1e-3, 0.6, 7.0, 500.0])
def test_continuous_poles_solve_the_characteristic_polynomial(kp: float) -> None:
    k = P.k_m * P.k_e
    for s in continuous_poles(P, kp):
        residual = P.h11 * s**3 + P.b_f * s**2 + k * kp * s + k * KI_OVER_KP * kp
        assert abs(residual) < 1e-8 * max(1.0, abs(s) ** 3)
    assert len(continuous_poles(P, kp)) == 3


def test_the_papers_claim_holds_in_continuous_time_exactly_below_the_routh_ratio() -> None:
    limit = P.b_f / P.h11
    below = root_locus(P, ratio=0.95 * limit)
    above = root_locus(P, ratio=1.05 * limit)
    assert below.continuous_stable.all()  # stable for every K_P > 0
    assert not above.continuous_stable.any()  # unstable for every K_P > 0
    assert root_locus(P).continuous_stable.all()  # the paper's 0.1


def test_sampling_bounds_the_stable_range_where_the_continuous_locus_does_not() -> None:
    f = fig5(P)
    kp_max = float(f["sampled_max_stable_kp"])  # type: ignore[arg-type]
    assert 0.6 < kp_max < math.inf
    assert np.all(np.abs(sampled_poles(P, 0.95 * kp_max)) < 1.0)
    assert np.any(np.abs(sampled_poles(P, 1.05 * kp_max)) > 1.0)
    assert f["verdict_continuous"] == "agree"
    assert str(f["verdict_sampled"]).startswith("disagree")
    # the stable range shrinks as K_E grows (Fig. 9's direction, here on the same model)
    stiffer = fig5(ForceLoopParams(k_e=10.0))
    assert float(stiffer["sampled_max_stable_kp"]) < kp_max  # type: ignore[arg-type]


def test_the_sampled_poles_tend_to_the_continuous_ones_as_the_period_shrinks() -> None:
    fast = ForceLoopParams(k_e=1.0, period_s=1e-4)
    s = sorted(continuous_poles(fast, 0.6), key=lambda c: (round(c.real, 3), c.imag))
    z = sorted(
        (cmath.log(c) / fast.period_s for c in sampled_poles(fast, 0.6)),
        key=lambda c: (round(c.real, 3), c.imag),
    )
    for a, b in zip(s, z, strict=True):
        assert abs(a - b) < 0.01 * abs(a)


def test_k_p_must_be_positive() -> None:
    with pytest.raises(ValueError, match="K_P"):
        root_locus(P, kp=[0.0, 1.0])

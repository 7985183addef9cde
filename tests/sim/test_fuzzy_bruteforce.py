"""Brute-force evaluation of paper 001's fuzzy rule tables against ``FuzzyController``.

The reference here is written from the paper's description alone: five triangular
memberships LN..LP centred at -2..2 (shoulders held at 1 beyond the outer
centres), every one of the 25 rules fired with strength ``min(mu_E, mu_EC)``
and the output the centre of gravity of the consequents' centres (eq. 7). It
does not use the controller's sparse two-membership shortcut. The same
reference with the product t-norm must disagree with the controller: the test
can tell the two apart.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pytest

from sim.control.fuzzy import (
    LABELS,
    POSITION_RULES,
    TUNER_I_RULES,
    TUNER_P_RULES,
    FuzzyController,
    FuzzyPITuner,
)

CENTRES = np.array([-2.0, -1.0, 0.0, 1.0, 2.0])


def triangle(x: float, k: int) -> float:
    """Membership of ``x`` in label ``k``: a triangle with feet at the neighbours' centres."""
    c = CENTRES[k]
    if k == 0 and x <= c:
        return 1.0
    if k == len(CENTRES) - 1 and x >= c:
        return 1.0
    left = CENTRES[k - 1] if k > 0 else c - 1.0
    right = CENTRES[k + 1] if k < len(CENTRES) - 1 else c + 1.0
    if left < x <= c:
        return (x - left) / (c - left)
    if c < x < right:
        return (right - x) / (right - c)
    return 0.0


def brute_force(
    rules: tuple[tuple[str, ...], ...],
    e: float,
    ec: float,
    tnorm: Callable[[float, float], float] = min,
) -> float:
    """All 25 rules, strength ``tnorm(mu_A(e), mu_B(ec))``, eq. (7) centre of gravity."""
    centre = {name: CENTRES[k] for k, name in enumerate(LABELS)}
    num = den = 0.0
    for i in range(5):
        for j in range(5):
            w = tnorm(triangle(e, i), triangle(ec, j))
            num += w * centre[rules[i][j]]
            den += w
    return num / den


def product(a: float, b: float) -> float:
    return a * b


def _points(n: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    inside = rng.uniform(-2.0, 2.0, size=(n, 2))
    outside = rng.uniform(-4.0, 4.0, size=(n // 4, 2))  # the shoulders, too
    return np.vstack([inside, outside])


@pytest.mark.parametrize(
    "rules", [POSITION_RULES, TUNER_P_RULES, TUNER_I_RULES], ids=["position", "tuner_p", "tuner_i"]
)
def test_controller_matches_brute_force_min_inference(rules: tuple[tuple[str, ...], ...]) -> None:
    flc = FuzzyController(rules)
    for e, ec in _points(400, seed=1):
        assert flc(float(e), float(ec)) == pytest.approx(
            brute_force(rules, float(e), float(ec)), abs=1e-12
        )


@pytest.mark.parametrize(
    "rules", [POSITION_RULES, TUNER_P_RULES, TUNER_I_RULES], ids=["position", "tuner_p", "tuner_i"]
)
def test_the_product_t_norm_would_fail_the_comparison(rules: tuple[tuple[str, ...], ...]) -> None:
    flc = FuzzyController(rules)
    diffs = [
        abs(flc(float(e), float(ec)) - brute_force(rules, float(e), float(ec), product))
        for e, ec in _points(400, seed=2)
    ]
    # min and product agree where one input sits on a centre; elsewhere they differ
    assert max(diffs) > 0.05
    assert sum(d > 1e-6 for d in diffs) > len(diffs) // 4


def test_tuner_gains_match_brute_force() -> None:
    """Eq. (8): K_P + K_P/2 u_P, K_I + K_I/2 u_I from the two tables at the scaled inputs."""
    tuner = FuzzyPITuner(0.6, 0.06, error_scale=1.5, change_scale=4.0)
    rng = np.random.default_rng(3)
    for error, change in rng.uniform(-2.0, 2.0, size=(200, 2)):
        e, ec = 1.5 * float(error), 4.0 * float(change)
        kp, ki = tuner.gains(float(error), float(change))
        assert kp == pytest.approx(0.6 + 0.3 * brute_force(TUNER_P_RULES, e, ec), abs=1e-12)
        assert ki == pytest.approx(0.06 + 0.03 * brute_force(TUNER_I_RULES, e, ec), abs=1e-12)


def test_a_wrong_rule_is_caught() -> None:
    """One consequent changed: the brute force of the printed table tells it apart."""
    changed = [list(r) for r in POSITION_RULES]
    changed[2][2] = "SP"  # E = ZE, EC = ZE should give ZE
    flc = FuzzyController(tuple(tuple(r) for r in changed))
    assert flc(0.1, -0.2) != pytest.approx(brute_force(POSITION_RULES, 0.1, -0.2), abs=1e-6)

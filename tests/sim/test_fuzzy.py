"""Fuzzy controllers of paper 001: eq. (7), the Fig. 3 rule table, the PI tuner (eq. 8)."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import pytest

from sim.control.fuzzy import (
    CENTRES,
    LABELS,
    POSITION_RULES,
    FuzzyController,
    FuzzyPITuner,
    position_controller,
    position_surface,
)


@pytest.mark.parametrize("i", range(5))
@pytest.mark.parametrize("j", range(5))
def test_single_rule_returns_its_consequent_centre_as_in_the_rule_table(i: int, j: int) -> None:
    flc = position_controller()
    expected = CENTRES[LABELS.index(POSITION_RULES[i][j])]
    assert flc(CENTRES[i], CENTRES[j]) == expected


def test_rule_table_is_the_papers() -> None:
    assert POSITION_RULES[0] == ("LN",) * 5
    assert POSITION_RULES[4] == ("LP",) * 5
    assert POSITION_RULES[2] == ("SN", "SN", "ZE", "SP", "SP")
    assert POSITION_RULES[1] == ("LN", "SN", "SN", "ZE", "ZE")
    assert POSITION_RULES[3] == ("ZE", "ZE", "SP", "SP", "LP")


def test_centre_of_gravity_of_two_rules_uses_min_strength() -> None:
    flc = position_controller()
    # E = 0.25 (ZE 0.75, SP 0.25), EC = 0 (ZE 1): rules ZE->ZE (w .75), SP->SP (w .25)
    assert flc(0.25, 0.0) == pytest.approx((0.75 * 0 + 0.25 * 1) / 1.0)
    # E = 0.5, EC = 0.5: ZE/ZE->ZE .5, ZE/SP->SP .5, SP/ZE->SP .5, SP/SP->SP .5
    assert flc(0.5, 0.5) == pytest.approx(0.75)


def test_inputs_beyond_the_universe_saturate_and_nan_is_not_propagated() -> None:
    flc = position_controller()
    assert flc(10.0, 0.0) == 2.0 and flc(-10.0, 3.0) == -2.0
    assert math.isfinite(flc(math.nan, 0.0))


def test_bad_rule_tables_are_refused() -> None:
    with pytest.raises(ValueError, match="5 x 5"):
        FuzzyController([("ZE",) * 5] * 4)
    with pytest.raises(ValueError, match="unknown label"):
        FuzzyController([("ZE",) * 4 + ("XX",)] * 5)


def test_surface_is_41_by_41_over_the_universe() -> None:
    surf = position_surface()
    assert len(surf["e"]) == 41 and surf["e"][0] == -2.0 and surf["e"][-1] == 2.0
    u = surf["u"]
    assert len(u) == 41 and all(len(row) == 41 for row in u)
    assert u[20][20] == 0.0 and u[0][0] == -2.0 and u[40][0] == 2.0


def test_rehab_fuzzy_surface_prints_the_surface() -> None:
    out = subprocess.run(
        [sys.executable, "-m", "backend.cli", "fuzzy-surface", "--json"],
        capture_output=True, text=True, check=True,
    )  # fmt: skip
    doc = json.loads(out.stdout)
    assert doc["u"] == position_surface()["u"]


def test_tuner_gains_saturate_at_twice_the_conventional_gains() -> None:
    tuner = FuzzyPITuner(0.6, 0.06)
    for e in (-5.0, -1.0, 0.0, 1.0, 5.0):
        for ec in (-5.0, 0.0, 5.0):
            kp, ki = tuner.gains(e, ec)
            assert 0.0 <= kp <= 1.2 + 1e-12 and 0.0 <= ki <= 0.12 + 1e-12
    assert FuzzyPITuner(0.6, 0.06).gains(5.0, 0.0)[0] == pytest.approx(1.2)


def test_tuner_off_is_the_conventional_pi_of_eq8() -> None:
    pi = FuzzyPITuner(0.6, 0.06, enabled=False)
    assert pi.step(2.0, 0.02) == pytest.approx(2.0 * 0.6 + 2.0 * 0.06 * 0.02)
    assert pi.step(2.0, 0.02) == pytest.approx(2.0 * 0.6 + 2 * 2.0 * 0.06 * 0.02)

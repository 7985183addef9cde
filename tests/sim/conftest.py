"""Shared fixtures for the simulation-library tests."""

from __future__ import annotations

import pytest

from sim.patient import ArmAnthropometrics
from sim.protocol import Exo3dFesProtocol


@pytest.fixture
def arm() -> ArmAnthropometrics:
    return ArmAnthropometrics()


@pytest.fixture
def short_protocol() -> Exo3dFesProtocol:
    """A quick protocol: 4 s movement, 1 s padding (6 s trials)."""
    return Exo3dFesProtocol(movement_s=4.0, padding_s=1.0)

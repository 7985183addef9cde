"""Station kinds and their protocols: ``make_station(kind, protocol, arm, seed, context)``."""

from __future__ import annotations

from typing import Any

from pydantic import BaseModel

from sim.patient import ArmAnthropometrics
from sim.protocol import Exo3dFesProtocol, PlanarFesProtocol, PlanarHybridProtocol
from sim.station import Station

__all__ = ["PROTOCOLS", "make_station"]

PROTOCOLS: dict[str, type[BaseModel]] = {
    "exo3d_fes": Exo3dFesProtocol,
    "planar_fes": PlanarFesProtocol,
    "planar_hybrid": PlanarHybridProtocol,
}


def make_station(
    kind: str,
    protocol: BaseModel,
    arm: ArmAnthropometrics,
    seed: int,
    context: dict[str, Any] | None = None,
) -> Station:
    """Build a station of ``kind`` for ``protocol`` (validated against ``PROTOCOLS[kind]``).

    ``context`` is what the application knows about the patient beyond the arm
    (see :class:`sim.station.Station`, "Optional hooks"); stations that need
    nothing ignore it.
    """
    if kind not in PROTOCOLS:
        raise ValueError(f"unknown station kind {kind!r}; known: {sorted(PROTOCOLS)}")
    expected = PROTOCOLS[kind]
    if not isinstance(protocol, expected):
        protocol = expected.model_validate(protocol.model_dump())
    if kind == "exo3d_fes":
        from sim.stations.exo3d_fes import Exo3dFesStation

        assert isinstance(protocol, Exo3dFesProtocol)
        return Exo3dFesStation(protocol, arm, seed)
    if kind == "planar_hybrid":
        from sim.stations.planar_hybrid import PlanarHybridStation

        assert isinstance(protocol, PlanarHybridProtocol)
        return PlanarHybridStation(protocol, arm, seed)
    if kind == "planar_fes":
        from sim.stations.planar_fes import PlanarFesStation

        assert isinstance(protocol, PlanarFesProtocol)
        return PlanarFesStation(protocol, arm, seed, context=context)
    raise AssertionError(f"unhandled station kind {kind!r}")  # pragma: no cover

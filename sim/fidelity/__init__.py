"""Reproduction benchmarks: each station's figures beside the published ones.

``run(station)`` imports ``sim.fidelity.<station>`` and calls its
``run() -> dict[str, dict]``, which returns metrics in the benchmark format
``{"NAME": {"value": ..., "unit": ..., "sd": ..., "paper": ...}}`` (a number and its unit;
``sd`` and ``paper``, the published figure, where they apply; see docs/CONTRIBUTING.md).
A station registers itself by adding its module name to ``STATIONS``.

:mod:`sim.fidelity.cohort` runs every published figure of a station on N virtual
patients by the paper's own definition (``rehab bench fidelity --station KIND
--cohort N --json``), with the test fixed before the run and an agree / disagree
verdict per figure.
"""

from __future__ import annotations

import importlib
from typing import Any

__all__ = ["STATIONS", "run"]

#: station kinds with a fidelity benchmark (module ``sim.fidelity.<kind>``)
STATIONS: list[str] = ["planar_hybrid", "planar_fes", "exo3d_fes"]


def run(station: str, **options: Any) -> dict[str, dict[str, Any]]:
    """Run the fidelity benchmark of ``station`` and return its metrics."""
    if station not in STATIONS:
        known = ", ".join(STATIONS) or "none yet"
        raise ValueError(f"no fidelity benchmark for station {station!r} (known: {known})")
    module = importlib.import_module(f"sim.fidelity.{station}")
    metrics: dict[str, dict[str, Any]] = module.run(**options)
    return metrics

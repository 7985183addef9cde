"""The built-in station kinds: one module each, registered by one line of ``BUILT_IN``.

A kind's module defines its station (a :class:`sim.station.BaseStation`) and its
declaration ``KIND`` (a :class:`sim.kinds.StationKind`). Look kinds up with
:func:`sim.kinds.get_kind` / :func:`sim.kinds.make_station`, which also load plugins.
"""

from __future__ import annotations

import importlib

from sim.kinds import get_kind, kinds, make_station, register

__all__ = ["BUILT_IN", "get_kind", "kinds", "make_station"]

#: the built-in kinds, by module name under ``sim.stations``
BUILT_IN: tuple[str, ...] = ("exo3d_fes", "planar_fes", "planar_hybrid")

for _name in BUILT_IN:
    register(importlib.import_module(f"sim.stations.{_name}").KIND)

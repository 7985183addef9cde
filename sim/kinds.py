"""Station kinds: each one registered declaration of what a station is and emits.

A :class:`StationKind` names the kind, its protocol class, how to build its
station and its session plan, and everything it emits: its metrics (unit, label,
meaning), its commands and its telemetry channels (kept apart), its sample
columns, its unassisted-tracking tasks and its stimulated muscles. The backend,
the reports and the dashboard (through the API) read these declarations, never a
station's metric names.

The built-in kinds are listed in :mod:`sim.stations`. More kinds come from
plugins, imported by every process that looks a kind up (the API, the worker and
each session process):

- the modules named in the environment variable ``REHAB_STATION_PLUGINS``
  (comma-separated), and
- the Python entry points of the group ``rehab.stations``.

A plugin module registers its kinds with :func:`register` when imported, or
exposes them as ``KINDS`` (or one as ``KIND``); an entry point may also name a
:class:`StationKind` object itself.
"""

from __future__ import annotations

import importlib
import os
import threading
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from importlib import metadata
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from sim.patient import ArmAnthropometrics
    from sim.protocol import BaseProtocol
    from sim.station import BaseStation, TrialPlan

__all__ = [
    "PLUGINS_ENV",
    "PLUGIN_GROUP",
    "Quantity",
    "StationKind",
    "get_kind",
    "kinds",
    "make_station",
    "register",
]

PLUGINS_ENV = "REHAB_STATION_PLUGINS"
PLUGIN_GROUP = "rehab.stations"


@dataclass(frozen=True)
class Quantity:
    """A named number a kind emits: a trial metric, a command or a telemetry channel."""

    name: str
    unit: str  # SI-style symbol ("mm", "rad", "us", "N", "1" for a ratio)
    label: str  # what a therapist reads ("RMS error, elbow")
    meaning: str = ""  # the definition: samples, window, equation
    #: what a report reads it as, one of :data:`ROLES` ("" for none)
    role: str = ""

    def __post_init__(self) -> None:
        if self.role and self.role not in ROLES:
            raise ValueError(f"{self.name}: role must be one of {ROLES}, got {self.role!r}")


#: what a metric means to the progress report: the mean and the peak stimulation of a
#: trial (per muscle), the muscle's fitness at the end (1 = rested), the help the robot gave
ROLES: tuple[str, ...] = ("mean_pulse_width", "peak_pulse_width", "fitness", "assistance")


def quantities(*rows: tuple[str, ...]) -> tuple[Quantity, ...]:
    """``Quantity`` rows from tuples ``(name, unit, label[, meaning[, role]])``."""
    return tuple(Quantity(*row) for row in rows)


#: builds a station: (protocol, arm, seed, *, context) -> station; each kind's own
#: protocol class is its first argument, so the parameters are not spelled out
StationFactory = Callable[..., "BaseStation"]
#: the session plan before a station is built: (protocol, context) -> plan
PlanFunction = Callable[..., "list[TrialPlan]"]


@dataclass(frozen=True)
class StationKind:
    """One station kind, declared once.

    Parameters
    ----------
    name : str
        The kind's key (``planar_fes``), stored with every session.
    title : str
        One line for a therapist.
    protocol : type
        Its protocol, a :class:`sim.protocol.BaseProtocol`.
    factory : callable
        ``factory(protocol, arm, seed, *, context) -> BaseStation`` (usually the
        station class itself); ``context`` is
        what the application knows of the patient beyond the arm (a stored muscle
        model, the recovery state); a kind ignores keys it does not use.
    plan : callable
        ``plan(protocol, context) -> list[TrialPlan]``: the session's trials, the
        same list the station runs (the API sizes a session with it).
    error_unit : str
        Unit of the headline tracking error.
    metrics, commands, telemetry : tuple of Quantity
        What its trials and ticks emit.
    samples : mapping
        Sample column -> (unit, description), the station's ``sample_schema``.
    unassisted_tasks : mapping
        Task key -> title of its unassisted-tracking tests (empty when it has none).
    muscles : tuple of str
        The muscles it stimulates (an identified model is stored per muscle).
    """

    name: str
    title: str
    protocol: type[BaseProtocol]
    factory: StationFactory
    plan: PlanFunction
    error_unit: str
    metrics: tuple[Quantity, ...]
    commands: tuple[Quantity, ...]
    telemetry: tuple[Quantity, ...]
    samples: Mapping[str, tuple[str, str]]
    unassisted_tasks: Mapping[str, str] = field(default_factory=dict)
    muscles: tuple[str, ...] = ()

    def metric(self, name: str) -> Quantity | None:
        """The declaration of metric ``name``, or None."""
        return next((m for m in self.metrics if m.name == name), None)

    def metrics_with_role(self, role: str) -> tuple[str, ...]:
        """Names of the metrics that play ``role`` (see :data:`ROLES`)."""
        return tuple(m.name for m in self.metrics if m.role == role)

    def build(
        self,
        protocol: BaseProtocol | Mapping[str, Any],
        arm: ArmAnthropometrics,
        *,
        seed: int | None = None,
        context: Mapping[str, Any] | None = None,
    ) -> BaseStation:
        """A station for ``protocol`` (validated); ``seed`` defaults to the protocol's."""
        valid = self.validate(protocol)
        return self.factory(valid, arm, int(valid.seed if seed is None else seed), context=context)

    def validate(self, protocol: BaseProtocol | Mapping[str, Any]) -> BaseProtocol:
        if isinstance(protocol, self.protocol):
            return protocol
        data = protocol if isinstance(protocol, Mapping) else protocol.model_dump()
        return self.protocol.model_validate(data)

    def planned(
        self, protocol: BaseProtocol | Mapping[str, Any], context: Mapping[str, Any] | None = None
    ) -> list[TrialPlan]:
        """The session plan of ``protocol`` (what the station will run)."""
        return self.plan(self.validate(protocol), context or {})


_registry: dict[str, StationKind] = {}
_loaded = False
_load_lock = threading.RLock()


def register(kind: StationKind) -> StationKind:
    """Add ``kind`` (a second kind of the same name is refused); returns it."""
    with _load_lock:
        existing = _registry.get(kind.name)
        if existing is not None and existing is not kind:
            raise ValueError(f"station kind {kind.name!r} is registered twice")
        _registry[kind.name] = kind
    return kind


def _register_from(obj: Any, origin: str) -> None:
    if isinstance(obj, StationKind):
        register(obj)
        return
    found = list(getattr(obj, "KINDS", ()))
    single = getattr(obj, "KIND", None)
    if single is not None:
        found.append(single)
    for kind in found:
        if not isinstance(kind, StationKind):
            raise TypeError(f"{origin}: {kind!r} is not a StationKind")
        register(kind)


def _load() -> None:
    global _loaded
    with _load_lock:
        if _loaded:
            return
        _loaded = True  # set first: a plugin may look kinds up while it registers
        try:
            import sim.stations  # noqa: F401  (the built-in kinds register on import)

            names = [n.strip() for n in os.environ.get(PLUGINS_ENV, "").split(",") if n.strip()]
            for name in names:
                try:
                    module = importlib.import_module(name)
                except ImportError as exc:
                    raise RuntimeError(f"{PLUGINS_ENV}: cannot import {name!r}: {exc}") from exc
                _register_from(module, name)
            for entry in metadata.entry_points(group=PLUGIN_GROUP):
                _register_from(entry.load(), f"entry point {entry.name}")
        except BaseException:
            _loaded = False  # every later lookup fails the same way, never a partial registry
            raise


def kinds() -> dict[str, StationKind]:
    """Every registered kind, by name (built-ins and plugins)."""
    _load()
    return dict(_registry)


def get_kind(name: str) -> StationKind:
    """The kind ``name``; ``KeyError`` naming the known ones when there is none."""
    _load()
    try:
        return _registry[name]
    except KeyError:
        raise KeyError(
            f"unknown station kind {name!r}; known: {', '.join(sorted(_registry))}"
        ) from None


def make_station(
    kind: str,
    protocol: BaseProtocol | Mapping[str, Any],
    arm: ArmAnthropometrics,
    seed: int | None = None,
    context: Mapping[str, Any] | None = None,
) -> BaseStation:
    """Build a station of ``kind``: the registry's lookup, then its factory."""
    return get_kind(kind).build(protocol, arm, seed=seed, context=context)

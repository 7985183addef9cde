"""Clinical presets of each station kind, and which protocol fields a therapist sets.

A :class:`Preset` is a named, complete-enough protocol a therapist starts from
("Reach forward, 80 %, phase-lead, 10 trials"); the protocol's other fields keep
their defaults. :data:`CLINICAL_FIELDS` names, per kind, the protocol fields that
are clinical choices (task, reach or difficulty, trials, assistance, rest,
unassisted tracking); every other field of a kind's protocol is a controller or
research parameter, and :data:`SIMULATION_FIELDS` are the virtual patient's own.
The dashboard shows the clinical fields and folds the rest away.

Each preset is validated against its kind's protocol class
(``tests/sim/test_presets.py``).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from pydantic import BaseModel

from sim.protocol import (
    SIMULATION_GROUP,
    Exo3dFesProtocol,
    PlanarFesProtocol,
    PlanarHybridProtocol,
)

__all__ = [
    "CLINICAL_FIELDS",
    "PRESETS",
    "SIMULATION_FIELDS",
    "Preset",
    "presets_for",
    "simulation_fields",
]


@dataclass(frozen=True)
class Preset:
    """A named clinical starting point: ``protocol`` holds the fields it sets."""

    name: str  # key, unique within its kind
    title: str  # what a therapist reads
    kind: str
    protocol: Mapping[str, Any] = field(default_factory=dict)


#: Per kind, the protocol fields a therapist chooses, in the order they are shown.
CLINICAL_FIELDS: dict[str, tuple[str, ...]] = {
    "exo3d_fes": (
        "task",
        "reach_fraction",
        "trials",
        "algorithm",
        "support_fraction",
        "rest_s",
        "unassisted_tracking",
        "max_pulse_width_us",
    ),
    "planar_fes": (
        "tasks",
        "trials",
        "assist_as_needed",
        "target_error_mm",
        "rest_s",
        "unassisted_tracking",
        "max_pulse_width_us",
    ),
    "planar_hybrid": (
        "trajectory",
        "direction",
        "mode",
        "load_n",
        "load_kind",
        "speed_m_s",
        "trials",
        "rest_s",
    ),
}


def simulation_fields(protocol: type[BaseModel]) -> tuple[str, ...]:
    """The fields of a protocol class its schema marks ``group: simulation``, in its order.

    The mark (:data:`sim.protocol.SIMULATION_GROUP`) is the one source: the dashboard's
    start form reads it from the JSON schema, :data:`SIMULATION_FIELDS` from here.
    """
    return tuple(
        name
        for name, info in protocol.model_fields.items()
        if isinstance(info.json_schema_extra, Mapping)
        and info.json_schema_extra.get("group") == SIMULATION_GROUP["group"]
    )


#: Per kind, the virtual patient's own parameters (when its protocol still has them): the
#: fields its protocol's schema marks ``group: simulation``, derived, never listed twice.
SIMULATION_FIELDS: dict[str, tuple[str, ...]] = {
    "exo3d_fes": simulation_fields(Exo3dFesProtocol),
    "planar_fes": simulation_fields(PlanarFesProtocol),
    "planar_hybrid": simulation_fields(PlanarHybridProtocol),
}

PRESETS: tuple[Preset, ...] = (
    Preset(
        "reach_front_80_phase_lead",
        "Reach forward, 80 %, phase-lead, 10 trials",
        "exo3d_fes",
        {
            "task": "front",
            "reach_fraction": 0.8,
            "algorithm": "phase_lead",
            "trials": 10,
            "unassisted_tracking": True,
        },
    ),
    Preset(
        "reach_side_60_phase_lead",
        "Reach to the side, 60 %, phase-lead, 8 trials",
        "exo3d_fes",
        {"task": "side", "reach_fraction": 0.6, "algorithm": "phase_lead", "trials": 8},
    ),
    Preset(
        "reach_between_100_newton",
        "Reach between, full reach, Newton, 10 trials",
        "exo3d_fes",
        {"task": "between", "reach_fraction": 1.0, "algorithm": "newton", "trials": 10},
    ),
    Preset(
        "lines_slow_20_40",
        "Lines at 20° and 40°, slow, 6 trials",
        "planar_fes",
        {
            "tasks": [{"angle_deg": 20, "speed": "slow"}, {"angle_deg": 40, "speed": "slow"}],
            "trials": 6,
            "unassisted_tracking": True,
        },
    ),
    Preset(
        "lines_fast_20",
        "Line at 20°, fast, 4 trials",
        "planar_fes",
        {"tasks": [{"angle_deg": 20, "speed": "fast"}], "trials": 4},
    ),
    Preset(
        "oblique_active_resist",
        "Left oblique line, active against 10 N, 5 trials",
        "planar_hybrid",
        {
            "trajectory": "left_oblique",
            "mode": "active",
            "load_n": 10.0,
            "load_kind": "resist",
            "trials": 5,
        },
    ),
    Preset(
        "circle_passive",
        "Circle, passive (robot guides), 3 trials",
        "planar_hybrid",
        {"trajectory": "circle", "mode": "passive", "trials": 3},
    ),
)


def presets_for(kind: str) -> list[Preset]:
    """The presets of ``kind``, in their declared order (empty for an unknown kind)."""
    return [p for p in PRESETS if p.kind == kind]

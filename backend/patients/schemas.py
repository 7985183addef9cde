"""Patient bodies: create, update, read, list.

Segment lengths not measured are derived from height with the anthropometric ratios
of Winter / de Leva (upper arm 0.186 H, forearm 0.146 H, hand 0.108 H; docs/MODELS.md),
or from a population mean height when height is unknown, and marked ``*_estimated``.
"""

from __future__ import annotations

from datetime import date, datetime
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator, model_validator

Side = Literal["left", "right"]
Sex = Literal["female", "male", "other", "unknown"]
StrokeType = Literal["ischemic", "hemorrhagic", "unknown"]
#: ISO date strings arrive as JSON text; every other field is strict
LaxDate = Annotated[date, Field(strict=False)]
_STRICT = ConfigDict(extra="forbid", allow_inf_nan=False, str_strip_whitespace=True, strict=True)

Height = Annotated[float, Field(ge=1.2, le=2.3, description="standing height, m")]
Mass = Annotated[float, Field(ge=25, le=300, description="body mass, kg")]
UpperArm = Annotated[float, Field(ge=0.15, le=0.50, description="m; derived when null")]
Forearm = Annotated[float, Field(ge=0.15, le=0.45, description="m; derived when null")]
Hand = Annotated[float, Field(ge=0.10, le=0.30, description="m; derived when null")]
PulseWidth = Annotated[
    int, Field(ge=1, le=300, description="stimulation limit for this patient, us (<= 300)")
]
Notes = Annotated[str, Field(max_length=5000, description="clinical notes; no names")]
BirthYear = Annotated[int, Field(ge=1900, le=2100)]
#: a simulated patient's virtual patient (sim.population): preset, seed and overrides
PopulationPreset = Literal["unimpaired", "chronic_stroke"]
PopulationSeed = Annotated[
    int, Field(ge=0, le=2**31 - 1, description="seed of the simulated patient's draw")
]
PopulationOverrides = Annotated[
    dict[str, Any],
    Field(description="parameters fixed instead of drawn (sim.population.draw overrides)"),
]


def _not_in_future(v: date | None) -> date | None:
    if v is not None and v > date.today():
        raise ValueError("stroke_date is in the future")
    return v


def check_population(
    preset: str | None, seed: int | None, overrides: dict[str, Any] | None
) -> None:
    """A simulated patient needs a preset and a seed; the draw must succeed (ValueError)."""
    if preset is None:
        if seed is not None or overrides:
            raise ValueError("population_seed and population_overrides need a population_preset")
        return
    if seed is None:
        raise ValueError("a population_preset needs a population_seed")
    from sim.population import draw

    draw(preset, seed, overrides or {})


class PatientCreate(BaseModel):
    model_config = ConfigDict(
        **_STRICT,
        json_schema_extra={
            "examples": [
                {
                    "code": "P-0042",
                    "affected_side": "left",
                    "sex": "female",
                    "birth_year": 1958,
                    "stroke_type": "ischemic",
                    "stroke_date": "2025-11-02",
                    "height_m": 1.68,
                }
            ]
        },
    )
    code: str = Field(
        min_length=1,
        max_length=40,
        pattern=r"^[A-Za-z0-9._-]+$",
        description="pseudonymous code, unique within the site, no names",
    )
    affected_side: Side
    sex: Sex | None = None
    birth_year: BirthYear | None = None
    dominant_side: Side | None = None
    stroke_type: StrokeType | None = None
    stroke_date: LaxDate | None = None
    height_m: Height | None = None
    mass_kg: Mass | None = None
    upper_arm_length_m: UpperArm | None = None
    forearm_length_m: Forearm | None = None
    hand_length_m: Hand | None = None
    max_pulse_width_us: PulseWidth = 300
    notes: Notes = ""
    population_preset: PopulationPreset | None = None
    population_seed: PopulationSeed | None = None
    population_overrides: PopulationOverrides | None = None

    _stroke = field_validator("stroke_date")(_not_in_future)

    @model_validator(mode="after")
    def _population(self) -> PatientCreate:
        check_population(self.population_preset, self.population_seed, self.population_overrides)
        return self


class PatientUpdate(BaseModel):
    model_config = _STRICT
    affected_side: Side | None = None
    sex: Sex | None = None
    birth_year: BirthYear | None = None
    dominant_side: Side | None = None
    stroke_type: StrokeType | None = None
    stroke_date: LaxDate | None = None
    height_m: Height | None = None
    mass_kg: Mass | None = None
    upper_arm_length_m: UpperArm | None = None
    forearm_length_m: Forearm | None = None
    hand_length_m: Hand | None = None
    max_pulse_width_us: PulseWidth | None = None
    notes: Notes | None = None
    population_preset: PopulationPreset | None = None
    population_seed: PopulationSeed | None = None
    population_overrides: PopulationOverrides | None = None

    _stroke = field_validator("stroke_date")(_not_in_future)


class PatientRead(BaseModel):
    model_config = ConfigDict(from_attributes=True)
    id: int
    site_id: int
    code: str
    sex: Sex | None
    birth_year: int | None
    affected_side: Side
    dominant_side: Side | None
    stroke_type: StrokeType | None
    stroke_date: date | None
    height_m: float | None
    mass_kg: float | None
    upper_arm_length_m: float
    forearm_length_m: float
    hand_length_m: float
    upper_arm_estimated: bool
    forearm_estimated: bool
    hand_estimated: bool
    max_pulse_width_us: int
    notes: str | None = Field(description="null for researchers (pseudonymised view)")
    population_preset: str | None = Field(
        default=None, description="simulated patient: sim.population preset (null otherwise)"
    )
    population_seed: int | None = None
    population_overrides: dict[str, Any] | None = None
    archived_at: datetime | None
    created_at: datetime


class PatientList(BaseModel):
    data: list[PatientRead]
    count: int

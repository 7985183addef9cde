"""Session protocols: the therapist-configurable parameters of each station kind."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

__all__ = ["Exo3dFesProtocol"]


class Exo3dFesProtocol(BaseModel):
    """Protocol of the ``exo3d_fes`` station (paper 003, 3-D system)."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, frozen=True)

    trials: int = Field(5, ge=1, le=100, description="Number of trials in the session.")
    task: Literal["front", "side"] = Field(
        "front",
        description="End point: maximal reach in front of the patient or to the affected side.",
    )
    reach_fraction: float = Field(
        0.8,
        ge=0.6,
        le=1.0,
        description="Fraction of the distance from the start point to the maximal reach point.",
    )
    movement_s: float = Field(
        10.0,
        ge=2.0,
        le=30.0,
        description="Duration of the reaching movement (third-order ramp), s.",
    )
    padding_s: float = Field(
        2.0, ge=0.0, le=10.0, description="Still reference before and after the movement, s."
    )
    ilc_gain: float = Field(
        1.0,
        ge=0.0,
        le=2.0,
        description="Phase-lead ILC learning gain L (eq. 9 of paper 003), dimensionless.",
    )
    ilc_lead_samples: int = Field(
        8,
        ge=0,
        le=200,
        description="Phase lead lambda of the ILC update, samples at 40 Hz.",
    )
    max_pulse_width_us: float = Field(
        300.0,
        gt=0.0,
        le=300.0,
        description="Patient's maximum stimulation pulse width, us (never above 300).",
    )
    support_fraction: float = Field(
        0.5,
        ge=0.0,
        le=1.0,
        description="Fraction of the arm's gravity torque carried by the exoskeleton springs.",
    )
    impairment: float = Field(
        0.5,
        ge=0.0,
        le=1.0,
        description="Virtual patient's impairment of shoulder flexion and elbow extension, 0-1.",
    )
    rest_s: float = Field(2.0, ge=0.0, le=120.0, description="Rest between trials, s.")
    seed: int = Field(0, ge=0, description="Seed of the virtual patient's randomness.")

"""Session protocols: the therapist-configurable parameters of each station kind."""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationInfo, field_validator
from pydantic.config import JsonDict

__all__ = [
    "SIMULATION_GROUP",
    "BaseProtocol",
    "Exo3dFesProtocol",
    "PlanarFesProtocol",
    "PlanarHybridProtocol",
    "PlanarTask",
]


#: largest seed a protocol takes (numpy's 32-bit seed range; also exact in JSON)
SEED_MAX = 2**32 - 1

#: unit suffixes of field names and how a form writes them (longest first)
_UNITS: tuple[tuple[str, str], ...] = (
    ("_nm_per_rad", "Nm/rad"),
    ("_m_s", "m/s"),
    ("_days", "days"),
    ("_deg", "deg"),
    ("_rad", "rad"),
    ("_us", "µs"),
    ("_cm", "cm"),
    ("_mm", "mm"),
    ("_nm", "Nm"),
    ("_s", "s"),
    ("_n", "N"),
)
_ACRONYMS = {"ilc": "ILC", "fes": "FES", "kp": "Kp", "kd": "Kd", "q": "Q", "r": "R"}


def field_title(name: str, _info: object = None) -> str:
    """A form label for a protocol field: ``max_pulse_width_us`` -> "Max pulse width, µs"."""
    unit = ""
    for suffix, text in _UNITS:
        if name.endswith(suffix) and len(name) > len(suffix):
            name, unit = name[: -len(suffix)], text
            break
    words = [_ACRONYMS.get(w, w) for w in name.split("_")]
    words[0] = words[0][:1].upper() + words[0][1:]
    label = " ".join(words)
    return f"{label}, {unit}" if unit else label


#: the schema mark of a field that belongs to the virtual patient, not to the therapist
#: (impairment, spasticity, tone): a population patient's own values replace it, the start
#: form leaves it out; kept in the protocol for legacy patients and the fidelity benches
SIMULATION_GROUP: JsonDict = {"group": "simulation"}

#: shared by every protocol model: no unknown fields, no NaN or infinity, immutable,
#: labels with their units (the dashboard's form shows the schema's titles)
PROTOCOL_CONFIG = ConfigDict(
    extra="forbid", allow_inf_nan=False, frozen=True, field_title_generator=field_title
)


class BaseProtocol(BaseModel):
    """What every station's protocol has; a kind re-declares a field for its own default.

    The session runner reads ``rest_s``, the session service ``max_pulse_width_us``
    (clipped to the patient's limit) and the station ``trials``, ``seed`` and
    ``unassisted_tracking``.
    """

    model_config = PROTOCOL_CONFIG

    trials: int = Field(5, ge=1, le=100, description="Number of trials in the session.")
    seed: int = Field(0, ge=0, le=SEED_MAX, description="Seed of the virtual patient's randomness.")
    rest_s: float = Field(10.0, ge=0.0, le=300.0, description="Rest between trials, s.")
    max_pulse_width_us: float = Field(
        300.0,
        ge=0.0,
        le=300.0,
        description="Patient's maximum stimulation pulse width, us (never above 300).",
    )
    unassisted_tracking: bool = Field(
        False, description="Unassisted tracking tests at the start and end of the session."
    )


#: ``ilc_warm_start`` of the FES protocols: what it does, for the start form
ILC_WARM_START_DESCRIPTION = (
    "Start the ILC from the stimulation learned for this patient in the last completed (or "
    "interrupted) session of this kind, per task, when the task's reference is the same "
    "(same samples, within 0.05 rad); otherwise, or when off, from zero (PD feedback alone "
    "on the first trial). Only the learned input carries over; the safety limits still clip it. "
    "Off by default: in the demo it made exo3d_fes's assisted error worse (README)."
)


class Exo3dFesProtocol(BaseProtocol):
    """Protocol of the ``exo3d_fes`` station (paper 003, 3-D system)."""

    model_config = PROTOCOL_CONFIG

    trials: int = Field(5, ge=1, le=100, description="Number of trials in the session.")
    task: Literal["front", "side", "between"] = Field(
        "front",
        description=(
            "End point: maximal reach in front of the patient, to the affected side, or the "
            "point between them (with reach_fraction 0.6/0.8/1.0: the patient's 9 references)."
        ),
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
        5.0, ge=0.0, le=10.0, description="Still reference before and after the movement, s."
    )
    algorithm: Literal["phase_lead", "newton"] = Field(
        "phase_lead",
        description="ILC update: phase-lead (eq. 9) or Newton-method with norm-optimal inside "
        "(eqs. 12-19).",
    )
    feedback_kp: float = Field(
        10.0, ge=0.0, le=100.0, description="PD feedback K_p on joints b and e, Nm/rad."
    )
    feedback_kd: float = Field(
        2.0, ge=0.0, le=20.0, description="PD feedback K_d on joints b and e, Nm s/rad."
    )
    newton_q: float = Field(
        30.0, gt=0.0, le=1e4, description="Newton ILC: norm-optimal error weight Q (times I)."
    )
    newton_r: float = Field(
        1.0, gt=0.0, le=1e4, description="Newton ILC: norm-optimal input-change weight R (times I)."
    )
    newton_max_inner_iterations: int = Field(
        100, ge=1, le=1000, description="Newton ILC: most norm-optimal iterations per update."
    )
    newton_tolerance_rad: float = Field(
        0.005,
        ge=0.0,
        le=0.1,
        description="Newton ILC: stop the inner iterations when the model's remaining RMS "
        "error on b and e is below this, rad.",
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
    ilc_warm_start: bool = Field(
        False, title="ILC warm start", description=ILC_WARM_START_DESCRIPTION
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
        json_schema_extra=SIMULATION_GROUP,
    )
    spasticity: float = Field(
        0.2,
        ge=0.0,
        le=1.0,
        description="Virtual patient's spastic stretch reflex of elbow flexors and shoulder "
        "extensors, 0 (none) to 1.",
        json_schema_extra=SIMULATION_GROUP,
    )
    elbow_tone_nm_per_rad: float = Field(
        4.0,
        ge=0.0,
        le=20.0,
        description="Virtual patient's elbow flexor tone at impairment 1, Nm/rad.",
        json_schema_extra=SIMULATION_GROUP,
    )
    unassisted_tracking: bool = Field(
        False,
        description="Unassisted tracking (no FES) of four standard tasks at the start and end "
        "of the session.",
    )
    rest_s: float = Field(
        20.0,
        ge=0.0,
        le=120.0,
        description="Rest between trials, s: the muscles recover from fatigue, the ILC "
        "update runs.",
    )
    seed: int = Field(0, ge=0, le=SEED_MAX, description="Seed of the virtual patient's randomness.")


class PlanarTask(BaseModel):
    """One planar reaching task of paper 003: the reference line and the speed."""

    model_config = PROTOCOL_CONFIG

    angle_deg: Literal[20, 40] = Field(
        20, description="Inclination of the reference line from the y axis, deg (20 or 40)."
    )
    speed: Literal["slow", "fast"] = Field(
        "slow", description="slow: 5 s wait + 7.5 s movement; fast: 5 s wait + 5 s movement."
    )


class PlanarFesProtocol(BaseProtocol):
    """Protocol of the ``planar_fes`` station (paper 003, planar system).

    A session runs: an isometric identification trial when needed, unassisted
    tracking of the four standard tasks, ``trials`` assisted ILC trials on
    ``tasks`` (in blocks, in the order given), and the four unassisted tasks again.
    """

    model_config = PROTOCOL_CONFIG

    trials: int = Field(
        6, ge=1, le=100, description="Number of assisted (FES + ILC) trials in the session."
    )
    tasks: list[PlanarTask] = Field(
        default_factory=lambda: [PlanarTask()],
        min_length=1,
        max_length=4,
        description="Tasks trained with assistance, each a block of the assisted trials.",
    )
    ilc_law: Literal["phase_lead", "adjoint", "norm_optimal", "p_type", "robust_norm_optimal"] = (
        Field(
            "phase_lead",
            description="ILC update: phase-lead (eq. 9), adjoint (eq. 10), norm-optimal "
            "(S7-S10), P-type (u + L e, no lead) or robust norm-optimal (norm-optimal step "
            "times beta).",
        )
    )
    ilc_gain: float = Field(
        0.2,
        gt=0.0,
        le=2.0,
        description="Learning gain: L of eq. 9 and of P-type, or K of eq. 10 (unused by the "
        "norm-optimal laws).",
    )
    ilc_lead_samples: int = Field(
        35, ge=0, le=200, description="Phase lead lambda of eq. 9, samples at 40 Hz."
    )
    ilc_warm_start: bool = Field(
        False, title="ILC warm start", description=ILC_WARM_START_DESCRIPTION
    )
    norm_optimal_q: float = Field(
        30.0,
        gt=0.0,
        le=1e4,
        description="Norm-optimal error weight Q (R = 1), 1/rad^2; also of robust norm-optimal.",
    )
    robust_beta: float = Field(
        0.5,
        gt=0.0,
        le=1.0,
        description="Robust norm-optimal relaxation beta in (0, 1]: the share of the "
        "norm-optimal step taken each trial (1 = plain norm-optimal; smaller tolerates "
        "more model error, learns slower).",
    )
    assist_as_needed: bool = Field(
        True,
        description="Scale the ILC gain by the observed error and fade assistance below target.",
    )
    target_error_mm: float = Field(
        10.0, gt=0.0, le=100.0, description="Tracking error the assistance aims for, mm."
    )
    unassisted_tracking: bool = Field(
        True, description="Unassisted tracking of the four standard tasks at start and end."
    )
    identification: Literal["auto", "always", "never"] = Field(
        "auto",
        description="Isometric muscle identification first: when no recent model, always, never.",
    )
    identification_max_age_days: int = Field(
        7, ge=0, le=365, description="A stored muscle model older than this is refitted, days."
    )
    kp: float = Field(10.0, ge=0.0, le=100.0, description="PD feedback K_p, Nm/rad.")
    kd: float = Field(2.0, ge=0.0, le=20.0, description="PD feedback K_d, Nm s/rad.")
    max_pulse_width_us: float = Field(
        300.0,
        gt=0.0,
        le=300.0,
        description="Patient's maximum stimulation pulse width, us (never above 300).",
    )
    impairment: float = Field(
        0.5,
        ge=0.0,
        le=1.0,
        description="Virtual patient's impairment of elbow extension, 0-1.",
        json_schema_extra=SIMULATION_GROUP,
    )
    participation: float = Field(
        1.0,
        ge=0.0,
        le=1.0,
        description="How much the virtual patient tries to follow, 0-1.",
        json_schema_extra=SIMULATION_GROUP,
    )
    rest_s: float = Field(10.0, ge=0.0, le=300.0, description="Rest between trials, s.")
    seed: int = Field(0, ge=0, le=SEED_MAX, description="Seed of the virtual patient's randomness.")

    @field_validator("tasks")
    @classmethod
    def _tasks_fit_trials(cls, tasks: list[PlanarTask], info: ValidationInfo) -> list[PlanarTask]:
        trials = info.data.get("trials")
        if trials is not None and len(tasks) > trials:
            raise ValueError(f"{len(tasks)} tasks need at least as many assisted trials ({trials})")
        if len(set(tasks)) != len(tasks):
            raise ValueError("tasks must not repeat")
        return tasks


class PlanarHybridProtocol(BaseProtocol):
    """Protocol of the ``planar_hybrid`` station (paper 001, five-bar robot, hybrid control)."""

    model_config = PROTOCOL_CONFIG

    trials: int = Field(5, ge=1, le=100, description="Number of trials in the session.")
    trajectory: Literal["straight", "left_oblique", "right_oblique", "circle", "figure_eight"] = (
        Field(
            "left_oblique",
            description=(
                "Planned path (paper 001, Fig. 6): straight forward 28 cm, left or right "
                "oblique 45 deg 21.2 cm, circle 28 cm across, figure eight of two 14 x 28 cm "
                "ellipses."
            ),
        )
    )
    direction: Literal["cw", "ccw"] = Field(
        "ccw", description="Way round the circle or figure eight, seen from above."
    )
    mode: Literal["robot_alone", "passive", "active"] = Field(
        "active",
        description=(
            "robot_alone: nothing held; passive: relaxed subject guided along the path; "
            "active: the subject moves at their own speed against or with the load."
        ),
    )
    load_n: float = Field(
        10.0, ge=0.0, le=40.0, description="Tangential load in active mode, N (paper: 10 N)."
    )
    load_kind: Literal["resist", "assist"] = Field(
        "resist", description="Whether the tangential load resists or assists the movement."
    )
    controller: Literal["fuzzy", "pi"] = Field(
        "fuzzy",
        description=(
            "Hybrid fuzzy controller of paper 001, or the conventional PI baseline for "
            "comparison (softer across the path: about 1 cm mean error with a relaxed arm, "
            "and it may reach the path-deviation stop in active movements)."
        ),
    )
    speed_m_s: float = Field(
        0.10,
        ge=0.02,
        le=0.30,
        description=(
            "Subject's preferred speed (active) or the guided speed (passive, robot alone), m/s."
        ),
    )
    spasticity: float = Field(
        0.0,
        ge=0.0,
        le=1.0,
        description="Velocity-dependent stretch reflex of the arm, 0-1.",
        json_schema_extra=SIMULATION_GROUP,
    )
    max_path_deviation_cm: float = Field(
        3.0, gt=0.0, le=10.0, description="Protective stop beyond this distance from the path, cm."
    )
    max_speed_m_s: float = Field(
        0.5, gt=0.0, le=1.0, description="Protective stop above this hand speed, m/s."
    )
    max_force_n: float = Field(
        80.0, gt=0.0, le=150.0, description="Protective stop above this interaction force, N."
    )
    rest_s: float = Field(2.0, ge=0.0, le=120.0, description="Rest between trials, s.")
    seed: int = Field(0, ge=0, le=SEED_MAX, description="Seed of the virtual subject's randomness.")
    max_pulse_width_us: float = Field(
        0.0,
        ge=0.0,
        le=0.0,
        description="No stimulation at this station: always 0 us.",
        json_schema_extra={"readOnly": True},
    )
    unassisted_tracking: Literal[False] = Field(
        False,
        description="No unassisted tracking tests at this station.",
        json_schema_extra={"readOnly": True},
    )

"""Virtual patients drawn from a named population (docs/MODELS.md#virtual-patients).

A virtual patient is drawn reproducibly from ``(preset, seed, overrides)``:
:func:`draw` returns a frozen :class:`PatientDraw` holding every hidden
parameter of the plant the stations build (anthropometrics, the true muscles,
tone, spasticity, voluntary participation, prognosis and the robot-side
disturbances). The controllers never read it: they see only what a session's
identification trials measure (:mod:`sim.identify`).

The true muscles have a *logistic* isometric recruitment curve
(:meth:`MuscleTruth.muscle`, ``recruitment_shape="logistic"``) while the
controllers fit the cubic smoothstep of :class:`sim.muscle.HammersteinMuscle`,
so an identified model is never the plant's own.

Presets (fixed before any comparison; distributions and their sources in
docs/MODELS.md):

``unimpaired``
    The unimpaired participants of paper 003 (Tables 1 and 2) and paper 001's
    subjects, asked not to help on the stimulated joints: no voluntary
    participation, no spasticity, resting tone only, no recovery.
``chronic_stroke``
    Chronic hemiparesis for the clinical claims: moderate to severe
    impairment, spasticity and flexor tone rising with it, weak, full or
    slacking participation, and a prognosis (good, slow or none).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field, fields, replace
from typing import Any

import numpy as np

from sim.muscle import MAX_PULSE_WIDTH_US, FatigueModel, ForceLengthVelocity, HammersteinMuscle
from sim.patient import ArmAnthropometrics, RecoveryState

__all__ = [
    "MUSCLES",
    "PARTICIPATION_MODES",
    "PRESETS",
    "PROGNOSES",
    "MuscleTruth",
    "PatientDraw",
    "RobotTruth",
    "draw",
    "from_record",
]

PRESETS: tuple[str, ...] = ("unimpaired", "chronic_stroke")
MUSCLES: tuple[str, ...] = ("deltoid", "triceps")
PARTICIPATION_MODES: tuple[str, ...] = ("none", "weak", "full", "slacking")
PROGNOSES: tuple[str, ...] = ("none", "good", "slow", "poor")

#: Winter (2009, Fig. 4.1) segment lengths as fractions of body height.
UPPER_ARM_HEIGHT_FRACTION = 0.186
FOREARM_HEIGHT_FRACTION = 0.146
HAND_HEIGHT_FRACTION = 0.108
#: Activation dynamics, LAD natural frequency, rad/s: 2.7 rad/s in a published
#: Hammerstein model of a stroke patient's triceps (Southampton, paper 003's
#: identification), up to the 2.8 Hz = 17.6 rad/s double pole of Baratta &
#: Solomonow (1990; 1.55-2.8 Hz = 9.7-17.6 rad/s). Drawn log-uniformly over both.
LAD_RANGE_RAD_S = (2.7, 2.0 * math.pi * 2.8)
#: Transport delay, s: Baratta & Solomonow (1990) 8-17 ms; up to 30 ms allowed
#: for stroke (no source for the upper end).
DELAY_RANGE_S = (0.008, 0.030)
#: Logistic steepness of the true recruitment curve (no source; range).
STEEPNESS_RANGE = (5.0, 12.0)
#: Peak stimulated torque at full recruitment, Nm (no source; ranges).
PEAK_RANGE_NM = {"deltoid": (7.0, 13.0), "triceps": (4.5, 8.0)}
#: Recruitment threshold and saturation pulse widths, us (no source; ranges that
#: keep 0 < threshold < saturation <= 300 us).
THRESHOLD_RANGE_US = (25.0, 70.0)
SATURATION_RANGE_US = (200.0, 280.0)
#: Riener & Veltink (1998) fatigue: T_fat 30 s, T_rec 50 s, mu_min 0.2 are their
#: values; the spread is not published (ranges below).
FATIGUE_TIME_RANGE_S = (20.0, 60.0)
RECOVERY_TIME_RANGE_S = (30.0, 90.0)
MU_MIN_RANGE = (0.1, 0.3)
#: Shift of the true force-length optimum from the controllers' nominal one, rad
#: (no source; range).
OPTIMUM_OFFSET_RANGE_RAD = (-0.2, 0.2)
#: Non-repeating involuntary elbow torque, sd in Nm, log-uniform (no source; ranges):
#: relaxed participants still move a little, stroke adds involuntary activity.
INVOLUNTARY_NOISE_RANGE_NM = {"unimpaired": (0.05, 0.6), "chronic_stroke": (0.1, 0.8)}
#: Electrode placement drift between sessions (no source): threshold shift sd, us,
#: and relative sd of the peak torque.
DRIFT_THRESHOLD_SD_US = 6.0
DRIFT_PEAK_SD = 0.08
#: A population patient's arm in ``exo3d_fes`` departs from Winter / de Leva's tables
#: (the tables are population means, a person is not): the relative sd of each
#: segment's mass, centre-of-mass distance and inertia per kg, clipped at 2.5 sd
#: (:meth:`sim.plants.arm5.ArmDynamics.perturbed`). Unsourced defaults.
ARM_MASS_SD = 0.12
ARM_COM_SD = 0.06
ARM_INERTIA_SD = 0.10


@dataclass(frozen=True)
class MuscleTruth:
    """The hidden parameters of one stimulated muscle (a logistic-IRC Hammerstein muscle)."""

    peak_torque_nm: float
    threshold_us: float
    saturation_us: float
    steepness: float
    natural_frequency_rad_s: float
    delay_s: float
    mu_min: float
    fatigue_time_s: float
    recovery_time_s: float
    #: shift of the force-length optimum from the controllers' nominal F_m, rad
    optimal_angle_offset_rad: float = 0.0

    def __post_init__(self) -> None:
        if not 0 <= self.threshold_us < self.saturation_us <= MAX_PULSE_WIDTH_US:
            raise ValueError("need 0 <= threshold_us < saturation_us <= 300")
        for name in ("peak_torque_nm", "steepness", "natural_frequency_rad_s"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be > 0")

    def hammerstein_params(self) -> dict[str, float]:
        """The parameters :meth:`HammersteinMuscle.params` names (the smoothstep's)."""
        return {
            "peak_torque_nm": self.peak_torque_nm,
            "threshold_us": self.threshold_us,
            "saturation_us": self.saturation_us,
            "natural_frequency_rad_s": self.natural_frequency_rad_s,
            "delay_s": self.delay_s,
        }

    def force_length_velocity(self, nominal: ForceLengthVelocity) -> ForceLengthVelocity:
        """The true F_m: the nominal curve with this muscle's optimum shift."""
        return replace(
            nominal, optimal_angle_rad=nominal.optimal_angle_rad + self.optimal_angle_offset_rad
        )

    def muscle(
        self, force_length_velocity: ForceLengthVelocity | None = None, *, fatigue: bool = True
    ) -> HammersteinMuscle:
        """A fresh true muscle: logistic IRC, LAD with delay, optional F_m and fatigue."""
        return HammersteinMuscle(
            self.peak_torque_nm,
            threshold_us=self.threshold_us,
            saturation_us=self.saturation_us,
            natural_frequency_rad_s=self.natural_frequency_rad_s,
            delay_s=self.delay_s,
            force_length_velocity=force_length_velocity,
            fatigue=FatigueModel(self.mu_min, self.fatigue_time_s, self.recovery_time_s)
            if fatigue
            else None,
            recruitment_shape="logistic",
            steepness=self.steepness,
        )

    def drifted(self, rng: np.random.Generator) -> MuscleTruth:
        """The same muscle after the electrodes were placed again (next session)."""
        shift = DRIFT_THRESHOLD_SD_US * float(rng.standard_normal())
        thr = float(np.clip(self.threshold_us + shift, 5.0, self.saturation_us - 60.0))
        sat = float(np.clip(self.saturation_us + shift, thr + 60.0, MAX_PULSE_WIDTH_US))
        gain = float(np.clip(1.0 + DRIFT_PEAK_SD * rng.standard_normal(), 0.75, 1.25))
        return replace(
            self, threshold_us=thr, saturation_us=sat, peak_torque_nm=self.peak_torque_nm * gain
        )


@dataclass(frozen=True)
class RobotTruth:
    """Robot-side disturbances of paper 001's five-bar (planar_hybrid)."""

    #: scale of the joint viscous and Coulomb friction against the nominal robot
    friction_scale: float = 1.0
    #: trial-to-trial relative sd of that friction
    friction_sd: float = 0.15
    #: encoder counts per revolution (quadrature), 0 = ideal
    encoder_counts: int = 0

    @property
    def encoder_step_rad(self) -> float:
        return 2.0 * math.pi / self.encoder_counts if self.encoder_counts > 0 else 0.0

    def quantize(self, angle_rad: float) -> float:
        """An angle as the encoder reports it."""
        step = self.encoder_step_rad
        return angle_rad if step == 0.0 else step * round(angle_rad / step)


@dataclass(frozen=True)
class PatientDraw:
    """One virtual patient: every hidden parameter, reproducible from (preset, seed, overrides)."""

    preset: str
    seed: int
    height_m: float
    mass_kg: float
    muscles: Mapping[str, MuscleTruth]
    #: loss of voluntary capacity of shoulder flexion and elbow extension, 0-1
    impairment: float
    #: stretch-reflex gain factor, 0 (none) to 1
    spasticity: float
    #: elbow flexor tone at the patient's impairment, Nm/rad
    elbow_tone_nm_per_rad: float
    participation_mode: str
    #: how much of the capacity the patient puts in, 0-1
    participation: float
    prognosis: str
    #: share of the lost capacity that can come back (RecoveryState.recoverable)
    recoverable: float
    #: slacking factor of RecoveryState (effort lost to assistance)
    slacking: float
    robot: RobotTruth = field(default_factory=RobotTruth)
    #: sd of the non-repeating involuntary elbow torque (planar_fes), Nm: the patient's
    #: failure to stay relaxed, which no learning law can remove
    involuntary_noise_nm: float = 0.05
    overrides: Mapping[str, Any] = field(default_factory=dict)

    def arm(self) -> ArmAnthropometrics:
        """Segment lengths from height (Winter 2009), segment masses from body mass."""
        return ArmAnthropometrics(
            upper_arm_length_m=UPPER_ARM_HEIGHT_FRACTION * self.height_m,
            forearm_length_m=FOREARM_HEIGHT_FRACTION * self.height_m,
            hand_length_m=HAND_HEIGHT_FRACTION * self.height_m,
            mass_kg=self.mass_kg,
        )

    def recovery(self) -> RecoveryState:
        """A fresh :class:`RecoveryState` with this patient's prognosis."""
        return RecoveryState(recoverable=self.recoverable, slacking=self.slacking)

    def session(self, index: int) -> PatientDraw:
        """The patient of session ``index`` (0 = first): the electrodes drift between sessions."""
        if index <= 0:
            return self
        rng = np.random.default_rng([self.seed, 97, int(index)])
        moved = {name: m.drifted(rng) for name, m in self.muscles.items()}
        return replace(self, muscles=moved)

    def record(self) -> dict[str, Any]:
        """What a patient record stores: preset, seed and overrides."""
        return {"preset": self.preset, "seed": self.seed, "overrides": dict(self.overrides)}

    def as_dict(self) -> dict[str, Any]:
        """Every hidden parameter, JSON-able (for reports and tests, never the controllers)."""
        out = asdict(self)
        out["muscles"] = {k: asdict(v) for k, v in self.muscles.items()}
        out["overrides"] = dict(self.overrides)
        return out


def _log_uniform(rng: np.random.Generator, lo: float, hi: float) -> float:
    return float(math.exp(rng.uniform(math.log(lo), math.log(hi))))


def _muscle(rng: np.random.Generator, name: str, impairment: float) -> MuscleTruth:
    lo, hi = PEAK_RANGE_NM[name]
    # disuse: a paretic muscle makes less torque under stimulation (no source; up to -30 %)
    return MuscleTruth(
        peak_torque_nm=float(rng.uniform(lo, hi) * (1.0 - 0.3 * impairment)),
        threshold_us=float(rng.uniform(*THRESHOLD_RANGE_US)),
        saturation_us=float(rng.uniform(*SATURATION_RANGE_US)),
        steepness=float(rng.uniform(*STEEPNESS_RANGE)),
        natural_frequency_rad_s=_log_uniform(rng, *LAD_RANGE_RAD_S),
        delay_s=float(rng.uniform(*DELAY_RANGE_S)),
        mu_min=float(rng.uniform(*MU_MIN_RANGE)),
        fatigue_time_s=float(rng.uniform(*FATIGUE_TIME_RANGE_S)),
        recovery_time_s=float(rng.uniform(*RECOVERY_TIME_RANGE_S)),
        optimal_angle_offset_rad=float(rng.uniform(*OPTIMUM_OFFSET_RANGE_RAD)),
    )


def _prognosis(rng: np.random.Generator) -> tuple[str, float]:
    u = float(rng.uniform())
    # chronic stroke: about a third gain little (the proportional-recovery
    # "non-fitters", Winters et al. 2015); shares are a default, not published
    if u < 0.35:
        return "good", float(rng.uniform(0.6, 0.9))
    if u < 0.7:
        return "slow", float(rng.uniform(0.2, 0.4))
    return "poor", float(rng.uniform(0.0, 0.05))


def _base(preset: str, rng: np.random.Generator, seed: int) -> dict[str, Any]:
    height = float(np.clip(rng.normal(1.72, 0.09), 1.50, 1.95))
    # BMI 19-30 kg/m^2 (no source for the range)
    mass = float(np.clip(height**2 * rng.uniform(19.0, 30.0), 45.0, 120.0))
    friction_scale = _log_uniform(rng, 0.7, 1.6)
    robot = RobotTruth(
        friction_scale=friction_scale,
        friction_sd=float(rng.uniform(0.05, 0.25)),
        encoder_counts=int(rng.choice([2048, 4096, 8192])),
    )
    if preset == "unimpaired":
        impairment = 0.0
        muscles = {name: _muscle(rng, name, impairment) for name in MUSCLES}
        values = {
            "preset": preset,
            "seed": seed,
            "height_m": height,
            "mass_kg": mass,
            "muscles": muscles,
            "impairment": impairment,
            "spasticity": 0.0,
            # resting elbow tone of relaxed unimpaired subjects (no source; 0.5-1.5 Nm/rad)
            "elbow_tone_nm_per_rad": float(rng.uniform(0.5, 1.5)),
            "participation_mode": "none",
            "participation": 0.0,
            "prognosis": "none",
            "recoverable": 0.0,
            "slacking": 0.0,
            "robot": robot,
        }
        # drawn last so every other parameter of a seed stays what it was without it
        values["involuntary_noise_nm"] = _log_uniform(rng, *INVOLUNTARY_NOISE_RANGE_NM[preset])
        return values
    if preset == "chronic_stroke":
        impairment = float(rng.uniform(0.35, 0.9))
        muscles = {name: _muscle(rng, name, impairment) for name in MUSCLES}
        mode = str(rng.choice(["weak", "full", "slacking"], p=[0.35, 0.35, 0.3]))
        participation = {
            "weak": float(rng.uniform(0.2, 0.5)),
            "full": float(rng.uniform(0.8, 1.0)),
            "slacking": float(rng.uniform(0.6, 0.9)),
        }[mode]
        prognosis, recoverable = _prognosis(rng)
        values = {
            "preset": preset,
            "seed": seed,
            "height_m": height,
            "mass_kg": mass,
            "muscles": muscles,
            "impairment": impairment,
            "spasticity": float(np.clip(impairment * rng.uniform(0.3, 1.1), 0.0, 1.0)),
            "elbow_tone_nm_per_rad": float(1.0 + impairment * rng.uniform(1.0, 5.0)),
            "participation_mode": mode,
            "participation": participation,
            "prognosis": prognosis,
            "recoverable": recoverable,
            "slacking": 0.8 if mode == "slacking" else 0.3,
            "robot": robot,
        }
        values["involuntary_noise_nm"] = _log_uniform(rng, *INVOLUNTARY_NOISE_RANGE_NM[preset])
        return values
    raise ValueError(f"unknown population preset {preset!r}; known: {', '.join(PRESETS)}")


_SCALARS = {
    f.name
    for f in fields(PatientDraw)
    if f.name not in ("preset", "seed", "muscles", "robot", "overrides")
}
_MUSCLE_FIELDS = {f.name for f in fields(MuscleTruth)}
_ROBOT_FIELDS = {f.name for f in fields(RobotTruth)}


def _apply(values: dict[str, Any], overrides: Mapping[str, Any]) -> None:
    for key, value in overrides.items():
        if key in _SCALARS:
            values[key] = value
        elif key == "robot" and isinstance(value, Mapping):
            unknown = set(value) - _ROBOT_FIELDS
            if unknown:
                raise ValueError(f"unknown robot override(s): {', '.join(sorted(unknown))}")
            values["robot"] = replace(values["robot"], **value)
        elif key in MUSCLES and isinstance(value, Mapping):
            unknown = set(value) - _MUSCLE_FIELDS
            if unknown:
                raise ValueError(f"unknown {key} override(s): {', '.join(sorted(unknown))}")
            values["muscles"] = {**values["muscles"], key: replace(values["muscles"][key], **value)}
        else:
            raise ValueError(f"unknown virtual-patient override {key!r}")
    if values["participation_mode"] not in PARTICIPATION_MODES:
        raise ValueError(f"participation_mode must be one of {PARTICIPATION_MODES}")
    if values["prognosis"] not in PROGNOSES:
        raise ValueError(f"prognosis must be one of {PROGNOSES}")
    for name in ("impairment", "spasticity", "participation", "recoverable"):
        v = float(values[name])
        if not 0.0 <= v <= 1.0:
            raise ValueError(f"{name} must lie in [0, 1], got {v!r}")
        values[name] = v
    if not 0.0 <= float(values["involuntary_noise_nm"]) <= 2.0:
        raise ValueError("involuntary_noise_nm must lie in [0, 2]")
    if not 0.0 <= float(values["slacking"]) <= 2.0:
        raise ValueError("slacking must lie in [0, 2]")
    if not 0.0 <= float(values["elbow_tone_nm_per_rad"]) <= 20.0:
        raise ValueError("elbow_tone_nm_per_rad must lie in [0, 20]")
    if not 1.2 <= float(values["height_m"]) <= 2.2:
        raise ValueError("height_m must lie in [1.2, 2.2]")
    if not 30.0 <= float(values["mass_kg"]) <= 200.0:
        raise ValueError("mass_kg must lie in [30, 200]")


def draw(preset: str, seed: int, overrides: Mapping[str, Any] | None = None) -> PatientDraw:
    """The virtual patient ``seed`` of population ``preset``, with ``overrides`` applied.

    ``overrides`` sets any scalar field of :class:`PatientDraw` (``impairment``,
    ``participation_mode``...), ``{"robot": {...}}`` or ``{"triceps": {...}}``;
    everything not overridden is drawn as if it were not (the same random
    stream), so two patients differing in one override share every other
    parameter. Unknown keys and out-of-range values raise ``ValueError``.
    """
    if not isinstance(seed, int) or isinstance(seed, bool) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    rng = np.random.default_rng([seed, PRESETS.index(preset) if preset in PRESETS else 99, 14])
    values = _base(preset, rng, seed)
    _apply(values, overrides or {})
    return PatientDraw(**values, overrides=dict(overrides or {}))


def from_record(record: Mapping[str, Any] | None) -> PatientDraw | None:
    """The patient a stored record names (``{"preset", "seed", "overrides"}``), or None."""
    if not record:
        return None
    preset = record.get("preset")
    seed = record.get("seed")
    if not isinstance(preset, str) or not isinstance(seed, int):
        raise ValueError("a virtual-patient record needs a preset (str) and a seed (int)")
    overrides = record.get("overrides") or {}
    if not isinstance(overrides, Mapping):
        raise ValueError("virtual-patient overrides must be an object")
    return draw(preset, seed, overrides)

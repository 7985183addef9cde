"""Patient models: arm anthropometrics and a virtual stroke patient.

The anthropometric segment parameters follow Winter (2009) and de Leva (1996):
upper arm 0.028 M with its centre of mass (COM) at 0.436 L from the shoulder,
forearm 0.016 M with COM at 0.430 L from the elbow, hand 0.006 M. Radii of
gyration about the COM (transverse): upper arm 0.322 L, forearm 0.303 L, hand
0.297 L (Winter, table 4.1).

The virtual patient supplies the voluntary joint torques of paper 003's 3-D task
(Freeman et al., section "Stimulated Arm Model"): the patient is assumed to have
sufficient control of joints a, c and d, while the FES-assisted joints b (anterior
deltoid) and e (triceps) are weakened by the impairment.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, replace
from typing import Any

import numpy as np
import numpy.typing as npt

from sim.muscle import (
    FatigueModel,
    ForceLengthVelocity,
    HammersteinMuscle,
    PassiveJoint,
    SpasticReflex,
)

__all__ = [
    "JOINT_NAMES",
    "ArmAnthropometrics",
    "PlanarPatient",
    "RecoveryState",
    "VirtualPatient",
]

FloatArray = npt.NDArray[np.float64]

#: The anthropomorphic coordinates q_u = [a, b, c, d, e] of paper 003, eq. (11).
JOINT_NAMES: tuple[str, ...] = ("a", "b", "c", "d", "e")

# Winter / de Leva segment fractions.
UPPER_ARM_MASS_FRACTION = 0.028
FOREARM_MASS_FRACTION = 0.016
HAND_MASS_FRACTION = 0.006
UPPER_ARM_COM_FRACTION = 0.436
FOREARM_COM_FRACTION = 0.430
UPPER_ARM_GYRATION_FRACTION = 0.322
FOREARM_GYRATION_FRACTION = 0.303
HAND_GYRATION_FRACTION = 0.297


def _check_range(name: str, value: float, low: float, high: float) -> None:
    if not value > 0:
        raise ValueError(f"{name} must be positive, got {value!r}")
    if not low <= value <= high:
        raise ValueError(f"{name} must lie in [{low}, {high}], got {value!r}")


@dataclass(frozen=True)
class ArmAnthropometrics:
    """Segment lengths and body mass of one patient's arm.

    Parameters
    ----------
    upper_arm_length_m : float
        Shoulder (glenohumeral centre) to elbow, m. Plausible range 0.15-0.50.
    forearm_length_m : float
        Elbow to wrist, m. Plausible range 0.15-0.45.
    hand_length_m : float
        Wrist to fingertip, m. Plausible range 0.10-0.30.
    mass_kg : float
        Whole-body mass M, kg, from which segment masses follow. Range 25-250.
    """

    upper_arm_length_m: float = 0.30
    forearm_length_m: float = 0.27
    hand_length_m: float = 0.19
    mass_kg: float = 75.0

    def __post_init__(self) -> None:
        _check_range("upper_arm_length_m", self.upper_arm_length_m, 0.15, 0.50)
        _check_range("forearm_length_m", self.forearm_length_m, 0.15, 0.45)
        _check_range("hand_length_m", self.hand_length_m, 0.10, 0.30)
        _check_range("mass_kg", self.mass_kg, 25.0, 250.0)

    @property
    def upper_arm_mass_kg(self) -> float:
        return UPPER_ARM_MASS_FRACTION * self.mass_kg

    @property
    def forearm_mass_kg(self) -> float:
        return FOREARM_MASS_FRACTION * self.mass_kg

    @property
    def hand_mass_kg(self) -> float:
        return HAND_MASS_FRACTION * self.mass_kg

    @property
    def upper_arm_com_m(self) -> float:
        """Distance of the upper-arm COM from the shoulder, m."""
        return UPPER_ARM_COM_FRACTION * self.upper_arm_length_m

    @property
    def forearm_com_m(self) -> float:
        """Distance of the forearm COM from the elbow, m."""
        return FOREARM_COM_FRACTION * self.forearm_length_m

    @property
    def hand_centre_m(self) -> float:
        """Distance of the hand centre (its COM, the tracked point) from the wrist, m."""
        return 0.5 * self.hand_length_m

    @property
    def reach_m(self) -> float:
        """Shoulder to hand centre with the arm straight, m."""
        return self.upper_arm_length_m + self.forearm_length_m + self.hand_centre_m


# Voluntary-control gains of the virtual patient (defaults, not published values).
# Good joints a, c, d: PD tracking of the reference plus compensation of the
# residual gravity torque (the patient "knows" their arm).
_GOOD_KP = np.array([30.0, 0.0, 20.0, 3.0, 0.0])  # Nm/rad
_GOOD_KD = np.array([3.0, 0.0, 2.0, 0.3, 0.0])  # Nm s/rad
# Impaired joints b, e: the same structure scaled by (1 - impairment).
_WEAK_KP = np.array([0.0, 20.0, 0.0, 0.0, 10.0])
_WEAK_KD = np.array([0.0, 2.0, 0.0, 0.0, 1.0])
_GOOD = np.array([1.0, 0.0, 1.0, 1.0, 0.0])
_WEAK = 1.0 - _GOOD


class VirtualPatient:
    """A hemiparetic virtual patient producing voluntary joint torques.

    The voluntary torque on joint i is

    .. math::

        \\tau_i = s_i \\left[G^{res}_i(q) + K_{p,i}(q^*_i - q_i)
                 + K_{d,i}(\\dot q^*_i - \\dot q_i)\\right] + \\tau^{tone}_i

    with :math:`s_i = 1` on the unimpaired joints a, c, d and
    :math:`s_i = (1 - \\text{impairment})\\,\\sigma_{k,i}` on the FES joints b, e, where
    :math:`\\sigma_{k,i} \\sim \\max(0, \\mathcal N(1, \\text{trial\\_variation}^2))` is
    drawn once per trial (trial-to-trial variation of effort). The elbow carries a
    flexor hypertonia :math:`\\tau^{tone}_e = \\text{impairment}\\, k_{tone}
    (e_{rest} - e)`, the flexor bias typical after stroke, which the triceps
    stimulation has to overcome. :math:`G^{res} = G_u + K_u` is the gravity load
    the exoskeleton support leaves (paper 003 eq. (11): the torque that holds the
    arm still).

    Parameters
    ----------
    impairment : float
        0 (unimpaired) to 1 (no voluntary control of b and e).
    seed : int
        Seed of the patient's random generator (effort variation, sensor noise).
    sensor_noise_rad : float
        Standard deviation of the joint-angle measurement noise, rad.
    trial_variation : float
        Relative standard deviation of the per-trial effort on b and e.
    tone_stiffness_nm_per_rad : float
        Elbow flexor hypertonia stiffness at impairment 1, Nm/rad.
    tone_rest_angle_rad : float
        Elbow angle the hypertonia pulls towards, rad.
    """

    def __init__(
        self,
        impairment: float = 0.5,
        seed: int = 0,
        *,
        sensor_noise_rad: float = 0.002,
        trial_variation: float = 0.1,
        tone_stiffness_nm_per_rad: float = 4.0,
        tone_rest_angle_rad: float = 2.2,
    ) -> None:
        if not 0.0 <= impairment <= 1.0:
            raise ValueError(f"impairment must lie in [0, 1], got {impairment!r}")
        if not sensor_noise_rad >= 0:
            raise ValueError(f"sensor_noise_rad must be >= 0, got {sensor_noise_rad!r}")
        if not trial_variation >= 0:
            raise ValueError(f"trial_variation must be >= 0, got {trial_variation!r}")
        if not tone_stiffness_nm_per_rad >= 0:
            raise ValueError("tone_stiffness_nm_per_rad must be >= 0")
        self.impairment = float(impairment)
        self.sensor_noise_rad = float(sensor_noise_rad)
        self.trial_variation = float(trial_variation)
        self.tone_stiffness_nm_per_rad = float(tone_stiffness_nm_per_rad)
        self.tone_rest_angle_rad = float(tone_rest_angle_rad)
        self.seed = int(seed)
        self._rng = np.random.default_rng(seed)
        self._scale = _GOOD + _WEAK * (1.0 - self.impairment)

    def begin_trial(self, index: int | None = None) -> None:
        """Draw this trial's effort variation on the impaired joints b and e.

        With ``index`` the trial's randomness (effort and sensor noise) depends
        only on ``(seed, index)``, so a session resumed at trial ``index`` sees
        the same patient as an uninterrupted one.
        """
        if index is not None:
            self._rng = np.random.default_rng([self.seed, int(index)])
        sigma = np.maximum(0.0, 1.0 + self.trial_variation * self._rng.standard_normal(5))
        self._scale = _GOOD + _WEAK * (1.0 - self.impairment) * sigma

    @property
    def _tone_stiffness(self) -> FloatArray:
        k = np.zeros(5)
        k[4] = self.impairment * self.tone_stiffness_nm_per_rad
        return k

    @property
    def stiffness(self) -> FloatArray:
        """Joint stiffness K of the effort law this trial, Nm/rad (order a..e)."""
        return np.asarray(self._scale * (_GOOD_KP + _WEAK_KP) + self._tone_stiffness)

    @property
    def damping(self) -> FloatArray:
        """Joint damping D of the effort law this trial, Nm s/rad (order a..e)."""
        return np.asarray(self._scale * (_GOOD_KD + _WEAK_KD))

    def drive(self, q_ref: FloatArray, qd_ref: FloatArray, gravity_load: FloatArray) -> FloatArray:
        """Descending command: the effort at q = 0, q' = 0, Nm (order a..e).

        ``effort(q, q') = drive - K q - D q'`` (see :attr:`stiffness`, :attr:`damping`);
        a plant can apply it with an affine actuator so that the impedance part
        acts continuously while the drive is updated at the control rate.
        """
        kp = _GOOD_KP + _WEAK_KP
        kd = _GOOD_KD + _WEAK_KD
        tau = self._scale * (gravity_load + kp * q_ref + kd * qd_ref)
        tau = tau + self._tone_stiffness * self.tone_rest_angle_rad
        return np.asarray(tau, dtype=np.float64)

    def effort(
        self,
        q: FloatArray,
        qd: FloatArray,
        q_ref: FloatArray,
        qd_ref: FloatArray,
        gravity_load: FloatArray,
    ) -> FloatArray:
        """Voluntary joint torques in joint order a..e, Nm.

        Parameters
        ----------
        q, qd : (5,) arrays
            Joint angles (rad) and velocities (rad/s), order a..e.
        q_ref, qd_ref : (5,) arrays
            The reference the patient follows (the moving sphere), order a..e.
        gravity_load : (5,) array
            Gravity load left after the exoskeleton support, :math:`G_u + K_u`
            of eq. (11), Nm (positive = the torque needed to hold the pose).
        """
        tau = self.drive(q_ref, qd_ref, gravity_load) - self.stiffness * q - self.damping * qd
        return np.asarray(tau, dtype=np.float64)

    def measure(self, q: FloatArray) -> FloatArray:
        """Joint angles as the exoskeleton's resolvers report them (with noise), rad."""
        noise = self.sensor_noise_rad * self._rng.standard_normal(q.shape)
        return np.asarray(q + noise, dtype=np.float64)


# ----------------------------------------------------------------- planar patient


@dataclass(frozen=True)
class RecoveryState:
    """Motor recovery of a virtual patient across trials and sessions (pure, JSON-able).

    Two-state adaptation (Smith et al. 2006) driven by an error-based practice
    signal with retention (Emken, Benitez & Reinkensmeyer 2007), minus
    "slacking" when the assistance does the work (Casadio & Sanguineti 2012):

    .. math::

        d_i = s_i - \\kappa (1 - s_i), \\quad
        x^f_{i+1} = A_f x^f_i + B_f d_i, \\quad
        x^s_{i+1} = A_s x^s_i + B_s d_i

    with :math:`s_i` the voluntary share of the elbow torque on trial i. The
    voluntary capacity is :math:`\\min(1, \\max(0, (1 - \\text{impairment})
    + \\rho\\, \\text{impairment}\\, (x^f + x^s)))`: at most the fraction
    :math:`\\rho` of the lost capacity can come back. Between sessions the fast
    state is forgotten and the slow one retained.

    Defaults: :math:`A_f = 0.92`, :math:`B_f = 0.03`, :math:`A_s = 0.996`,
    :math:`B_s = 0.004` (Smith 2006), :math:`\\kappa = 0.3`, :math:`\\rho = 0.6`
    (defaults, not published values).
    """

    fast: float = 0.0
    slow: float = 0.0
    trials: int = 0
    sessions: int = 0
    a_fast: float = 0.92
    b_fast: float = 0.03
    a_slow: float = 0.996
    b_slow: float = 0.004
    slacking: float = 0.3
    recoverable: float = 0.6

    def capacity(self, impairment: float) -> float:
        """Voluntary capacity of the elbow extensors, 0-1."""
        if not 0.0 <= impairment <= 1.0:
            raise ValueError(f"impairment must lie in [0, 1], got {impairment!r}")
        gain = self.recoverable * impairment * (self.fast + self.slow)
        return float(min(1.0, max(0.0, 1.0 - impairment + gain)))

    def after_trial(self, voluntary_share: float) -> RecoveryState:
        """The state after one trial with the given voluntary share (0-1) of the torque."""
        if not 0.0 <= voluntary_share <= 1.0:
            raise ValueError(f"voluntary_share must lie in [0, 1], got {voluntary_share!r}")
        drive = voluntary_share - self.slacking * (1.0 - voluntary_share)
        return replace(
            self,
            fast=self.a_fast * self.fast + self.b_fast * drive,
            slow=self.a_slow * self.slow + self.b_slow * drive,
            trials=self.trials + 1,
        )

    def next_session(self) -> RecoveryState:
        """Overnight: the fast process is forgotten, the slow one retained."""
        return replace(self, fast=0.0, sessions=self.sessions + 1)

    def as_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any] | None) -> RecoveryState:
        """Inverse of :meth:`as_dict`; ``None`` or ``{}`` is a new patient."""
        if not data:
            return cls()
        known = {k: data[k] for k in cls.__dataclass_fields__ if k in data}
        state = cls(**known)
        for name in ("fast", "slow"):
            if not np.isfinite(getattr(state, name)):
                raise ValueError(f"recovery state {name} must be finite")
        return state


class PlanarPatient:
    """Virtual patient of the planar FES station (paper 003, planar).

    The "true" triceps the controller never sees: a Hammerstein muscle
    (:class:`~sim.muscle.HammersteinMuscle`) whose IRC and LAD are drawn around
    the defaults, with the angle/velocity factor :math:`F_m`, Riener-Veltink
    fatigue, passive elbow torque and a spastic flexor reflex. Voluntary elbow
    torque tracks the moving spot with a reaction delay:

    .. math::

        \\tau_v(t) = c\\, \\eta\\, g_k \\left[K_v(\\vartheta^*(t - T_v) - \\vartheta)
                     + D_v(\\dot\\vartheta^*(t - T_v) - \\dot\\vartheta)\\right] + n_k(t)

    (flexion positive) with capacity :math:`c` (impairment and
    :class:`RecoveryState`), participation :math:`\\eta`, a per-trial gain
    :math:`g_k \\sim \\max(0, \\mathcal N(1, \\sigma_g^2))` and a low-pass noise
    torque :math:`n_k`. The bracket repeats from trial to trial (ILC can learn
    it); :math:`g_k` and :math:`n_k` do not.

    Parameters
    ----------
    arm : ArmAnthropometrics
        The patient's arm.
    impairment : float
        0 (unimpaired: no spasticity, normal tone, full capacity) to 1.
    seed : int
        Seed: the true muscle parameters and all trial randomness.
    participation : float
        How much the patient tries to follow the spot, 0-1.
    recovery : RecoveryState, optional
        Recovery so far (from earlier sessions).
    triceps : HammersteinMuscle, optional
        The true triceps (a population patient's, :mod:`sim.population`); drawn
        around the defaults from ``seed`` when omitted.
    spasticity, elbow_tone_nm_per_rad : float, optional
        Reflex gain factor (0-1) and passive elbow stiffness, Nm/rad; from the
        impairment when omitted.
    """

    #: voluntary tracking gains and reaction delay (defaults)
    KV_NM_PER_RAD = 8.0
    DV_NM_S_PER_RAD = 1.0
    REACTION_S = 0.3
    MAX_VOLUNTARY_NM = 6.0

    def __init__(
        self,
        arm: ArmAnthropometrics,
        impairment: float = 0.5,
        seed: int = 0,
        *,
        participation: float = 1.0,
        recovery: RecoveryState | None = None,
        sensor_noise_rad: float = 0.002,
        trial_variation: float = 0.1,
        noise_torque_nm: float = 0.05,
        triceps: HammersteinMuscle | None = None,
        spasticity: float | None = None,
        elbow_tone_nm_per_rad: float | None = None,
    ) -> None:
        if not 0.0 <= impairment <= 1.0:
            raise ValueError(f"impairment must lie in [0, 1], got {impairment!r}")
        if not 0.0 <= participation <= 1.0:
            raise ValueError(f"participation must lie in [0, 1], got {participation!r}")
        for name, value in (
            ("sensor_noise_rad", sensor_noise_rad),
            ("trial_variation", trial_variation),
            ("noise_torque_nm", noise_torque_nm),
        ):
            if not value >= 0:
                raise ValueError(f"{name} must be >= 0, got {value!r}")
        self.arm = arm
        self.impairment = float(impairment)
        self.participation = float(participation)
        self.seed = int(seed)
        self.recovery = recovery if recovery is not None else RecoveryState()
        self.sensor_noise_rad = float(sensor_noise_rad)
        self.trial_variation = float(trial_variation)
        self.noise_torque_nm = float(noise_torque_nm)
        rng = np.random.default_rng([self.seed, 7])
        self.true_params = {
            "peak_torque_nm": float(rng.uniform(5.0, 8.0) * (1.0 - 0.3 * impairment)),
            "threshold_us": float(rng.uniform(30.0, 70.0)),
            "saturation_us": float(rng.uniform(200.0, 260.0)),
            "natural_frequency_rad_s": float(rng.uniform(2.2, 3.4)),
            "delay_s": float(rng.uniform(0.01, 0.03)),
        }
        self.fm = ForceLengthVelocity(optimal_angle_rad=float(rng.uniform(1.3, 1.9)))
        self.triceps = HammersteinMuscle(
            self.true_params["peak_torque_nm"],
            threshold_us=self.true_params["threshold_us"],
            saturation_us=self.true_params["saturation_us"],
            natural_frequency_rad_s=self.true_params["natural_frequency_rad_s"],
            delay_s=self.true_params["delay_s"],
            force_length_velocity=self.fm,
            fatigue=FatigueModel(),
        )
        if triceps is not None:
            self.triceps = triceps
            self.true_params = triceps.params()
            if triceps.force_length_velocity is not None:
                self.fm = triceps.force_length_velocity
        spastic = impairment if spasticity is None else float(spasticity)
        tone = 0.3 + 2.0 * impairment if elbow_tone_nm_per_rad is None else elbow_tone_nm_per_rad
        self.passive = PassiveJoint(stiffness_nm_per_rad=float(tone))
        self.reflex = SpasticReflex(
            gain_nm_s_per_rad=3.0 * spastic, threshold_rad_s=0.3 - 0.2 * spastic
        )
        self._rng = np.random.default_rng([self.seed, 0])
        self._gain = 1.0
        self._noise = 0.0

    @property
    def capacity(self) -> float:
        """Voluntary capacity now (impairment and recovery), 0-1."""
        return self.recovery.capacity(self.impairment)

    def true_muscle(self) -> HammersteinMuscle:
        """A fresh copy of the true triceps Hammerstein model (IRC + LAD, no F_m or fatigue)."""
        return HammersteinMuscle.from_params(self.true_params)

    def begin_trial(self, index: int) -> None:
        """Draw trial ``index``'s effort variation; randomness depends on (seed, index) only."""
        self._rng = np.random.default_rng([self.seed, 1, int(index)])
        self._gain = max(0.0, 1.0 + self.trial_variation * float(self._rng.standard_normal()))
        self._noise = 0.0
        self.reflex.reset()
        self.triceps.reset()

    def voluntary_torque(
        self,
        elbow: float,
        elbow_rate: float,
        target: float,
        target_rate: float,
        dt: float,
        *,
        attempting: bool = True,
    ) -> float:
        """Voluntary elbow torque (flexion +), Nm, towards the delayed target."""
        a = math.exp(-dt / 0.5)
        self._noise = a * self._noise + math.sqrt(1 - a * a) * self.noise_torque_nm * float(
            self._rng.standard_normal()
        )  # low-pass (0.5 s) torque noise: not repeating, ILC cannot learn it
        if not attempting:
            return self._noise
        scale = self.capacity * self.participation * self._gain
        tau = scale * (
            self.KV_NM_PER_RAD * (target - elbow)
            + self.DV_NM_S_PER_RAD * (target_rate - elbow_rate)
        )
        limit = self.MAX_VOLUNTARY_NM * self.capacity
        return max(-limit, min(limit, float(tau))) + self._noise

    def involuntary_torque(self, elbow: float, elbow_rate: float, dt: float) -> float:
        """Passive (eq. 5, F_s) and spastic flexor reflex torque on the elbow (flexion +), Nm."""
        # extension (elbow_rate < 0) stretches the flexors; the reflex flexes back
        reflex = -self.reflex.step(-elbow_rate, dt)
        return self.passive(elbow, elbow_rate) + reflex

    def measure(self, q: FloatArray) -> FloatArray:
        """Joint angles as the robot's encoders report them (with noise), rad."""
        noise = self.sensor_noise_rad * self._rng.standard_normal(np.shape(q))
        return np.asarray(np.asarray(q) + noise, dtype=np.float64)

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

from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

__all__ = [
    "JOINT_NAMES",
    "ArmAnthropometrics",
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

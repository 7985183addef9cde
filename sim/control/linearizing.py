"""Approximate linearizing controller of paper 003, eq. (7), and the linear plant (8).

.. math::

    u = h_{IRC}^{-1}\\left(\\frac{F_f(\\vartheta, \\dot\\vartheta) + \\xi}
        {\\sigma(\\vartheta)\\, F_m(\\vartheta_e, \\dot\\vartheta_e)}\\right)

built from the *identified* muscle model (its IRC inverse and peak torque) and
nominal :math:`F_f`, :math:`F_m`; with it the stimulated arm approximates

.. math::

    G(s) = h_{LAD}(s) \\frac{1}{s((I_f + M_f)s + B_f)} \\quad (8)

from the torque demand :math:`\\xi` to the angle. :func:`closed_loop_model`
gives the discrete state-space of :math:`P = CG/(1 + CG)` with the PD
controller :math:`C`, the nominal plant of the ILC laws (9), (10) and (S8)-(S10).
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt
from scipy.signal import cont2discrete

from sim.control.pd import PDController
from sim.ilc import StateSpace
from sim.muscle import ForceLengthVelocity, HammersteinMuscle, PassiveJoint

__all__ = ["LinearizingController", "closed_loop_model"]

FloatArray = npt.NDArray[np.float64]


class LinearizingController:
    """Eq. (7): extension torque demand -> triceps pulse width, from the identified model.

    Parameters
    ----------
    muscle : HammersteinMuscle
        Identified model (IRC and peak torque; fitted isometrically at
        ``reference_angle_rad``, so its peak includes :math:`F_m` there).
    force_length_velocity : ForceLengthVelocity
        Nominal :math:`F_m`; used relative to its value at ``reference_angle_rad``.
    passive : PassiveJoint
        Nominal :math:`F_f` (flexion-positive passive torque the triceps must overcome).
    sigma : float
        Moment factor :math:`\\sigma` of eq. (4) (1 for a horizontal upper arm).
    """

    def __init__(
        self,
        muscle: HammersteinMuscle,
        force_length_velocity: ForceLengthVelocity | None = None,
        passive: PassiveJoint | None = None,
        *,
        sigma: float = 1.0,
        reference_angle_rad: float = math.pi / 2,
        min_factor: float = 0.2,
    ) -> None:
        if not sigma > 0:
            raise ValueError(f"sigma must be > 0, got {sigma!r}")
        if not 0 < min_factor <= 1:
            raise ValueError("min_factor must lie in (0, 1]")
        self.muscle = muscle
        self.fm = (
            force_length_velocity if force_length_velocity is not None else ForceLengthVelocity()
        )
        self.passive = passive if passive is not None else PassiveJoint()
        self.sigma = float(sigma)
        self.min_factor = float(min_factor)
        self._fm_ref = self.fm(reference_angle_rad, 0.0)

    def pulse_width(self, extension_demand_nm: float, elbow: float, elbow_rate: float) -> float:
        """Pulse width (us) for an extension torque demand :math:`\\xi` at the joint state.

        Elbow flexion ``elbow`` (rad) and its rate; the triceps shortens when the
        elbow extends (rate < 0). Demands the muscle cannot meet map to 0 us
        (none) or to the IRC saturation; the safety supervisor clips further.
        """
        wanted = extension_demand_nm + self.passive(elbow, elbow_rate)
        factor = max(self.min_factor, self.fm(elbow, -elbow_rate) / self._fm_ref)
        activation = wanted / (self.sigma * factor * self.muscle.peak_torque_nm)
        if not math.isfinite(activation) or activation <= 0.0:
            return 0.0
        m = self.muscle
        w = min(activation, 1.0)
        x = 0.5 - math.sin(math.asin(1.0 - 2.0 * w) / 3.0)  # inverse of the cubic IRC
        return m.threshold_us + x * (m.saturation_us - m.threshold_us)


def closed_loop_model(
    natural_frequency_rad_s: float,
    inertia: float,
    damping: float,
    pd: PDController,
    dt: float,
) -> StateSpace:
    """Discrete :math:`P = CG/(1 + CG)` from the reference ``v`` to the angle (flexion +).

    :math:`G` of eq. (8): LAD :math:`\\omega_n^2/(s + \\omega_n)^2` (the
    activation, in torque units) driving :math:`((I_f + M_f)s + B_f)s`;
    ``inertia`` is :math:`I_f + M_f`, ``damping`` :math:`B_f`. The plant is
    discretized by zero-order hold at ``dt``; the PD uses the same samples as the
    station: :math:`\\xi_t = K_p (v_t - \\vartheta_t) + K_d ((v_t - v_{t-1})/dt -
    \\dot\\vartheta_t)`. States ``[a, a', theta, theta', v_{t-1}]``.
    """
    if not (natural_frequency_rad_s > 0 and inertia > 0 and damping >= 0 and dt > 0):
        raise ValueError("need natural_frequency_rad_s, inertia, dt > 0 and damping >= 0")
    wn = natural_frequency_rad_s
    a_c = np.array(
        [
            [0.0, 1.0, 0.0, 0.0],
            [-(wn**2), -2 * wn, 0.0, 0.0],
            [0.0, 0.0, 0.0, 1.0],
            [1.0 / inertia, 0.0, 0.0, -damping / inertia],
        ]
    )
    b_c = np.array([[0.0], [wn**2], [0.0], [0.0]])
    ad, bd, *_ = cont2discrete((a_c, b_c, np.eye(4), np.zeros((4, 1))), dt, method="zoh")
    kp, kd = pd.kp, pd.kd
    # xi = (kp + kd/dt) v - kd/dt v_prev - kp theta - kd theta'
    k_x = np.array([[0.0, 0.0, -kp, -kd]])
    a = np.zeros((5, 5))
    a[:4, :4] = ad + bd @ k_x
    a[:4, 4:5] = bd * (-kd / dt)
    b = np.zeros((5, 1))
    b[:4] = bd * (kp + kd / dt)
    b[4, 0] = 1.0
    c = np.array([[0.0, 0.0, 1.0, 0.0, 0.0]])
    d = np.zeros((1, 1))
    return StateSpace(a, b, c, d)

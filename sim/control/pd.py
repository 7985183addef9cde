"""PD feedback of the planar FES scheme (paper 003, Fig. 4: the prestabilizer C(s)).

:math:`\\tau = K_p (v - \\vartheta) + K_d (\\dot v - \\dot\\vartheta)`, with the ILC
output :math:`v` as the loop's reference (serial arrangement), so ILC acts on
the closed loop :math:`P = CG / (1 + CG)`. Paper 003: :math:`K_p = 10`,
:math:`K_d = 2`.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["PDController"]


@dataclass(frozen=True)
class PDController:
    """Proportional-derivative feedback, torque demand in Nm from angles in rad.

    Parameters
    ----------
    kp : float
        Proportional gain :math:`K_p`, Nm/rad (10 in paper 003).
    kd : float
        Derivative gain :math:`K_d`, Nm s/rad (2 in paper 003).
    """

    kp: float = 10.0
    kd: float = 2.0

    def __post_init__(self) -> None:
        if not (self.kp >= 0 and self.kd >= 0):
            raise ValueError("PD gains must be >= 0")

    def __call__(self, v: float, v_rate: float, angle: float, rate: float) -> float:
        """Torque demand :math:`K_p (v - \\vartheta) + K_d (\\dot v - \\dot\\vartheta)`, Nm."""
        return self.kp * (v - angle) + self.kd * (v_rate - rate)

"""Two-input fuzzy logic controllers of paper 001 (Ju et al. 2005, Sec. II-B/C, Fig. 3).

Each scaled input (error E and error change EC) is mapped onto five triangular
membership functions LN, SN, ZE, SP, LP centred at -2, -1, 0, 1, 2 (a strong
partition: each triangle's feet are its neighbours' centres; the outer two
stay at 1 beyond their centres). A rule ``(E is A_i) and (EC is B_j) -> U is
C_ij`` fires with strength ``w = min(mu_A_i(E), mu_B_j(EC))`` and the output is
the centre of gravity of the consequents' centres, eq. (7):

    u = sum_k w_k B_k / sum_k w_k

(``B_k`` is the centre of the consequent's membership function, e.g. -1 for SN).
With a strong partition at most two memberships per input are non-zero, so at
most four rules fire and one evaluation costs a few microseconds in Python.
"""

from __future__ import annotations

import bisect
import itertools
from collections.abc import Sequence

__all__ = [
    "LABELS",
    "POSITION_RULES",
    "TUNER_I_RULES",
    "TUNER_P_RULES",
    "FuzzyController",
    "FuzzyPITuner",
    "position_controller",
    "position_surface",
]

LABELS: tuple[str, ...] = ("LN", "SN", "ZE", "SP", "LP")
CENTRES: tuple[float, ...] = (-2.0, -1.0, 0.0, 1.0, 2.0)

#: Position control rule table of paper 001, Fig. 3(b): rows E, columns EC.
POSITION_RULES: tuple[tuple[str, ...], ...] = (
    ("LN", "LN", "LN", "LN", "LN"),  # E = LN
    ("LN", "SN", "SN", "ZE", "ZE"),  # E = SN
    ("SN", "SN", "ZE", "SP", "SP"),  # E = ZE
    ("ZE", "ZE", "SP", "SP", "LP"),  # E = SP
    ("LP", "LP", "LP", "LP", "LP"),  # E = LP
)

#: Fuzzy PI tuner, P part (not printed in paper 001; *default*, chosen so the
#: tuner does what the paper says it does: Fig. 7(b) faster with less overshoot,
#: Fig. 8 less error under disturbance). Rows E, columns EC; output in units of
#: K_P / 2. Far from the set point the proportional gain rises (faster rise);
#: close to it while the error is closing fast it falls (the joint coasts in:
#: less overshoot); settled at the set point it is raised by half (SP), so the
#: loop is stiffer against the subject's disturbing force.
TUNER_P_RULES: tuple[tuple[str, ...], ...] = (
    ("LP", "LP", "LP", "LP", "SP"),  # E = LN
    ("LP", "SP", "SP", "ZE", "SN"),  # E = SN
    ("LN", "SN", "SP", "SN", "LN"),  # E = ZE
    ("SN", "ZE", "SP", "SP", "LP"),  # E = SP
    ("SP", "LP", "LP", "LP", "LP"),  # E = LP
)

#: Fuzzy PI tuner, I part (*default*): less integral action while the error is
#: large (less wind-up and overshoot), more close to the set point.
TUNER_I_RULES: tuple[tuple[str, ...], ...] = (
    ("LN", "LN", "LN", "LN", "LN"),
    ("SN", "ZE", "ZE", "ZE", "SN"),
    ("ZE", "SP", "LP", "SP", "ZE"),
    ("SN", "ZE", "ZE", "ZE", "SN"),
    ("LN", "LN", "LN", "LN", "LN"),
)


def _memberships(x: float, centres: Sequence[float]) -> list[tuple[int, float]]:
    """Non-zero memberships ``(index, degree)`` of ``x`` in a strong triangular partition."""
    n = len(centres)
    if not x > centres[0]:  # also catches NaN: treated as the far negative end
        return [(0, 1.0)]
    if x >= centres[-1]:
        return [(n - 1, 1.0)]
    if centres is CENTRES:  # the default unit spacing: no search needed
        k = int(x + 2.0)
        frac = x + 2.0 - k
        return [(k, 1.0)] if frac == 0.0 else [(k, 1.0 - frac), (k + 1, frac)]
    k = bisect.bisect_right(centres, x) - 1
    lo, hi = centres[k], centres[k + 1]
    frac = (x - lo) / (hi - lo)
    if frac == 0.0:
        return [(k, 1.0)]
    return [(k, 1.0 - frac), (k + 1, frac)]


class FuzzyController:
    """A two-input Mamdani controller with min inference and eq. (7) defuzzification.

    Parameters
    ----------
    rules : 5 x 5 table of labels
        ``rules[i][j]`` is the consequent for E = ``LABELS[i]``, EC = ``LABELS[j]``.
    input_centres : sequence of 5 floats
        Centres of LN..LP on the scaled input axis (default -2..2).
    output_centres : sequence of 5 floats
        Centres ``B`` of the consequents LN..LP (default -2..2).
    """

    def __init__(
        self,
        rules: Sequence[Sequence[str]],
        input_centres: Sequence[float] = CENTRES,
        output_centres: Sequence[float] = CENTRES,
    ) -> None:
        if len(input_centres) != len(LABELS) or len(output_centres) != len(LABELS):
            raise ValueError("need five input and five output centres")
        if any(not b > a for a, b in itertools.pairwise(input_centres)):
            raise ValueError("input centres must be strictly increasing")
        if len(rules) != len(LABELS) or any(len(r) != len(LABELS) for r in rules):
            raise ValueError("the rule table must be 5 x 5")
        index = {name: k for k, name in enumerate(LABELS)}
        try:
            self._table = [[float(output_centres[index[c]]) for c in row] for row in rules]
        except KeyError as exc:
            raise ValueError(f"unknown label {exc.args[0]!r}; use {LABELS}") from None
        self.rules = tuple(tuple(r) for r in rules)
        centres = tuple(float(c) for c in input_centres)
        self.centres = CENTRES if centres == CENTRES else centres

    def __call__(self, e: float, ec: float) -> float:
        """Output for scaled error ``e`` and scaled error change ``ec`` (eq. 7)."""
        return self.infer(_memberships(e, self.centres), _memberships(ec, self.centres))

    def infer(self, mu_e: list[tuple[int, float]], mu_ec: list[tuple[int, float]]) -> float:
        """Eq. (7) from the non-zero memberships of E and EC (min rule strength)."""
        num = 0.0
        den = 0.0
        for i, a in mu_e:
            row = self._table[i]
            for j, b in mu_ec:
                w = a if a < b else b
                num += w * row[j]
                den += w
        return num / den


def position_controller() -> FuzzyController:
    """The position controller of paper 001 (Fig. 3 rule table), output in [-2, 2]."""
    return FuzzyController(POSITION_RULES)


def position_surface(n: int = 41) -> dict[str, list[float] | list[list[float]]]:
    """The position controller's output on an ``n x n`` grid over [-2, 2]^2.

    Returns ``{"e": [...], "ec": [...], "u": [[...]]}`` with ``u[i][j]`` the output
    for ``e[i]``, ``ec[j]`` (what ``rehab fuzzy-surface --json`` prints).
    """
    if not n >= 2:
        raise ValueError(f"n must be >= 2, got {n!r}")
    flc = position_controller()
    axis = [-2.0 + 4.0 * k / (n - 1) for k in range(n)]
    u = [[flc(e, ec) for ec in axis] for e in axis]
    return {"e": axis, "ec": list(axis), "u": u}


class FuzzyPITuner:
    """Fuzzy PI tuner of the force loop, eq. (8) of paper 001.

    ``tau_F = tau_T (K_P + K_Pc) + integral of tau_T (K_I + K_Ic) dt`` where
    ``K_Pc``, ``K_Ic`` come from two fuzzy logics on the scaled torque error and
    its change and saturate at ``K_P``, ``K_I`` (their maximal values equal the
    conventional gains, Sec. II-C).

    Parameters
    ----------
    kp, ki : float
        Conventional PI gains (paper: 0.6 and 0.06).
    error_scale, change_scale : float
        Input scaling: the scaled inputs are ``error_scale * tau_T`` and
        ``change_scale * delta tau_T`` (on the -2..2 universe).
    enabled : bool
        False gives the conventional PI controller alone.
    """

    def __init__(
        self,
        kp: float = 0.6,
        ki: float = 0.06,
        *,
        error_scale: float = 1.0,
        change_scale: float = 1.0,
        enabled: bool = True,
    ) -> None:
        for name, value in (
            ("kp", kp),
            ("ki", ki),
            ("error_scale", error_scale),
            ("change_scale", change_scale),
        ):
            if not value >= 0:
                raise ValueError(f"{name} must be >= 0, got {value!r}")
        self.kp, self.ki = float(kp), float(ki)
        self.error_scale, self.change_scale = float(error_scale), float(change_scale)
        self.enabled = enabled
        self._p = FuzzyController(TUNER_P_RULES)
        self._i = FuzzyController(TUNER_I_RULES)
        self.integral = 0.0
        self._last = 0.0

    def reset(self) -> None:
        self.integral = 0.0
        self._last = 0.0

    def gains(self, error: float, change: float) -> tuple[float, float]:
        """``(K_P + K_Pc, K_I + K_Ic)`` for this torque error and its change."""
        if not self.enabled:
            return self.kp, self.ki
        mu_e = _memberships(self.error_scale * error, self._p.centres)
        mu_ec = _memberships(self.change_scale * change, self._p.centres)
        kpc = 0.5 * self.kp * self._p.infer(mu_e, mu_ec)  # output centres +-2 -> +-K_P
        kic = 0.5 * self.ki * self._i.infer(mu_e, mu_ec)
        return self.kp + kpc, self.ki + kic

    def step(self, error: float, dt: float) -> float:
        """One control period of eq. (8): the force controller's output for ``error``.

        ``K_I`` is per second (rectangular integration over the period ``dt``),
        as in the one-joint model of eq. (9) where ``K_I / K_P = 0.1``.
        """
        if not dt > 0:
            raise ValueError(f"dt must be > 0, got {dt!r}")
        change = error - self._last
        self._last = error
        kp, ki = self.gains(error, change)
        self.integral += error * ki * dt
        return error * kp + self.integral

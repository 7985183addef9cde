"""Paper 001's Fig. 5: the root locus of the one-joint force loop against ``K_P`` at ``K_E = 1``.

The model is Fig. 4's (:mod:`sim.analysis.force_loop`): the joint ``1 / (h11 s^2 + b_f s)``
(eq. 9), driven through ``K_M`` by a PI with ``K_I / K_P`` fixed, the contact a gain
``F = K_E theta``. The paper: "We set K_I/K_P as -0.1 and determined K_P empirically. Fig. 5
showed the effects of changing K_P, when K_E was assumed to be 1, on the system root loci.
The system was stable as long as K_P was greater than zero." (The minus sign is the paper's
error convention, force measured minus desired; with the error ``desired - measured`` used
here the ratio is +0.1, the gains 0.6 and 0.06 of the paper's controller.)

Two loci are computed:

- **continuous time**, the paper's figure: the roots of the closed-loop characteristic
  polynomial ``h11 s^3 + b_f s^2 + K_M K_E K_P s + K_M K_E K_I`` (Routh: stable for every
  ``K_P > 0`` exactly when ``b_f > h11 K_I / K_P``, a condition that does not depend on
  ``K_P``: the paper's sentence is this);
- **sampled**, the loop as the station runs it (50 Hz, zero-order hold, the PI of
  :func:`sim.analysis.sampled_stability.one_joint_loop`): its poles in the z-plane, mapped to
  ``s = ln(z) / T`` for comparison, and the largest ``K_P`` that keeps them inside the unit
  circle. Sampling bounds the stable range; the continuous figure cannot show it.

The "solid squares" of the figure are the poles at the chosen ``K_P`` (0.6).
"""

from __future__ import annotations

import cmath
import math
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from sim.analysis.force_loop import ForceLoopParams
from sim.analysis.sampled_stability import one_joint_loop

__all__ = ["RootLocus", "continuous_poles", "fig5", "root_locus", "sampled_poles"]

FloatArray = npt.NDArray[np.float64]
ComplexArray = npt.NDArray[np.complex128]

#: the paper's |K_I / K_P| and K_E of Fig. 5
KI_OVER_KP = 0.1
FIG5_K_E = 1.0


def continuous_poles(params: ForceLoopParams, kp: float, ratio: float = KI_OVER_KP) -> ComplexArray:
    """Closed-loop poles of the continuous loop (s-plane), ``K_I = ratio * kp``."""
    k = params.k_m * params.k_e
    roots = np.roots([params.h11, params.b_f, k * kp, k * ratio * kp])
    return np.asarray(sorted(roots, key=lambda r: (r.real, r.imag)), dtype=np.complex128)


def sampled_poles(params: ForceLoopParams, kp: float, ratio: float = KI_OVER_KP) -> ComplexArray:
    """Closed-loop poles of the 50 Hz ZOH loop (z-plane), ``K_I = ratio * kp``."""
    z = np.linalg.eigvals(one_joint_loop(params, kp=kp, ki=ratio * kp))
    return np.asarray(sorted(z, key=lambda r: (abs(r), r.imag)), dtype=np.complex128)


@dataclass(frozen=True)
class RootLocus:
    """Poles over a ``K_P`` grid: ``s`` continuous, ``z`` sampled (one row per ``K_P``)."""

    kp: FloatArray
    s: ComplexArray
    z: ComplexArray
    ratio: float
    params: ForceLoopParams

    @property
    def continuous_stable(self) -> npt.NDArray[np.bool_]:
        return np.asarray(np.all(self.s.real < 0.0, axis=1))

    @property
    def sampled_stable(self) -> npt.NDArray[np.bool_]:
        return np.asarray(np.all(np.abs(self.z) < 1.0, axis=1))


def root_locus(
    params: ForceLoopParams | None = None,
    kp: npt.ArrayLike | None = None,
    ratio: float = KI_OVER_KP,
) -> RootLocus:
    """Both loci over ``kp`` (default 60 values, 1e-3 to 1e3) at ``params.k_e``."""
    p = params if params is not None else ForceLoopParams(k_e=FIG5_K_E)
    grid = np.logspace(-3, 3, 60) if kp is None else np.asarray(kp, dtype=np.float64)
    if not np.all(grid > 0):
        raise ValueError("K_P values must be > 0")
    s = np.array([continuous_poles(p, float(g), ratio) for g in grid])
    z = np.array([sampled_poles(p, float(g), ratio) for g in grid])
    return RootLocus(kp=grid, s=s, z=z, ratio=ratio, params=p)


def _max_stable_kp(p: ForceLoopParams, ratio: float, hi: float = 1e4) -> float:
    """The largest ``K_P`` whose sampled loop is stable (bisection in ``log K_P``)."""

    def stable(kp: float) -> bool:
        return bool(np.all(np.abs(sampled_poles(p, kp, ratio)) < 1.0))

    lo = 1e-6
    if not stable(lo):
        return 0.0
    if stable(hi):
        return math.inf
    for _ in range(60):
        mid = math.sqrt(lo * hi)
        lo, hi = (mid, hi) if stable(mid) else (lo, mid)
    return lo


def fig5(params: ForceLoopParams | None = None, chosen_kp: float = 0.6) -> dict[str, object]:
    """Fig. 5 as figures: the paper's claim tested on both loci, the chosen poles."""
    p = params if params is not None else ForceLoopParams(k_e=FIG5_K_E)
    locus = root_locus(p)
    s_chosen = continuous_poles(p, chosen_kp)
    z_chosen = sampled_poles(p, chosen_kp)
    kp_max = _max_stable_kp(p, KI_OVER_KP)
    routh_ratio_limit = p.b_f / p.h11  # stable for every K_P > 0 iff K_I/K_P below this

    def pole(c: complex) -> list[float]:
        return [round(c.real, 6), round(c.imag, 6)]

    return {
        "definition": (
            "closed-loop poles of Fig. 4's one-joint loop (h11 s^3 + b_f s^2 + K_M K_E K_P s "
            "+ K_M K_E K_I) over K_P in [1e-3, 1e3], K_I/K_P = 0.1, K_E = 1; continuous "
            "(the paper's figure) and 50 Hz ZOH (the station's loop)"
        ),
        "paper": "stable as long as K_P > 0",
        "params": {"h11": p.h11, "b_f": p.b_f, "k_m": p.k_m, "k_e": p.k_e},
        "continuous_stable_share": float(np.mean(locus.continuous_stable)),
        "routh_ki_over_kp_limit": routh_ratio_limit,
        "verdict_continuous": "agree" if bool(np.all(locus.continuous_stable)) else "disagree",
        "sampled_max_stable_kp": kp_max,
        "sampled_stable_share": float(np.mean(locus.sampled_stable)),
        "verdict_sampled": (
            "agree"
            if math.isinf(kp_max)
            else f"disagree: the 50 Hz loop is stable to K_P {kp_max:.3g}"
        ),
        "chosen_kp": chosen_kp,
        "chosen_poles_s": [pole(c) for c in s_chosen],
        "chosen_poles_z": [pole(c) for c in z_chosen],
        "chosen_poles_z_as_s": [pole(cmath.log(c) / p.period_s) for c in z_chosen if c != 0],
    }


if __name__ == "__main__":  # python -m sim.analysis.root_locus: Fig. 5 as JSON
    import json

    print(json.dumps(fig5(), indent=2))

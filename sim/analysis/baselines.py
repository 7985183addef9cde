"""Fair baselines for planar_hybrid's fuzzy position controller (paper 001, Fig. 10).

The rule, stated before any comparison is run (and never fitted to the figure
being compared):

1. The paper's PI keeps its published structure and gains (``K_P = 0.6``,
   ``K_I = 0.06``, so ``K_I / K_P = 0.1``).
2. ``K_s``, which the paper does not give, is chosen so that the PI's
   proportional stiffness at the end point, ``K_P K_s``, equals the fuzzy
   controller's small-error stiffness: the slope of its output torque per
   metre of normal error at zero error and zero error change
   (:func:`fuzzy_small_error_gains`). The fuzzy controller is not touched.
3. A PID baseline (PI with damping) is tuned with the same effort, to the same
   small-error point: the same ``K_P``, ``K_I``, ``K_s`` and a derivative gain
   giving the fuzzy controller's small-error damping (its slope per m/s of
   normal speed).

:func:`compare` runs the station's robot-alone and passive trials with the
fuzzy controller, the calibrated PI (``HybridGains.k_s``), the rule's PI and
the PID, and the PI's error over a range of ``K_s`` (its sensitivity).
"""

from __future__ import annotations

import statistics
from dataclasses import replace
from typing import Any

from sim.control.fuzzy import position_controller
from sim.control.hybrid import HybridController, HybridGains

__all__ = ["K_S_FACTORS", "compare", "fuzzy_small_error_gains", "matched_gains", "run_trials"]

#: Multiples of the rule's K_s over which the PI's sensitivity is shown.
K_S_FACTORS = (0.0625, 0.25, 0.5, 1.0, 2.0)


def fuzzy_small_error_gains(
    gains: HybridGains | None = None, period_s: float = 0.02, step: float = 1e-3
) -> dict[str, float]:
    """The fuzzy position controller's slopes at zero error and zero change.

    Its scaled inputs are ``position_error_scale x tau_N`` and
    ``position_change_scale x delta tau_N``, its output ``position_output_nm x u``;
    the projection onto the normal (``n^T J^-T``) undoes ``J^T n``, so per metre
    of normal error the end-point force is ``out x scale_e x K_s x du/de``
    (stiffness, N/m) and per m/s ``out x scale_c x K_s x T x du/dec``
    (damping, N s/m). Slopes by central differences of the rule table.
    """
    g = gains if gains is not None else HybridGains()
    flc = position_controller()
    du_de = (flc(step, 0.0) - flc(-step, 0.0)) / (2 * step)
    du_dc = (flc(0.0, step) - flc(0.0, -step)) / (2 * step)
    return {
        "du_de": du_de,
        "du_dec": du_dc,
        "stiffness_n_per_m": g.position_output_nm * g.position_error_scale * g.k_s * du_de,
        "damping_n_s_per_m": g.position_output_nm
        * g.position_change_scale
        * g.k_s
        * period_s
        * du_dc,
    }


def matched_gains(gains: HybridGains | None = None) -> dict[str, HybridGains]:
    """The rule's PI and PID gains (see the module docstring)."""
    g = gains if gains is not None else HybridGains()
    fz = fuzzy_small_error_gains(g)
    k_s = fz["stiffness_n_per_m"] / g.kp
    kd = fz["damping_n_s_per_m"] / k_s
    return {
        "pi": replace(g, k_s_baseline=k_s),
        "pid": replace(g, k_s_baseline=k_s, kd_position=kd),
    }


def run_trials(
    controller: str,
    gains: HybridGains,
    *,
    mode: str,
    trials: int,
    trajectory: str = "left_oblique",
) -> dict[str, Any]:
    """``trials`` trials of planar_hybrid in ``mode`` with ``controller`` ("fuzzy", "pi", "pid").

    The station is built for the PI baseline and, for "pid", given the PID
    controller (the protocol names "fuzzy" and "pi" only). A protective stop
    ends its trial (counted). Returns the mean and sd of the mean path error
    (cm) and the number of stopped trials.
    """
    from sim.patient import ArmAnthropometrics
    from sim.protocol import PlanarHybridProtocol
    from sim.runner import BatchSink, run_session
    from sim.stations.planar_hybrid import PlanarHybridStation

    protocol = PlanarHybridProtocol(
        trials=trials,
        mode=mode,  # type: ignore[arg-type]
        controller="fuzzy" if controller == "fuzzy" else "pi",
        trajectory=trajectory,  # type: ignore[arg-type]
    )
    station = PlanarHybridStation(protocol, ArmAnthropometrics(), seed=1, gains=gains)
    if controller == "pid":
        station.controller = HybridController(station.path, station.robot, "pid", gains)
    sink = BatchSink(on_trip="finish")
    errors = []
    for k in range(trials):
        run_session(station, sink, start=k, stop=k + 1)
        errors.append(float(sink.results[-1].metrics["mean_path_error_cm"]))
    return {
        "mean_path_error_cm": statistics.fmean(errors),
        "sd_cm": statistics.stdev(errors) if len(errors) > 1 else 0.0,
        "protective_stops": sink.protective_stops,
        "trials": trials,
    }


def compare(trials: int = 3, modes: tuple[str, ...] = ("robot_alone", "passive")) -> dict[str, Any]:
    """The fair-baseline comparison and the PI's sensitivity to ``K_s`` (paper 001, Fig. 10)."""
    base = HybridGains()
    fz = fuzzy_small_error_gains(base)
    matched = matched_gains(base)
    k_s_rule = matched["pi"].k_s_baseline
    out: dict[str, Any] = {
        "rule": (
            "PI keeps K_P 0.6, K_I 0.06; K_s = fuzzy small-error stiffness / K_P; PID adds "
            "K_D for the fuzzy small-error damping; stated before the runs, not fitted"
        ),
        "fuzzy_small_error": fz,
        "k_s_rule_n_per_m": k_s_rule,
        "kd_position_s": matched["pid"].kd_position,
        "k_s_calibrated_n_per_m": base.k_s,
        "paper_cm": {
            "robot_alone": {"fuzzy": 0.148, "pi": 0.853},
            "passive": {"fuzzy": 0.086, "pi": 1.014},
        },
        "modes": {},
    }
    for mode in modes:
        fuzzy = run_trials("fuzzy", base, mode=mode, trials=trials)
        rows: dict[str, Any] = {
            "fuzzy": fuzzy,
            "pi_calibrated": run_trials("pi", base, mode=mode, trials=trials),
            "pi_rule": run_trials("pi", matched["pi"], mode=mode, trials=trials),
            "pid_rule": run_trials("pid", matched["pid"], mode=mode, trials=trials),
        }
        f = fuzzy["mean_path_error_cm"]
        for key in ("pi_calibrated", "pi_rule", "pid_rule"):
            rows[key]["ratio_to_fuzzy"] = rows[key]["mean_path_error_cm"] / f if f > 0 else None
        scan = []
        for factor in K_S_FACTORS:
            g = replace(base, k_s_baseline=k_s_rule * factor)
            res = run_trials("pi", g, mode=mode, trials=trials)
            res["k_s_n_per_m"] = k_s_rule * factor
            res["ratio_to_fuzzy"] = res["mean_path_error_cm"] / f if f > 0 else None
            scan.append(res)
        rows["pi_k_s_scan"] = scan
        out["modes"][mode] = rows
    return out

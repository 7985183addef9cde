"""Fidelity benchmark of ``planar_fes``: paper 003's planar results beside this simulation.

``SUBJECTS`` virtual *unimpaired* subjects (impairment 0: no spasticity, normal
tone, full capacity; anthropometrics drawn around the defaults; each with its own
true muscle). As in the paper's preliminary study the muscle is identified
first (isometric staircase test, arm locked at 90 deg elbow) and the controllers
use only the fit. Then, for each of the four tasks (20 / 40 deg, slow 12.5 s /
fast 10 s), ``TRIALS`` trials of phase-lead ILC (eq. 9, L = 0.2, lambda = 35)
and, separately, of adjoint ILC (eq. 10, K = 0.2), PD K_p = 10, K_d = 2, no
assist-as-needed scaling, 30 s rest between trials (fatigue recovers partly).
Norm-optimal ILC (S7-S10, Q = 30, R = 1) runs as a third condition beside
them, and the two baselines of :mod:`sim.ilc_extra` as a fourth and fifth
(:data:`BASELINE_LAWS`: P-type ``v + L e``, L = 0.2, i.e. phase lead without the
lead; robust norm-optimal, the Q = 30 step times beta = 0.5); the paper's
planar study used none of the three. :func:`cohort_baseline_figures` gives the
baselines' rows of the cohort bench (:mod:`sim.fidelity.cohort`).

Voluntary participation is 0: the paper's subjects were not shown the
trajectory before or during the test, so they cannot track the moving spot
(and the robot holds the shoulder). A voluntary tracker of the spot would also
act as a second feedback loop on the task's reference, in parallel with the PD
on the ILC's ``v``: it lowers the DC gain of the loop ILC learns on, P(1) =
K_p / (K_p + eta K_v), and so slows phase-lead learning to 1 - L P(1) per
trial. Assumptions (not from the paper): 0.05 Nm low-pass involuntary torque
noise (not repeating), encoder noise 2 mrad.

Reported: RMS error per trial and the last trial's mean (sd) beside Table 1,
for every law; the share of subjects whose adjoint RMS is within 10 % of the
final trial's from trial 5 on (Fig. 11: "convergence within five trials"; the
old rule, falling monotonically over trials 1-5, beside it); phase-lead minimum RMS (Fig. 8:
3.2 mm); first- and last-trial pulse width and saturation (Fig. 10), split into
the 5 s wait and the movement, with the mean FES torque; the fitted
IRC and LAD against the true ones; the cost of one norm-optimal update (N = 500)
and the batch real-time factor.
"""

from __future__ import annotations

import itertools
import math
import statistics
import time
from typing import Any

import numpy as np

from sim.fidelity.cohort import CONVERGENCE, ci95, convergence_trial
from sim.ilc import NormOptimal
from sim.patient import ArmAnthropometrics
from sim.protocol import PlanarFesProtocol
from sim.station import TrialResult, run_trial
from sim.stations.planar_fes import WAIT_S, PlanarFesStation

__all__ = ["BASELINE_LAWS", "SUBJECTS", "TRIALS", "cohort_baseline_figures", "run"]

SUBJECTS = 10
TRIALS = 10
CONDITIONS = (("slow", 20), ("slow", 40), ("fast", 20), ("fast", 40))
#: Table 1 of paper 003: mean (sd) of the last-trial RMS error, 18 subjects, mm.
TABLE_1 = {
    "slow_20": (9.41, 5.67),
    "slow_40": (10.22, 6.07),
    "fast_20": (12.18, 6.94),
    "fast_40": (12.93, 6.87),
}
PARTICIPATION = 0.0
REST_S = 30.0
#: Baselines of :mod:`sim.ilc_extra`, selectable in the station (not in paper 003): the
#: protocol fields of each. P-type's L is phase lead's (lambda = 0); the robust law's Q is
#: norm-optimal's, its beta the default of ``RobustNormOptimal``.
BASELINE_LAWS: dict[str, dict[str, Any]] = {
    "p_type": {"ilc_gain": 0.2},
    "robust_norm_optimal": {"norm_optimal_q": 30.0, "robust_beta": 0.5},
}
#: What each baseline is, for the figures' definitions.
BASELINE_DEFINITIONS = {
    "p_type": "P-type ILC, v_{k+1}(t) = v_k(t) + L e_k(t), "
    f"L = {BASELINE_LAWS['p_type']['ilc_gain']:g} (sim.ilc_extra.PType; paper 003's eq. 9 "
    "with lambda = 0)",
    "robust_norm_optimal": "robust norm-optimal ILC, v_{k+1} = v_k + beta (G^T Q G + R)^-1 "
    f"G^T Q e_k, Q = {BASELINE_LAWS['robust_norm_optimal']['norm_optimal_q']:g}, R = 1, "
    f"beta = {BASELINE_LAWS['robust_norm_optimal']['robust_beta']:g}, G the nominal closed "
    "loop from the identified model (sim.ilc_extra.RobustNormOptimal)",
}
LAWS = {
    "phase_lead": {"ilc_gain": 0.2, "ilc_lead_samples": 35},
    "adjoint": {"ilc_gain": 0.2},
    # not in paper 003's planar study; its 3-D Newton ILC uses Q = 30 I, R = I inside
    "norm_optimal": {"norm_optimal_q": 30.0},
    **BASELINE_LAWS,
}
#: The laws of the paper's planar results (Figs. 8-11, Table 1): the pulse-width figures.
PAPER_LAWS = ("phase_lead", "adjoint")


class _Clock:
    def __init__(self) -> None:
        self.sim_s = 0.0
        self.wall_s = 0.0
        self.cpu_s = 0.0


def _subject_arm(k: int) -> ArmAnthropometrics:
    rng = np.random.default_rng([2003, k])
    return ArmAnthropometrics(
        upper_arm_length_m=float(rng.uniform(0.27, 0.34)),
        forearm_length_m=float(rng.uniform(0.24, 0.30)),
        hand_length_m=float(rng.uniform(0.17, 0.21)),
        mass_kg=float(rng.uniform(55.0, 95.0)),
    )


def _protocol(seed: int, **fields: Any) -> PlanarFesProtocol:
    return PlanarFesProtocol(
        impairment=0.0,
        participation=PARTICIPATION,
        assist_as_needed=False,
        unassisted_tracking=False,
        rest_s=REST_S,
        seed=seed,
        **fields,
    )


def _identify(k: int) -> tuple[dict[str, float], dict[str, float], float, float]:
    """Identification trial of subject k: fitted params, true params, F_m at 90 deg, VAF."""
    station = PlanarFesStation(_protocol(k, trials=1, identification="always"), _subject_arm(k))
    run_trial(station, 0)
    model = station.identified_model
    assert model is not None
    fm90 = station.patient.fm(math.pi / 2, 0.0)
    return dict(model["params"]), station.patient.true_params, fm90, float(model["vaf_percent"])


def _session(
    k: int, params: dict[str, float], law: str, speed: str, angle: int, clock: _Clock
) -> list[TrialResult]:
    protocol = _protocol(
        k,
        trials=TRIALS,
        tasks=[{"angle_deg": angle, "speed": speed}],
        identification="never",
        ilc_law=law,
        **LAWS[law],
    )
    station = PlanarFesStation(
        protocol, _subject_arm(k), context={"muscle_model": {"params": params, "age_days": 0.0}}
    )
    out = []
    for i in range(TRIALS):
        start, cpu = time.perf_counter(), time.process_time()
        out.append(run_trial(station, i)[0])
        clock.wall_s += time.perf_counter() - start
        clock.cpu_s += time.process_time() - cpu
        clock.sim_s += out[-1].duration_s
    return out


def _stat(
    values: list[float], unit: str, paper: float | None = None, **extra: Any
) -> dict[str, Any]:
    metric: dict[str, Any] = {
        "value": float(statistics.fmean(values)),
        "unit": unit,
        "sd": float(statistics.stdev(values)) if len(values) > 1 else 0.0,
    }
    if paper is not None:
        metric["paper"] = paper
    metric.update(extra)
    return metric


def _irc_error_pct(fit: dict[str, float], true: dict[str, float], fm90: float) -> float:
    """RMS over 0-300 us of fitted minus true isometric torque curve, % of the true peak.

    The true curve is the fresh muscle at the test angle (peak times F_m(90 deg)).
    """
    from sim.muscle import HammersteinMuscle

    grid = np.linspace(0.0, 300.0, 301)
    true_curve = fm90 * HammersteinMuscle.from_params(true).torque_curve(grid)
    fit_curve = HammersteinMuscle.from_params(fit).torque_curve(grid)
    peak = fm90 * true["peak_torque_nm"]
    return float(100.0 * np.sqrt(np.mean((fit_curve - true_curve) ** 2)) / peak)


def _norm_optimal_ms(params: dict[str, float]) -> float:
    station = PlanarFesStation(
        _protocol(0, identification="never"),
        ArmAnthropometrics(),
        context={"muscle_model": {"params": params, "age_days": 0.0}},
    )
    a, b, c, d = station.nominal_plant.at(0)
    law = NormOptimal(a, b, c, d, 30.0, 1.0, n_samples=500)
    rng = np.random.default_rng(0)
    u, e = np.zeros((500, 1)), 0.01 * rng.standard_normal((500, 1))
    times = []
    for _ in range(30):
        start = time.perf_counter()
        law.update(u, e)
        times.append(time.perf_counter() - start)
    return 1000.0 * statistics.median(times)


def run(subjects: int = SUBJECTS) -> dict[str, dict[str, Any]]:
    """Run the benchmark; returns metrics in the benchmark format of :mod:`sim.fidelity`."""
    clock = _Clock()
    metrics: dict[str, dict[str, Any]] = {}
    fits = [_identify(k) for k in range(subjects)]
    rms: dict[tuple[str, str], list[list[float]]] = {}
    pw_first: list[float] = []
    pw_last: list[float] = []
    pw_parts: dict[str, list[float]] = {}
    peak_first: list[float] = []
    sat_first: list[float] = []
    sat_last: list[float] = []
    for law in LAWS:
        for speed, angle in CONDITIONS:
            cond = f"{speed}_{angle}"
            runs = rms.setdefault((law, cond), [])
            for k in range(subjects):
                results = _session(k, fits[k][0], law, speed, angle, clock)
                runs.append([r.rms_error for r in results])
                if law not in PAPER_LAWS:
                    continue
                for when, r in (("first", results[0]), ("last", results[-1])):
                    wait = r.samples["t"] < WAIT_S
                    pw = r.samples["pw_triceps_us"]
                    pw_parts.setdefault(f"wait_{when}", []).append(float(np.mean(pw[wait])))
                    pw_parts.setdefault(f"movement_{when}", []).append(float(np.mean(pw[~wait])))
                    torque = float(np.mean(r.samples["tau_fes_nm"]))
                    pw_parts.setdefault(f"torque_{when}", []).append(torque)
                pw_first.append(results[0].metrics["mean_pulse_width_us"])
                pw_last.append(results[-1].metrics["mean_pulse_width_us"])
                peak_first.append(results[0].metrics["peak_pulse_width_us"])
                sat_first.append(results[0].metrics["saturated_share"])
                sat_last.append(results[-1].metrics["saturated_share"])
    for speed, angle in CONDITIONS:
        cond = f"{speed}_{angle}"
        paper_mean, paper_sd = TABLE_1[cond]
        adj = rms[("adjoint", cond)]
        pl = rms[("phase_lead", cond)]
        converged = [convergence_trial(r) <= 5 for r in adj]
        metrics[f"adjoint_converged_within_5_share_{cond}"] = {
            "value": float(np.mean(converged)),
            "unit": "1",
            "paper": 1.0,
            "definition": CONVERGENCE + " (whole-trial RMS); converged within five: n <= 5",
            "monotone_over_1_5_share": float(
                np.mean([all(b < a for a, b in itertools.pairwise(r[:5])) for r in adj])
            ),
        }
        by_trial_adj = [float(np.mean([r[i] for r in adj])) for i in range(TRIALS)]
        by_trial_pl = [float(np.mean([r[i] for r in pl])) for i in range(TRIALS)]
        metrics[f"adjoint_last_rms_mm_{cond}"] = _stat(
            [r[-1] for r in adj], "mm", paper_mean, paper_sd=paper_sd, by_trial=by_trial_adj
        )
        metrics[f"phase_lead_last_rms_mm_{cond}"] = _stat(
            [r[-1] for r in pl],
            "mm",
            5.0 if cond == "slow_20" else paper_mean,
            paper_sd=None if cond == "slow_20" else paper_sd,
            by_trial=by_trial_pl,
        )
        metrics[f"phase_lead_min_rms_mm_{cond}"] = _stat(
            [min(r) for r in pl], "mm", 3.2 if cond == "slow_20" else None
        )
        nopt = rms[("norm_optimal", cond)]
        metrics[f"norm_optimal_last_rms_mm_{cond}"] = _stat(
            [r[-1] for r in nopt],
            "mm",
            by_trial=[float(np.mean([r[i] for r in nopt])) for i in range(TRIALS)],
            note="Q = 30, R = 1 on the nominal closed loop; not in the paper's planar study",
        )
        for law, definition in BASELINE_DEFINITIONS.items():
            runs = rms[(law, cond)]
            metrics[f"{law}_last_rms_mm_{cond}"] = _stat(
                [r[-1] for r in runs],
                "mm",
                by_trial=[float(np.mean([r[i] for r in runs])) for i in range(TRIALS)],
                definition=f"RMS error of the last of {TRIALS} trials (whole trial), mm; "
                + definition,
                note="a baseline of sim/ilc_extra.py, not in the paper's planar study",
            )
        metrics[f"first_trial_rms_mm_{cond}"] = _stat([r[0] for r in adj + pl], "mm")
    metrics["pulse_width_first_trial_us"] = _stat(pw_first, "us")
    metrics["pulse_width_last_trial_us"] = _stat(pw_last, "us")
    metrics["pulse_width_peak_first_trial_us"] = _stat(peak_first, "us", 300.0)
    for when in ("first", "last"):
        metrics[f"pulse_width_wait_{when}_trial_us"] = _stat(pw_parts[f"wait_{when}"], "us")
        metrics[f"pulse_width_movement_{when}_trial_us"] = _stat(pw_parts[f"movement_{when}"], "us")
        metrics[f"fes_torque_{when}_trial_nm"] = _stat(pw_parts[f"torque_{when}"], "Nm")
    metrics["saturation_share_first_trial"] = _stat(sat_first, "1")
    metrics["saturation_share_last_trial"] = _stat(sat_last, "1")
    metrics["irc_identification_error_pct"] = _stat(
        [_irc_error_pct(fit, true, fm90) for fit, true, fm90, _ in fits], "%"
    )
    metrics["lad_identification_error_pct"] = _stat(
        [
            100.0
            * abs(fit["natural_frequency_rad_s"] - true["natural_frequency_rad_s"])
            / true["natural_frequency_rad_s"]
            for fit, true, _, _ in fits
        ],
        "%",
    )
    metrics["identification_vaf_pct"] = _stat([vaf for *_, vaf in fits], "%")
    metrics["norm_optimal_update_ms"] = {
        "value": _norm_optimal_ms(fits[0][0]),
        "unit": "ms",
        "n_samples": 500,
    }
    metrics["trial_realtime_factor"] = {
        "value": clock.sim_s / clock.wall_s if clock.wall_s > 0 else 0.0,
        "unit": "x",
        "note": "simulated trial time / wall time, batch, one process (shared machine)",
    }
    metrics["trial_realtime_factor_cpu"] = {
        "value": clock.sim_s / clock.cpu_s if clock.cpu_s > 0 else 0.0,
        "unit": "x",
        "note": "simulated trial time / CPU time of this process",
    }
    metrics["subjects"] = {"value": float(subjects), "unit": "1", "paper": 10.0}
    return metrics


def cohort_baseline_figures(
    rows: list[dict[str, Any]], trials: int, window: str
) -> dict[str, dict[str, Any]]:
    """The cohort rows of :data:`BASELINE_LAWS`: last-trial RMS per task, beside adjoint's.

    ``rows`` are the cohort's patients, each with ``{law}_{speed}_{angle}`` series
    (``movement`` and ``whole`` RMS per trial, mm) for every baseline and for
    ``adjoint`` (Table 1's law); ``window`` the cohort's definition of the samples.
    No published value (the paper used neither law): the figure reports our mean and
    95 % CI, the paired difference from adjoint on the same patients and its CI
    (``vs_adjoint_mm``), and the convergence trial by :data:`CONVERGENCE`.
    """
    figs: dict[str, dict[str, Any]] = {}
    for law, definition in BASELINE_DEFINITIONS.items():
        for speed, angle in CONDITIONS:
            cond = f"{speed}_{angle}"
            series = [r[f"{law}_{cond}"] for r in rows]
            adjoint = [r[f"adjoint_{cond}"] for r in rows]
            move = [s["movement"][-1] for s in series]
            whole = [s["whole"][-1] for s in series]
            figs[f"{law}_last_rms_mm_{cond}"] = {
                "definition": {
                    "paper": "not in paper 003 (its planar study used phase-lead and adjoint "
                    "ILC): a baseline beside Table 1's adjoint rows",
                    "law": definition,
                    "samples": "RMS of the hand's distance to the moving spot, mm; " + window,
                    "trials": f"the last of {trials} trials, one per patient, {speed} "
                    f"{angle} deg; the same patients, identified models and PD as adjoint's",
                    "vs_adjoint_mm": "per patient, this law's last-trial RMS minus adjoint's "
                    "(K = 0.2), movement only",
                    "convergence": CONVERGENCE + " (movement only)",
                    "unit_of_n": "subjects",
                },
                **ci95(move),
                "unit": "mm",
                "whole_trial": ci95(whole),
                "paper": None,
                "test": "none",
                "verdict": "no published value",
                "vs_adjoint_mm": ci95(
                    [m - a["movement"][-1] for m, a in zip(move, adjoint, strict=True)]
                ),
                "convergence_trial": ci95(
                    [float(convergence_trial(s["movement"])) for s in series]
                ),
                "by_trial": [
                    float(np.mean([s["movement"][i] for s in series])) for i in range(trials)
                ],
            }
    return figs

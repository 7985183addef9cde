"""Cohort fidelity: each published figure by the paper's own definition, on N virtual patients.

``run_cohort(station, n)`` draws ``n`` virtual patients of the figure's population
preset (:mod:`sim.population`, default ``"unimpaired"``: no voluntary help, no
spasticity, resting tone), runs each patient's trials in a process pool (one BLAS
thread a worker), and returns, for every published figure the station's bench
computes:

- ``definition``: the samples counted and the window, the trials counted and, where
  the paper speaks of convergence, the rule (``CONVERGENCE``);
- the cohort's ``value`` (mean), ``sd``, ``ci_low`` / ``ci_high`` (95 %, t) over the
  patients, for the movement-only window and the whole trial (``whole_trial``);
- ``paper`` (and ``paper_sd``, ``paper_n``), the ``test`` fixed in :data:`TEST_PLAN`
  before the run, its result and a ``verdict``, ``"agree"`` or ``"disagree"``.

The tests (alpha = 5 %):

- the paper gives mean, sd and n: Welch's t test on the summary statistics
  (``scipy.stats.ttest_ind_from_stats(equal_var=False)``), with the difference
  (ours minus the paper's) and its 95 % Welch-Satterthwaite confidence interval;
- the paper's n is trials of one subject (paper 001): the same test on the trials
  of one virtual subject, patient 0 (the verdict); the share of the cohort's
  patients whose own trials agree is reported beside it;
- the paper gives one value: that value inside our 95 % CI of the cohort mean;
- the paper gives a share ("all four subjects"): that share inside the exact
  (Clopper-Pearson) 95 % CI of ours.

Figures with no published number (a sweep shown only as curves) carry
``verdict: "no published value"``.
"""

from __future__ import annotations

import itertools
import math
import multiprocessing
import os
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from typing import Any

import numpy as np
from scipy import stats

__all__ = [
    "ALPHA",
    "CONVERGENCE",
    "TEST_PLAN",
    "convergence_trial",
    "run_cohort",
    "share_test",
    "value_in_ci",
    "welch",
]

ALPHA = 0.05
#: convergence, where a paper claims it and does not define it
CONVERGENCE = (
    "the first trial n from which every trial's RMS is within 10 % of the final (last) trial's RMS"
)
#: Fixed before any run: the population preset, the default cohort size and the test.
TEST_PLAN: dict[str, dict[str, Any]] = {
    station: {"preset": "unimpaired", "n": 30, "alpha": ALPHA}
    for station in ("planar_hybrid", "planar_fes", "exo3d_fes")
}


# --------------------------------------------------------------------------- statistics


def ci95(values: Sequence[float]) -> dict[str, float]:
    """Mean, sd and the 95 % t confidence interval of the mean."""
    x = np.asarray(values, dtype=np.float64)
    n = int(x.shape[0])
    mean = float(np.mean(x))
    sd = float(np.std(x, ddof=1)) if n > 1 else 0.0
    half = float(stats.t.ppf(0.975, n - 1) * sd / math.sqrt(n)) if n > 1 else 0.0
    return {"value": mean, "sd": sd, "ci_low": mean - half, "ci_high": mean + half, "n": n}


def welch(
    mean: float, sd: float, n: float, paper_mean: float, paper_sd: float, paper_n: float
) -> dict[str, Any]:
    """Welch's test on summary statistics; difference (ours - paper's) and its 95 % CI."""
    res = stats.ttest_ind_from_stats(mean, sd, n, paper_mean, paper_sd, paper_n, equal_var=False)
    v1, v2 = sd**2 / n, paper_sd**2 / paper_n
    se = math.sqrt(v1 + v2)
    df = (v1 + v2) ** 2 / (v1**2 / (n - 1) + v2**2 / (paper_n - 1)) if se > 0 else 1.0
    half = float(stats.t.ppf(0.975, df)) * se
    diff = mean - paper_mean
    p = float(res.pvalue)
    return {
        "test": "welch",
        "t": float(res.statistic),
        "df": float(df),
        "p": p,
        "difference": diff,
        "difference_ci_low": diff - half,
        "difference_ci_high": diff + half,
        "verdict": "agree" if p >= ALPHA else "disagree",
    }


def value_in_ci(values: Sequence[float], paper: float) -> dict[str, Any]:
    """The paper's single value inside our 95 % CI of the mean."""
    c = ci95(values)
    inside = c["ci_low"] <= paper <= c["ci_high"]
    return {
        "test": "paper value inside our 95 % CI",
        "difference": c["value"] - paper,
        "verdict": "agree" if inside else "disagree",
    }


def share_test(flags: Sequence[bool], paper_share: float) -> dict[str, Any]:
    """The paper's share inside the exact (Clopper-Pearson) 95 % CI of our share."""
    k, n = int(sum(bool(f) for f in flags)), len(flags)
    ci = stats.binomtest(k, n).proportion_ci(confidence_level=0.95, method="exact")
    inside = float(ci.low) <= paper_share <= float(ci.high)
    return {
        "test": "paper share inside our exact 95 % CI",
        "value": k / n,
        "ci_low": float(ci.low),
        "ci_high": float(ci.high),
        "n": n,
        "verdict": "agree" if inside else "disagree",
    }


def convergence_trial(rms: Sequence[float], tolerance: float = 0.10) -> int:
    """1-based first trial from which every RMS is within ``tolerance`` of the last one."""
    final = float(rms[-1])
    n = len(rms)
    for i in range(n - 1, -1, -1):
        if abs(float(rms[i]) - final) > tolerance * final:
            return i + 2
    return 1


def _rms(x: np.ndarray) -> float:
    return float(np.sqrt(np.mean(x**2))) if x.size else 0.0


# --------------------------------------------------------------------------- workers


def _one_blas_thread() -> None:
    for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ[var] = "1"


def _planar_fes_patient(job: tuple[int, str, int]) -> dict[str, Any]:
    from sim.population import draw
    from sim.protocol import PlanarFesProtocol
    from sim.station import run_trial
    from sim.stations.planar_fes import WAIT_S, PlanarFesStation

    k, preset, trials = job
    patient = draw(preset, k)

    def station(**fields: Any) -> PlanarFesStation:
        context: dict[str, Any] = {"virtual_patient": patient.record()}
        model = fields.pop("muscle_model", None)
        if model is not None:
            context["muscle_model"] = model
        protocol = PlanarFesProtocol(
            impairment=0.0,
            participation=0.0,
            assist_as_needed=False,
            unassisted_tracking=False,
            rest_s=30.0,
            seed=k,
            **fields,
        )
        return PlanarFesStation(protocol, patient.arm(), context=context)

    ident = station(trials=1, identification="always")
    run_trial(ident, 0)
    model = ident.identified_model
    stored = {"params": model["params"], "age_days": 0.0} if model else None

    def series(law: str, speed: str, angle: int, **gains: Any) -> dict[str, list[float]]:
        st = station(
            trials=trials,
            tasks=[{"angle_deg": angle, "speed": speed}],
            identification="never",
            ilc_law=law,
            muscle_model=stored,
            **gains,
        )
        out: dict[str, list[float]] = {k_: [] for k_ in ("whole", "movement", "pw_move")}
        out.update(peak_pw=[], saturated=[])
        for i in range(trials):
            r = run_trial(st, i)[0]
            move = r.samples["t"] >= WAIT_S
            err = r.samples["error_mm"]
            pw = r.samples["pw_triceps_us"]
            out["whole"].append(_rms(err))
            out["movement"].append(_rms(err[move]))
            out["pw_move"].append(float(np.mean(pw[move])))
            out["peak_pw"].append(float(np.max(pw)))
            out["saturated"].append(float(r.metrics.get("saturated_share", 0.0)))
        return out

    result: dict[str, Any] = {"patient": k}
    for speed in ("slow", "fast"):
        for angle in (20, 40):
            result[f"adjoint_{speed}_{angle}"] = series("adjoint", speed, angle, ilc_gain=0.2)
    from sim.fidelity.planar_fes import BASELINE_LAWS

    for law, fields in BASELINE_LAWS.items():  # sim/ilc_extra.py's laws, beside Table 1's
        for speed in ("slow", "fast"):
            for angle in (20, 40):
                result[f"{law}_{speed}_{angle}"] = series(law, speed, angle, **fields)
    for lam in LAMBDAS:
        result[f"phase_lead_lambda_{lam}"] = series(
            "phase_lead", "slow", 20, ilc_gain=0.2, ilc_lead_samples=lam
        )
    return result


def _speed_adjustments(speed: np.ndarray, period_s: float) -> tuple[float, float]:
    """Adjustments of a speed record: local extrema per second and their mean swing (cm/s).

    An adjustment is a turn of the speed (a sign change of its first difference);
    its amplitude the absolute speed change between consecutive turns.
    """
    if speed.size < 3:
        return 0.0, 0.0
    sign = np.sign(np.diff(speed))
    moving = np.flatnonzero(sign != 0.0)
    s_nz = sign[moving]
    turns = moving[1:][s_nz[1:] != s_nz[:-1]]  # d[j] turns: the extremum is speed[j]
    rate = float(turns.size / (speed.size * period_s))
    if turns.size < 2:
        return rate, 0.0
    return rate, float(np.mean(np.abs(np.diff(speed[turns]))))


def _y_reversal_distance(path: Any, progress: np.ndarray) -> np.ndarray:
    """Arc-length distance (m) of each sample's path point to the nearest y-reversal.

    A y-reversal is a node where the path tangent's y component changes sign
    (paper 001 Fig. 12's arrows: where the subject changes direction left-right in
    the robot's y axis). ``inf`` everywhere when the path has none.
    """
    ty = path.tangents[:, 1]
    nodes = np.flatnonzero(np.sign(ty[1:]) != np.sign(ty[:-1])) + 1
    if nodes.size == 0:
        return np.full(progress.shape, np.inf)
    rev = nodes * path.segment_length
    gap = np.abs(progress[:, None] - rev[None, :])
    if path.closed:
        gap = np.minimum(gap, path.length - gap)
    return np.asarray(gap.min(axis=1), dtype=np.float64)


#: arc length either side of a y-reversal counted as "at the reversal", m (Fig. 12 figure)
REVERSAL_WINDOW_M = 0.03


def _planar_hybrid_patient(job: tuple[int, str, int]) -> dict[str, Any]:
    from dataclasses import replace

    from sim.control.hybrid import HybridGains
    from sim.population import draw
    from sim.protocol import PlanarHybridProtocol
    from sim.runner import BatchSink, run_session
    from sim.stations.planar_hybrid import CONTROL_PERIOD_S, PlanarHybridStation

    k, preset, trials = job
    patient = draw(preset, k)
    result: dict[str, Any] = {"patient": k}
    for key, condition in HYBRID_CONDITIONS.items():
        fields = dict(condition)
        loop_on = bool(fields.pop("guide_force_loop", False))
        feedforward = bool(fields.pop("force_feedforward", True))
        controller_index = bool(fields.pop("subject_reads_controller_index", False))
        protocol = PlanarHybridProtocol(trials=trials, **fields)
        gains = None if feedforward else replace(HybridGains(), force_feedforward=False)
        st = PlanarHybridStation(
            protocol,
            patient.arm(),
            seed=k,
            gains=gains,
            context={"virtual_patient": patient.record()},
        )
        st.guide_force_loop = loop_on
        st.subject_reads_controller_index = controller_index
        sink = BatchSink(on_trip="finish")
        rows: dict[str, list[float]] = {
            name: []
            for name in (
                "whole",
                "movement",
                "max_whole",
                "max_movement",
                "force_t",
                "completed",
                "speed_mean",
                "speed_cv",
                "speed_error_rms",
                "adjust_rate",
                "adjust_amplitude",
                "normal_force_ratio",
                "normal_force_peak_at_reversal",
            )
        }
        for i in range(trials):
            run_session(st, sink, start=i, stop=i + 1)
            r = sink.results[-1]
            err = r.samples["path_error_cm"]
            prog = r.samples["progress_m"]
            move = (prog > 0.0) & (prog < st.path.length)
            rows["whole"].append(float(np.mean(err)) if err.size else 0.0)
            rows["movement"].append(float(np.mean(err[move])) if move.any() else 0.0)
            rows["max_whole"].append(float(np.max(err)) if err.size else 0.0)
            rows["max_movement"].append(float(np.max(err[move])) if move.any() else 0.0)
            if "force_t_n" in r.samples and err.size:
                late = r.samples["t"] >= 0.5
                rows["force_t"].append(float(np.mean(r.samples["force_t_n"][late])))
            rows["completed"].append(r.metrics["completed"])
            if move.sum() < 3:
                continue
            # Fig. 10 / 12: the end point's speed over the movement, cm/s
            speed = 100.0 * r.samples["speed_m_s"][move]
            rows["speed_mean"].append(float(np.mean(speed)))
            rows["speed_cv"].append(float(np.std(speed) / max(float(np.mean(speed)), 1e-9)))
            rate, amplitude = _speed_adjustments(speed, CONTROL_PERIOD_S)
            rows["adjust_rate"].append(rate)
            rows["adjust_amplitude"].append(amplitude)
            if protocol.mode != "active":
                # the guided target's speed (the target velocity of Fig. 10)
                tx, ty = r.samples["target_x"], r.samples["target_y"]
                target = 100.0 * np.hypot(np.gradient(tx), np.gradient(ty)) / CONTROL_PERIOD_S
                rows["speed_error_rms"].append(_rms(speed - target[move]))
            elif st.path.closed:
                # Fig. 12, fourth column: |F_N| at the y-reversals against elsewhere
                f_n = np.abs(r.samples["force_n_n"][move])
                near = _y_reversal_distance(st.path, prog[move]) <= REVERSAL_WINDOW_M
                if near.any() and (~near).any():
                    rows["normal_force_ratio"].append(
                        float(np.mean(f_n[near]) / max(float(np.mean(f_n[~near])), 1e-9))
                    )
                    rows["normal_force_peak_at_reversal"].append(float(near[np.argmax(f_n)]))
        rows["protective_stops"] = [float(sink.protective_stops)]
        result[key] = rows
    return result


#: paper 003 Fig. 21: Newton ILC (Q = 30 I, R = I) on "a long off center and a medium off
#: center trajectory"; read here as the task between front and side at 100 % and 80 % reach
FIG21_TASKS: dict[str, tuple[str, float]] = {"long": ("between", 1.0), "medium": ("between", 0.8)}


def _exo3d_patient(job: tuple[int, str, int, str]) -> dict[str, Any]:
    from sim.population import draw
    from sim.protocol import Exo3dFesProtocol
    from sim.station import run_trial
    from sim.stations.exo3d_fes import Exo3dFesStation

    k, preset, trials, task = job
    patient = draw(preset, k)
    padding, movement = 5.0, 10.0
    # Table 2: front and side, phase-lead; Fig. 21: "fig21_long" / "fig21_medium", Newton
    fig21 = FIG21_TASKS.get(task.removeprefix("fig21_")) if task.startswith("fig21_") else None
    target, reach = fig21 if fig21 is not None else (task, 0.8)
    protocol = Exo3dFesProtocol(
        trials=trials,
        task=target,  # type: ignore[arg-type]
        reach_fraction=reach,
        movement_s=movement,
        padding_s=padding,
        algorithm="newton" if fig21 is not None else "phase_lead",
        newton_q=30.0,
        newton_r=1.0,
        impairment=1.0,  # what the controller assumes: no voluntary help
        spasticity=0.0,
        elbow_tone_nm_per_rad=1.0,
        support_fraction=0.8,
        rest_s=20.0,
        seed=k,
    )
    st = Exo3dFesStation(
        protocol, patient.arm(), seed=k, context={"virtual_patient": patient.record()}
    )
    out: dict[str, Any] = {"patient": k, "task": task, "events": []}
    for joint in ("b", "e"):
        out[f"{joint}_whole"] = []
        out[f"{joint}_movement"] = []
    for i in range(trials):
        r, events = run_trial(st, i)
        out["events"].extend(e.cause for e in events)
        t = r.samples["t"]
        move = (t >= padding) & (t <= padding + movement)
        for joint in ("b", "e"):
            err = r.samples[f"q_ref_{joint}"] - r.samples[f"q_{joint}"]
            out[f"{joint}_whole"].append(_rms(err))
            out[f"{joint}_movement"].append(_rms(err[move]))
    return out


#: paper 003 Fig. 8's sweep of the phase-lead lambda (samples); 35 is the paper's choice
LAMBDAS = (20, 35, 50)
#: paper 001 Fig. 7(a)'s K_P values (K_I = K_P / 10)
KP_SWEEP = (0.06, 0.6, 6.0, 60.0)
#: paper 001's conditions: Fig. 10 (left oblique), Fig. 11 (three lines, 10 N), Fig. 12
HYBRID_CONDITIONS: dict[str, dict[str, Any]] = {
    "robot_alone_fuzzy": {
        "mode": "robot_alone",
        "controller": "fuzzy",
        "trajectory": "left_oblique",
    },
    "robot_alone_pi": {"mode": "robot_alone", "controller": "pi", "trajectory": "left_oblique"},
    "passive_fuzzy": {"mode": "passive", "controller": "fuzzy", "trajectory": "left_oblique"},
    "passive_pi": {"mode": "passive", "controller": "pi", "trajectory": "left_oblique"},
    # departure switch: the guide force through the closed force loop (the station's
    # default feeds it forward with the loop off)
    "robot_alone_fuzzy_loop_on": {
        "mode": "robot_alone",
        "controller": "fuzzy",
        "trajectory": "left_oblique",
        "guide_force_loop": True,
    },
    "passive_fuzzy_loop_on": {
        "mode": "passive",
        "controller": "fuzzy",
        "trajectory": "left_oblique",
        "guide_force_loop": True,
    },
    # departure switch: eq. (8)'s PI on the force error alone, no J^T feedforward of the
    # desired force (HybridGains.force_feedforward); with no feedforward the guided
    # modes need the force loop on to move at all
    **{
        f"{mode}_{ctl}_paper_form": {
            "mode": mode,
            "controller": ctl,
            "trajectory": "left_oblique",
            "guide_force_loop": True,
            "force_feedforward": False,
        }
        for mode in ("robot_alone", "passive")
        for ctl in ("fuzzy", "pi")
    },
    "active_left_oblique_no_feedforward": {
        "mode": "active",
        "trajectory": "left_oblique",
        "load_n": 10.0,
        "force_feedforward": False,
    },
    "circle_ccw_no_feedforward": {
        "mode": "active",
        "trajectory": "circle",
        "direction": "ccw",
        "load_n": 10.0,
        "force_feedforward": False,
    },
    # departure switch: the active subject reads the controller's encoder-based path index
    # (PlanarHybridStation.subject_reads_controller_index) instead of finding their own
    "active_left_oblique_controller_index": {
        "mode": "active",
        "trajectory": "left_oblique",
        "load_n": 10.0,
        "subject_reads_controller_index": True,
    },
    "circle_ccw_controller_index": {
        "mode": "active",
        "trajectory": "circle",
        "direction": "ccw",
        "load_n": 10.0,
        "subject_reads_controller_index": True,
    },
    **{
        f"active_{line}": {"mode": "active", "trajectory": line, "load_n": 10.0}
        for line in ("left_oblique", "straight", "right_oblique")
    },
    **{
        f"{shape}_{d}": {"mode": "active", "trajectory": shape, "direction": d, "load_n": 10.0}
        for shape in ("circle", "figure_eight")
        for d in ("cw", "ccw")
    },
}


# --------------------------------------------------------------------------- figures


def _figure(
    definition: dict[str, str],
    unit: str,
    movement: Sequence[float],
    whole: Sequence[float],
    paper: Any,
    test: dict[str, Any],
    **extra: Any,
) -> dict[str, Any]:
    out: dict[str, Any] = {
        "definition": definition,
        **ci95(movement),
        "unit": unit,
        "whole_trial": ci95(whole),
        "paper": paper,
        **test,
    }
    out.update(extra)
    return out


def _planar_fes_figures(rows: list[dict[str, Any]], trials: int) -> dict[str, dict[str, Any]]:
    from sim.fidelity.planar_fes import TABLE_1, cohort_baseline_figures

    figs: dict[str, dict[str, Any]] = {}
    window = (
        "movement only: samples of the 50 Hz record from the end of the 5 s wait to the "
        "end of the task (whole_trial: every sample, the wait included)"
    )
    for cond, (paper_mean, paper_sd) in TABLE_1.items():
        key = f"adjoint_{cond}"
        move = [r[key]["movement"][-1] for r in rows]
        whole = [r[key]["whole"][-1] for r in rows]
        c = ci95(move)
        figs[f"table1_last_rms_mm_{cond}"] = _figure(
            {
                "paper": "paper 003 Table 1: mean (sd) of the last-trial RMS error, 18 subjects",
                "samples": "RMS of the hand's distance to the moving spot, mm; " + window,
                "trials": f"the last of {trials} adjoint ILC trials (K = 0.2), one per patient",
                "unit_of_n": "subjects",
            },
            "mm",
            move,
            whole,
            paper_mean,
            welch(c["value"], c["sd"], c["n"], paper_mean, paper_sd, 18),
            paper_sd=paper_sd,
            paper_n=18,
            whole_trial_test=welch(
                ci95(whole)["value"], ci95(whole)["sd"], len(whole), paper_mean, paper_sd, 18
            ),
            by_trial=[float(np.mean([r[key]["movement"][i] for r in rows])) for i in range(trials)],
        )
    for speed in ("slow", "fast"):
        n_move, n_whole = [], []
        for r in rows:
            for angle in (20, 40):
                s = r[f"adjoint_{speed}_{angle}"]
                n_move.append(float(convergence_trial(s["movement"])))
                n_whole.append(float(convergence_trial(s["whole"])))
        test = share_test([n <= 5 for n in n_move], 1.0)
        figs[f"fig11_adjoint_converged_within_5_{speed}"] = _figure(
            {
                "paper": "paper 003 Fig. 11: 'convergence can be achieved within five trials' "
                "(adjoint, K = 0.2, four subjects: all four)",
                "samples": "per-trial RMS error, mm; " + window,
                "trials": f"{trials} trials, both angles (20 and 40 deg) per patient",
                "convergence": CONVERGENCE + "; converged within five when n <= 5",
                "unit_of_n": "subject-tasks",
            },
            "trial",
            n_move,
            n_whole,
            1.0,
            {k_: v for k_, v in test.items() if k_ not in ("value", "ci_low", "ci_high", "n")},
            share_converged_within_5=test["value"],
            share_ci_low=test["ci_low"],
            share_ci_high=test["ci_high"],
            share_converged_within_5_whole_trial=float(np.mean([n <= 5 for n in n_whole])),
            paper_note="value: the mean convergence trial n; the test is on the share n <= 5",
        )
        # the paper: model error, noise and disturbances "degrade the property of monotonic
        # error convergence" (no share given); ours: a trial's RMS above the one before it
        series = [r[f"adjoint_{speed}_{a}"] for r in rows for a in (20, 40)]
        not_mono = [
            float(any(b > a for a, b in zip(s_["movement"], s_["movement"][1:], strict=False)))
            for s_ in series
        ]
        not_mono_whole = [
            float(any(b > a for a, b in zip(s_["whole"], s_["whole"][1:], strict=False)))
            for s_ in series
        ]
        share = share_test([bool(x) for x in not_mono], 1.0)
        figs[f"adjoint_not_monotone_share_{speed}"] = _figure(
            {
                "paper": "paper 003 (planar, adjoint): model uncertainty, unmodelled dynamics, "
                "non-repeating disturbances and noise 'degrade the property of monotonic error "
                "convergence'; no share is published",
                "samples": "per-trial RMS error, mm; " + window,
                "trials": f"trials 1-{trials}; not monotone: some trial's RMS above the one "
                "before it",
                "unit_of_n": "subject-tasks",
            },
            "share",
            not_mono,
            not_mono_whole,
            None,
            {"test": "none", "verdict": "no published value"},
            share_ci_low=share["ci_low"],
            share_ci_high=share["ci_high"],
        )
        last_move = [r[f"adjoint_{speed}_{a}"]["movement"][-1] for r in rows for a in (20, 40)]
        last_whole = [r[f"adjoint_{speed}_{a}"]["whole"][-1] for r in rows for a in (20, 40)]
        test10 = share_test([x < 10.0 for x in last_move], 1.0)
        figs[f"fig11_last_rms_below_10mm_{speed}"] = _figure(
            {
                "paper": "paper 003 Fig. 11: 'an RMS tracking error of less than 10 mm over the "
                "course of the movement is possible in all cases' (four subjects: all four)",
                "samples": "RMS error of the last trial, mm; " + window,
                "trials": f"the last of {trials} adjoint trials, both angles per patient",
                "unit_of_n": "subject-tasks",
            },
            "mm",
            last_move,
            last_whole,
            1.0,
            {k_: v for k_, v in test10.items() if k_ not in ("value", "ci_low", "ci_high", "n")},
            share_below_10mm=test10["value"],
            share_ci_low=test10["ci_low"],
            share_ci_high=test10["ci_high"],
        )
    pl = [r["phase_lead_lambda_35"] for r in rows]
    fig8 = {
        "paper": "paper 003 Fig. 8: one subject, phase-lead (L = 0.2, lambda = 35), slow "
        "trajectory, K_p = 10, K_d = 2: 'converges to approximately 5 mm with a minimum "
        "value of 3.2 mm'",
        "samples": "per-trial RMS error, mm; " + window,
        "trials": f"{trials} trials per patient",
        "unit_of_n": "one subject (a single value): compared with our cohort's 95 % CI",
    }
    mins = [min(s["movement"]) for s in pl]
    figs["fig8_phase_lead_min_rms_mm"] = _figure(
        {**fig8, "trials": f"the smallest of {trials} trials' RMS per patient"},
        "mm",
        mins,
        [min(s["whole"]) for s in pl],
        3.2,
        value_in_ci(mins, 3.2),
    )
    last = [s["movement"][-1] for s in pl]
    figs["fig8_phase_lead_last_rms_mm"] = _figure(
        {**fig8, "trials": f"the last of {trials} trials per patient ('converges to ~5 mm')"},
        "mm",
        last,
        [s["whole"][-1] for s in pl],
        5.0,
        value_in_ci(last, 5.0),
    )
    sweep = {
        str(lam): {
            "last_rms_mm": ci95([r[f"phase_lead_lambda_{lam}"]["movement"][-1] for r in rows]),
            "min_rms_mm": ci95([min(r[f"phase_lead_lambda_{lam}"]["movement"]) for r in rows]),
        }
        for lam in LAMBDAS
    }
    best = min(LAMBDAS, key=lambda lam: sweep[str(lam)]["last_rms_mm"]["value"])
    best_vals = [r[f"phase_lead_lambda_{best}"]["movement"][-1] for r in rows]
    figs["fig8_lambda_sweep_best_last_rms_mm"] = _figure(
        {**fig8, "trials": f"the last of {trials} trials at each lambda in {list(LAMBDAS)}"},
        "mm",
        best_vals,
        [r[f"phase_lead_lambda_{best}"]["whole"][-1] for r in rows],
        None,
        {"test": "none", "verdict": "no published value"},
        best_lambda=best,
        sweep=sweep,
        paper_note="the paper shows the sweep as curves only; it chose lambda = 35",
    )
    peak = [s["peak_pw"][0] for s in pl]
    figs["fig10_first_trial_peak_pulse_width_us"] = _figure(
        {
            "paper": "paper 003 Fig. 10(a): 'the stimulation applied during k = 1 saturates "
            "at 300 us' (one subject, phase-lead, lambda = 35, slow)",
            "samples": "largest triceps pulse width of trial 1, every sample (whole trial)",
            "trials": "trial 1 per patient",
            "unit_of_n": "one subject (a single value)",
        },
        "us",
        peak,
        peak,
        300.0,
        value_in_ci(peak, 300.0),
        saturated_share_first_trial=ci95([s["saturated"][0] for s in pl]),
    )
    drop = [s["pw_move"][-1] - s["pw_move"][0] for s in pl]
    ci = ci95(drop)
    figs["fig10_movement_pulse_width_change_us"] = _figure(
        {
            "paper": "paper 003 Fig. 10(a): further trials 'produce lower levels of "
            "stimulation over the course of the trial' (a direction, no number)",
            "samples": "mean triceps pulse width over the movement (after the 5 s wait)",
            "trials": f"trial {trials} minus trial 1 per patient",
            "unit_of_n": "one subject (a direction): our 95 % CI wholly below 0 agrees",
        },
        "us",
        drop,
        drop,
        "< 0",
        {
            "test": "our 95 % CI of the change wholly below 0",
            "verdict": "agree" if ci["ci_high"] < 0.0 else "disagree",
        },
    )
    figs.update(cohort_baseline_figures(rows, trials, window))
    return figs


def _planar_hybrid_figures(rows: list[dict[str, Any]], trials: int) -> dict[str, dict[str, Any]]:
    figs: dict[str, dict[str, Any]] = {}
    window = (
        "mean over the 50 Hz control periods of the end point's distance to the path, cm; "
        "movement only: periods with the path progress strictly between start and end "
        "(whole_trial: every period of the trial)"
    )
    published = {
        "fig10_robot_alone_fuzzy": ("robot_alone_fuzzy", 0.148, 0.016, 9, "Fig. 10"),
        "fig10_robot_alone_pi": ("robot_alone_pi", 0.853, 0.096, 9, "Fig. 10"),
        "fig10_passive_fuzzy": ("passive_fuzzy", 0.086, 0.021, 9, "Fig. 10"),
        "fig10_passive_pi": ("passive_pi", 1.014, 0.298, 9, "Fig. 10"),
        "fig11_active_10n_left_oblique": ("active_left_oblique", 0.432, 0.098, 9, "Fig. 11"),
        "fig11_active_10n_straight": ("active_straight", 0.250, 0.029, 9, "Fig. 11"),
        "fig11_active_10n_right_oblique": ("active_right_oblique", 0.595, 0.122, 9, "Fig. 11"),
    }
    for name, (key, paper_mean, paper_sd, paper_n, fig) in published.items():
        means = [float(np.mean(r[key]["movement"])) for r in rows]
        whole = [float(np.mean(r[key]["whole"])) for r in rows]
        per_patient = []
        for r in rows:
            x = r[key]["movement"]
            per_patient.append(
                welch(
                    float(np.mean(x)),
                    float(np.std(x, ddof=1)),
                    len(x),
                    paper_mean,
                    paper_sd,
                    paper_n,
                )
            )
        primary = per_patient[0]
        n_note = (
            "nine consecutive trials (stated)"
            if fig == "Fig. 11"
            else "'repeated trials', n not stated: 9 assumed (Fig. 11's count)"
        )
        x0 = rows[0][key]["whole"]
        figs[f"{name}_path_error_cm"] = _figure(
            {
                "paper": f"paper 001 {fig}: mean (sd) of the mean path errors for repeated "
                f"trials of one subject, {n_note}",
                "samples": window,
                "trials": f"{trials} trials per patient, each on its own seed",
                "unit_of_n": "trials of one subject: Welch on virtual patient 0's trials "
                "(the verdict); cohort: the share of patients whose trials agree",
            },
            "cm",
            means,
            whole,
            paper_mean,
            primary,
            paper_sd=paper_sd,
            paper_n=paper_n,
            patient0_trials_mean=float(np.mean(rows[0][key]["movement"])),
            patient0_trials_sd=float(np.std(rows[0][key]["movement"], ddof=1)),
            whole_trial_test=welch(
                float(np.mean(x0)),
                float(np.std(x0, ddof=1)),
                len(x0),
                paper_mean,
                paper_sd,
                paper_n,
            ),
            share_of_patients_agreeing=float(
                np.mean([p["verdict"] == "agree" for p in per_patient])
            ),
            incomplete_trials=int(sum(sum(1 for c in r[key]["completed"] if c == 0) for r in rows)),
        )
    for shape in ("circle", "figure_eight"):
        keys = [f"{shape}_cw", f"{shape}_ccw"]
        worst_move = [max(max(r[k_]["max_movement"]) for k_ in keys) for r in rows]
        worst_whole = [max(max(r[k_]["max_whole"]) for k_ in keys) for r in rows]
        test = share_test([w < 1.25 for w in worst_move], 1.0)
        figs[f"fig12_{shape}_max_path_error_cm"] = _figure(
            {
                "paper": "paper 001 Fig. 12: 'position error less than 1.25 cm during the whole "
                "trajectory in all four types of movements' (one subject)",
                "samples": "largest distance to the path of any 50 Hz period, cm; movement only "
                "(whole_trial: every period)",
                "trials": f"{trials} trials each way round (cw, ccw) per patient, the largest",
                "unit_of_n": "subjects: the paper's 'all' (1.0) inside our share's exact CI",
            },
            "cm",
            worst_move,
            worst_whole,
            1.0,
            {k_: v for k_, v in test.items() if k_ not in ("value", "ci_low", "ci_high", "n")},
            share_below_1_25_cm=test["value"],
            share_ci_low=test["ci_low"],
            share_ci_high=test["ci_high"],
            # a trial ended by a protective stop counts up to the stop: how many did
            protective_stops=int(sum(r[k_]["protective_stops"][0] for r in rows for k_ in keys)),
            incomplete_trials=int(
                sum(sum(1 for c in r[k_]["completed"] if c == 0) for r in rows for k_ in keys)
            ),
            trials_run=trials * len(keys) * len(rows),
        )
        force = [float(np.mean(r[k_]["force_t"])) for r in rows for k_ in keys if r[k_]["force_t"]]
        figs[f"fig12_{shape}_tangential_force_n"] = _figure(
            {
                "paper": "paper 001 Fig. 12: 'the control system kept a resistive load of 10 N'",
                "samples": "mean tangential force from 0.5 s to the end of the trial, N "
                "(negative: against the movement); the same for both windows",
                "trials": f"{trials} trials each way round per patient, their mean",
                "unit_of_n": "one value (-10 N) inside our 95 % CI",
            },
            "N",
            force,
            force,
            -10.0,
            value_in_ci(force, -10.0),
        )
    for mode in ("robot_alone", "passive"):
        off = [float(np.mean(r[f"{mode}_fuzzy"]["movement"])) for r in rows]
        on = [float(np.mean(r[f"{mode}_fuzzy_loop_on"]["movement"])) for r in rows]
        change = [b - a for a, b in zip(off, on, strict=True)]
        figs[f"departure_guide_force_loop_{mode}_fuzzy_cm"] = _figure(
            {
                "paper": "departure, not a paper figure: paper 001 runs its force loop (eq. 8) "
                "in every mode; here robot-alone and passive trials feed the guide force "
                "forward with the loop off",
                "samples": window,
                "trials": f"{trials} left-oblique trials per patient with the loop off and on",
                "unit_of_n": "patients: the mean path error with the loop on minus off",
            },
            "cm",
            change,
            [
                float(np.mean(r[f"{mode}_fuzzy_loop_on"]["whole"]))
                - float(np.mean(r[f"{mode}_fuzzy"]["whole"]))
                for r in rows
            ],
            None,
            {"test": "none", "verdict": "no published value"},
            loop_off=ci95(off),
            loop_on=ci95(on),
            loop_on_incomplete_trials=int(
                sum(sum(1 for c in r[f"{mode}_fuzzy_loop_on"]["completed"] if c == 0) for r in rows)
            ),
        )
    figs.update(_feedforward_departure(rows, trials, window))
    figs.update(_velocity_and_normal_force_figures(rows, trials))
    figs["fig7a_kp_sweep"] = _kp_sweep()
    figs["fig9_force_loop_stable_range_vs_k_e"] = _fig9_station_form()
    return figs


def _patient_means(rows: list[dict[str, Any]], key: str, field: str) -> list[float]:
    """Each patient's mean of ``field`` over the trials of condition ``key`` (NaN if none)."""
    return [float(np.mean(r[key][field])) if r[key][field] else math.nan for r in rows]


def _paired(a: list[float], b: list[float]) -> list[float]:
    """Per-patient differences ``b - a`` where both are measured."""
    return [y - x for x, y in zip(a, b, strict=True) if math.isfinite(x) and math.isfinite(y)]


def _direction_test(values: list[float], sign: int) -> dict[str, Any]:
    """The paper's direction: our 95 % CI wholly above 0 (``sign`` 1) or below 0 (-1)."""
    c = ci95(values)
    ok = c["ci_low"] > 0.0 if sign > 0 else c["ci_high"] < 0.0
    side = "above" if sign > 0 else "below"
    return {"test": f"our 95 % CI wholly {side} 0", "verdict": "agree" if ok else "disagree"}


def _feedforward_departure(
    rows: list[dict[str, Any]], trials: int, window: str
) -> dict[str, dict[str, Any]]:
    """The J^T feedforward of the desired force on and off (``HybridGains.force_feedforward``)."""
    figs: dict[str, dict[str, Any]] = {}
    paper = (
        "departure, not a paper figure: paper 001 eq. (8) is PI (+ fuzzy tuner) on the force "
        "error alone; here the desired tangential force is also fed forward through J^T. "
        "'paper form': no feedforward, force loop on"
    )
    for mode in ("robot_alone", "passive"):
        for ctl in ("fuzzy", "pi"):
            base = _patient_means(rows, f"{mode}_{ctl}", "movement")
            form = _patient_means(rows, f"{mode}_{ctl}_paper_form", "movement")
            base_w = _patient_means(rows, f"{mode}_{ctl}", "whole")
            form_w = _patient_means(rows, f"{mode}_{ctl}_paper_form", "whole")
            figs[f"departure_feedforward_{mode}_{ctl}_cm"] = _figure(
                {
                    "paper": paper,
                    "samples": window,
                    "trials": f"{trials} left-oblique trials per patient: as run (feedforward, "
                    "loop off) and in the paper's form (no feedforward, loop on)",
                    "unit_of_n": "patients: mean path error, paper form minus as run",
                },
                "cm",
                _paired(base, form),
                _paired(base_w, form_w),
                None,
                {"test": "none", "verdict": "no published value"},
                as_run=ci95(base),
                paper_form=ci95(form),
                paper_form_incomplete_trials=int(
                    sum(
                        sum(1 for c in r[f"{mode}_{ctl}_paper_form"]["completed"] if c == 0)
                        for r in rows
                    )
                ),
            )
    for key, base_key, label in (
        ("active_left_oblique_no_feedforward", "active_left_oblique", "active_left_oblique"),
        ("circle_ccw_no_feedforward", "circle_ccw", "circle_ccw"),
    ):
        f_on = _patient_means(rows, base_key, "force_t")
        f_off = _patient_means(rows, key, "force_t")
        e_on = _patient_means(rows, base_key, "movement")
        e_off = _patient_means(rows, key, "movement")
        figs[f"departure_feedforward_{label}_tangential_force_n"] = _figure(
            {
                "paper": paper + "; the active trial against a 10 N resistive load",
                "samples": "mean tangential force from 0.5 s to the end of the trial, N",
                "trials": f"{trials} trials per patient with the feedforward on and off",
                "unit_of_n": "patients: the mean force without the feedforward minus with it",
            },
            "N",
            _paired(f_on, f_off),
            _paired(f_on, f_off),
            None,
            {"test": "none", "verdict": "no published value"},
            with_feedforward=ci95([x for x in f_on if math.isfinite(x)]),
            without_feedforward=ci95([x for x in f_off if math.isfinite(x)]),
            path_error_cm_with=ci95(e_on),
            path_error_cm_without=ci95(e_off),
            protective_stops_with=int(sum(r[base_key]["protective_stops"][0] for r in rows)),
            protective_stops_without=int(sum(r[key]["protective_stops"][0] for r in rows)),
            incomplete_trials_without=int(
                sum(sum(1 for c in r[key]["completed"] if c == 0) for r in rows)
            ),
        )
    for base_key in ("active_left_oblique", "circle_ccw"):
        key = f"{base_key}_controller_index"
        own = _patient_means(rows, base_key, "movement")
        theirs = _patient_means(rows, key, "movement")
        own_w = _patient_means(rows, base_key, "whole")
        theirs_w = _patient_means(rows, key, "whole")
        figs[f"departure_subject_reads_controller_index_{base_key}_cm"] = _figure(
            {
                "paper": "departure, not a paper figure: a subject sees their own hand on the "
                "path; the switch hands the virtual subject the controller's encoder-based "
                "nearest-path index instead (PlanarHybridStation.subject_reads_controller_index)",
                "samples": window,
                "trials": f"{trials} active trials (10 N resistive) per patient, own search and "
                "controller's index",
                "unit_of_n": "patients: mean path error with the controller's index minus own",
            },
            "cm",
            _paired(own, theirs),
            _paired(own_w, theirs_w),
            None,
            {"test": "none", "verdict": "no published value"},
            own_search=ci95([x for x in own if math.isfinite(x)]),
            controller_index=ci95([x for x in theirs if math.isfinite(x)]),
            protective_stops_own=int(sum(r[base_key]["protective_stops"][0] for r in rows)),
            protective_stops_controller_index=int(sum(r[key]["protective_stops"][0] for r in rows)),
        )
    return figs


def _velocity_and_normal_force_figures(
    rows: list[dict[str, Any]], trials: int
) -> dict[str, dict[str, Any]]:
    """Paper 001 Fig. 10's velocity rows and Fig. 12's velocity and normal-force columns."""
    figs: dict[str, dict[str, Any]] = {}
    speed_samples = (
        "end-point speed of every 50 Hz period with the path progress strictly between start "
        "and end, cm/s; an adjustment is a turn of the speed (sign change of its difference), "
        "its amplitude the speed change between consecutive turns"
    )
    for mode in ("robot_alone", "passive"):
        fz, pi = f"{mode}_fuzzy", f"{mode}_pi"
        for field, sign, words in (
            ("adjust_rate", 1, "more frequent"),
            ("adjust_amplitude", -1, "smaller amplitude"),
        ):
            a, b = _patient_means(rows, pi, field), _patient_means(rows, fz, field)
            diff = _paired(a, b)
            unit = "1/s" if field == "adjust_rate" else "cm/s"
            figs[f"fig10_{mode}_speed_{field}_fuzzy_minus_pi"] = _figure(
                {
                    "paper": "paper 001 Fig. 10 (second and third rows): 'the velocity profile "
                    "derived from the fuzzy controller showed more frequent and smaller "
                    "amplitude adjustments' than PI (one subject, repeated trials; no number)",
                    "samples": speed_samples,
                    "trials": f"{trials} left-oblique trials per patient and controller, mean",
                    "unit_of_n": f"patients: fuzzy minus PI; the paper's '{words}' is the sign",
                },
                unit,
                diff,
                diff,
                "> 0" if sign > 0 else "< 0",
                _direction_test(diff, sign),
                fuzzy=ci95([x for x in b if math.isfinite(x)]),
                pi=ci95([x for x in a if math.isfinite(x)]),
                speed_error_rms_cm_s_fuzzy=ci95(_patient_means(rows, fz, "speed_error_rms")),
                speed_error_rms_cm_s_pi=ci95(_patient_means(rows, pi, "speed_error_rms")),
                paper_note="speed_error_rms: RMS of the speed minus the guided target's speed",
            )
    for shape in ("circle", "figure_eight"):
        keys = [f"{shape}_cw", f"{shape}_ccw"]
        speed = [float(np.mean(r[k_]["speed_mean"])) for r in rows for k_ in keys]
        figs[f"fig12_{shape}_mean_speed_cm_s"] = _figure(
            {
                "paper": "paper 001 Fig. 12 (second column): 'the velocity was relatively "
                "constant at 10 cm/s' (one subject, told to keep a constant speed)",
                "samples": speed_samples,
                "trials": f"{trials} trials each way round per patient, the mean per direction",
                "unit_of_n": "patient-directions: 10 cm/s inside our 95 % CI",
            },
            "cm/s",
            speed,
            speed,
            10.0,
            value_in_ci(speed, 10.0),
            speed_cv=ci95([float(np.mean(r[k_]["speed_cv"])) for r in rows for k_ in keys]),
            paper_note="the active subject's preferred speed is a population parameter, so "
            "this checks the virtual subject as much as the controller",
        )
        ratio = [
            float(np.mean(r[k_]["normal_force_ratio"]))
            for r in rows
            for k_ in keys
            if r[k_]["normal_force_ratio"]
        ]
        peak = [
            float(np.mean(r[k_]["normal_force_peak_at_reversal"]))
            for r in rows
            for k_ in keys
            if r[k_]["normal_force_peak_at_reversal"]
        ]
        excess = [x - 1.0 for x in ratio]
        figs[f"fig12_{shape}_normal_force_at_reversals_ratio"] = _figure(
            {
                "paper": "paper 001 Fig. 12 (fourth column): |F_N| shows the subject 'could "
                "follow the trajectory well, except when the subject needed to change "
                "direction in the left-right axis (arrows)': peaks at the y-reversals",
                "samples": "|force along the path normal| of every movement period; at a "
                f"reversal: within {REVERSAL_WINDOW_M * 100:.0f} cm of arc of a node where the "
                "path tangent's y component changes sign; ratio of the mean there to the mean "
                "elsewhere",
                "trials": f"{trials} trials each way round per patient, the mean per direction",
                "unit_of_n": "patient-directions: the ratio's 95 % CI wholly above 1 agrees",
            },
            "",
            ratio,
            ratio,
            "> 1",
            {**_direction_test(excess, 1), "test": "our 95 % CI of the ratio wholly above 1"},
            share_of_trials_with_largest_peak_at_a_reversal=ci95(peak) if len(peak) > 1 else None,
        )
    return figs


#: contact stiffnesses of the Fig. 9 station form, N/m (K_P sweep: where the range is measured)
FIG9_K_E = (30.0, 100.0, 300.0, 1000.0, 3000.0)
FIG9_KP_K_E = (150.0, 600.0, 2400.0)


def _fig9_station_form() -> dict[str, Any]:
    """Paper 001 Fig. 9 in station form: where the station's 50 Hz force loop diverges vs K_E."""
    from sim.analysis.sampled_stability import (
        BOUNDARY_TOLERANCE,
        analysis_stable,
        max_stable_kp,
        simulate_station_contact,
        simulated_stable,
        stability_boundary,
        station_spectral_radius,
    )

    grid = [
        {
            "k_e_n_per_m": k_e,
            "spectral_radius_sampled": station_spectral_radius(k_e, compensation=False),
            "stable_sampled": analysis_stable(k_e),
            "stable_simulated": simulated_stable(k_e),
            "stable_simulated_as_run": not simulate_station_contact(k_e).diverged,
        }
        for k_e in FIG9_K_E
    ]
    predicted = stability_boundary(analysis_stable, 10.0, 1e4)
    simulated = stability_boundary(simulated_stable, 10.0, 1e4, rel_tol=0.03, n_scan=9)
    kp_rows = [
        {
            "k_e_n_per_m": k_e,
            "max_kp_sampled": max_stable_kp(k_e, analysis_stable),
            "max_kp_simulated": max_stable_kp(k_e, simulated_stable, rel_tol=0.04, n_scan=9),
        }
        for k_e in FIG9_KP_K_E
    ]
    shrinks = all(
        a[key] > b[key]
        for a, b in itertools.pairwise(kp_rows)
        for key in ("max_kp_sampled", "max_kp_simulated")
    )
    gap = abs(predicted - simulated) / simulated if math.isfinite(simulated) else math.inf
    return {
        "definition": {
            "paper": "paper 001 Fig. 9: describing-function analysis; 'as the contact stiffness "
            "(K_E) increased, the range of stability would be reduced' (curves, no number)",
            "samples": "station form: the MuJoCo five-bar robot with the station's controller "
            "(PI force loop, K_I/K_P = 0.1, 50 Hz) pushing 10 N on a contact spring K_E along "
            "the path tangent for 8 s; diverged when the force error's envelope grows. "
            "Predicted: the sampled (ZOH) linear analysis, sim.analysis.sampled_stability",
            "trials": f"one deterministic run per K_E of {list(FIG9_K_E)} and per bisection "
            f"step; the largest stable K_P at K_E = {list(FIG9_KP_K_E)} N/m",
            "unit_of_n": "none: the paper's direction (the stable K_P range shrinks as K_E "
            "grows) tested on both the prediction and the simulation",
        },
        "value": simulated,
        "unit": "N/m",
        "sd": 0.0,
        "ci_low": simulated,
        "ci_high": simulated,
        "n": 1,
        "whole_trial": {"n": 1},
        "paper": "range shrinks with K_E",
        "test": "largest stable K_P strictly falls over the K_E sweep, sampled and simulated",
        "verdict": "agree" if shrinks else "disagree",
        "boundary_k_e_sampled": predicted,
        "boundary_k_e_simulated": simulated,
        "boundary_relative_gap": gap,
        "boundary_within_tolerance": gap <= BOUNDARY_TOLERANCE,
        "tolerance": BOUNDARY_TOLERANCE,
        "grid": grid,
        "kp_sweep": kp_rows,
        "paper_note": "value: K_E (N/m) where the simulated loop at K_P = 0.6 turns unstable",
    }


def _finite(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def _kp_sweep() -> dict[str, Any]:
    """Paper 001 Fig. 7(a): the one-joint force loop's step response, PI alone, K_I/K_P = 0.1."""
    from sim.analysis.force_loop import ForceLoopParams, step_metrics, step_response

    rows = []
    for kp in KP_SWEEP:
        m = step_metrics(step_response(ForceLoopParams(kp=kp, ki=kp / 10.0), fuzzy=False))
        rows.append(
            {
                "kp": kp,
                "ki": kp / 10.0,
                "rise_time_s": _finite(m["rise_time_s"]),
                "overshoot_pct": _finite(m["overshoot_pct"]),
                "rms_error_late_n": _finite(m["rms_error_late_n"]),
                "diverges": not m["rms_error_late_n"] < 10.0,
            }
        )
    chosen = next(r for r in rows if r["kp"] == 0.6)
    return {
        "definition": {
            "paper": "paper 001 Fig. 7(a): simulated step responses of the PI force loop "
            "without the fuzzy part for K_P/K_I = 0.06/0.006, 0.6/0.06, 6/0.6, 60/6 (curves "
            "only; 0.6/0.06 chosen)",
            "samples": "10 N step of the one-joint model (sim.analysis.force_loop), 50 Hz, "
            "10 s; rise 10-90 %, overshoot, RMS error over the second half",
            "trials": "one deterministic response per gain pair (no patient)",
            "unit_of_n": "none",
        },
        "value": chosen["rise_time_s"] if chosen["rise_time_s"] is not None else 0.0,
        "unit": "s",
        "sd": 0.0,
        "ci_low": chosen["rise_time_s"],
        "ci_high": chosen["rise_time_s"],
        "n": 1,
        "whole_trial": {"n": 1},
        "paper": None,
        "test": "none",
        "verdict": "no published value",
        "sweep": rows,
        "paper_note": "value: rise time at the chosen K_P = 0.6",
    }


def _exo3d_figures(rows: list[dict[str, Any]], trials: int) -> dict[str, dict[str, Any]]:
    from sim.fidelity.exo3d_fes import TABLE_2

    figs: dict[str, dict[str, Any]] = {}
    events: dict[str, int] = {}
    for r in rows:
        for cause in r["events"]:
            events[cause] = events.get(cause, 0) + 1
    for task in ("front", "side"):
        mine = [r for r in rows if r["task"] == task]
        for joint, key in (("shoulder", "b"), ("elbow", "e")):
            for stat in ("best", "first6"):

                def pick(
                    window: str, stat: str = stat, key: str = key, mine: list[Any] = mine
                ) -> list[float]:
                    series = [r[f"{key}_{window}"] for r in mine]
                    if stat == "best":
                        return [min(s) for s in series]
                    return [float(np.mean(s[:6])) for s in series]

                name = f"{stat}_rms_{joint}_rad_{task}"
                paper_mean, paper_sd = TABLE_2[name]
                move, whole = pick("movement"), pick("whole")
                c, cw = ci95(move), ci95(whole)
                figs[f"table2_{name}"] = _figure(
                    {
                        "paper": "paper 003 Table 2: mean (sd) over six unimpaired participants "
                        "of the RMS error (eq. 20), 'no voluntary assistance', phase-lead",
                        "samples": "eq. (20) over the joint's samples at 40 Hz; movement only: "
                        "the 10 s movement, padding excluded (whole_trial: all N samples, "
                        "5 s padding each side, as eq. (20) sums t = 0..N-1)",
                        "trials": (
                            f"the lowest of {trials} trials per patient"
                            if stat == "best"
                            else "the mean of trials 1-6 per patient"
                        ),
                        "unit_of_n": "subjects (6 in the paper)",
                    },
                    "rad",
                    move,
                    whole,
                    paper_mean,
                    welch(c["value"], c["sd"], c["n"], paper_mean, paper_sd, 6),
                    paper_sd=paper_sd,
                    paper_n=6,
                    whole_trial_test=welch(cw["value"], cw["sd"], cw["n"], paper_mean, paper_sd, 6),
                )
    figs.update(_fig21_figures(rows, trials))
    figs["events"] = {"value": float(sum(events.values())), "unit": "count", "by_cause": events}
    return figs


def _fig21_figures(rows: list[dict[str, Any]], trials: int) -> dict[str, dict[str, Any]]:
    """Paper 003 Fig. 21: Newton ILC over the long and medium off-centre trajectories."""
    figs: dict[str, dict[str, Any]] = {}
    definition = {
        "paper": "paper 003 Fig. 21: RMS error (eq. 20) over 10 trials of Newton-method ILC "
        "(Q = 30 I, R = I), two participants, 'a long off center and a medium off center "
        "trajectory': 'accurate tracking is achieved within very few trials' (curves only)",
        "samples": "eq. (20) over the joint's samples at 40 Hz; movement only: the 10 s "
        "movement (whole_trial: the 5 s padding each side included); off centre read as the "
        "task between front and side, long = 100 %, medium = 80 % of the reach",
        "trials": f"{trials} Newton trials per patient and trajectory, from scratch",
    }
    for name in FIG21_TASKS:
        mine = [r for r in rows if r["task"] == f"fig21_{name}"]
        if not mine:
            continue
        for joint, key in (("shoulder", "b"), ("elbow", "e")):
            ratio = [r[f"{key}_movement"][-1] / r[f"{key}_movement"][0] for r in mine]
            ratio_w = [r[f"{key}_whole"][-1] / r[f"{key}_whole"][0] for r in mine]
            figs[f"fig21_newton_{name}_{joint}_last_over_first"] = _figure(
                {
                    **definition,
                    "unit_of_n": "patients: the last trial's RMS over the first's; the paper's "
                    "'accurate tracking ... within very few trials' read as a fall: our 95 % CI "
                    "of the ratio wholly below 1",
                },
                "",
                ratio,
                ratio_w,
                "< 1",
                {
                    **_direction_test([x - 1.0 for x in ratio], -1),
                    "test": "our 95 % CI of the ratio wholly below 1",
                },
                first_trial_rms_rad=ci95([r[f"{key}_movement"][0] for r in mine]),
                last_trial_rms_rad=ci95([r[f"{key}_movement"][-1] for r in mine]),
                by_trial=[
                    float(np.mean([r[f"{key}_movement"][i] for r in mine])) for i in range(trials)
                ],
            )
        conv = [
            float(max(convergence_trial(r["b_movement"]), convergence_trial(r["e_movement"])))
            for r in mine
        ]
        conv_w = [
            float(max(convergence_trial(r["b_whole"]), convergence_trial(r["e_whole"])))
            for r in mine
        ]
        figs[f"fig21_newton_{name}_convergence_trial"] = _figure(
            {
                **definition,
                "convergence": CONVERGENCE + "; the later of shoulder and elbow",
                "unit_of_n": "patients; 'very few trials' has no number: no test",
            },
            "trial",
            conv,
            conv_w,
            None,
            {"test": "none", "verdict": "no published value"},
        )
    return figs


# --------------------------------------------------------------------------- runner

_WORKERS: dict[str, tuple[Callable[[Any], dict[str, Any]], int]] = {
    "planar_fes": (_planar_fes_patient, 10),
    "planar_hybrid": (_planar_hybrid_patient, 9),
    "exo3d_fes": (_exo3d_patient, 10),
}


def run_cohort(
    station: str,
    n: int | None = None,
    *,
    preset: str | None = None,
    trials: int | None = None,
    workers: int | None = None,
) -> dict[str, Any]:
    """Run ``station``'s figures on ``n`` virtual patients (default :data:`TEST_PLAN`)."""
    if station not in _WORKERS:
        raise ValueError(
            f"no cohort benchmark for station {station!r} (known: {', '.join(_WORKERS)})"
        )
    plan = TEST_PLAN[station]
    n = plan["n"] if n is None else n
    preset = plan["preset"] if preset is None else preset
    worker, default_trials = _WORKERS[station]
    trials = default_trials if trials is None else trials
    if n < 2:
        raise ValueError(f"a cohort needs at least 2 patients (for a CI), got {n}")
    if trials < (6 if station != "planar_hybrid" else 2):
        raise ValueError(f"too few trials for {station}'s figures: {trials}")
    from sim.population import PRESETS

    if preset not in PRESETS:
        raise ValueError(f"unknown population preset {preset!r}; known: {', '.join(PRESETS)}")
    jobs: list[Any]
    if station == "exo3d_fes":
        tasks = ("front", "side", *(f"fig21_{name}" for name in FIG21_TASKS))
        jobs = [(k, preset, trials, task) for k in range(n) for task in tasks]
    else:
        jobs = [(k, preset, trials) for k in range(n)]
    workers = workers or os.cpu_count() or 1
    start = time.perf_counter()
    if workers > 1:
        saved = {v: os.environ.get(v) for v in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS")}
        _one_blas_thread()  # inherited by the spawned workers before numpy loads there
        try:
            ctx = multiprocessing.get_context("spawn")
            with ProcessPoolExecutor(workers, mp_context=ctx, initializer=_one_blas_thread) as ex:
                rows = list(ex.map(worker, jobs))
        finally:
            for var, value in saved.items():
                if value is None:
                    os.environ.pop(var, None)
                else:
                    os.environ[var] = value
    else:
        rows = [worker(job) for job in jobs]
    wall = time.perf_counter() - start
    build = {
        "planar_fes": _planar_fes_figures,
        "planar_hybrid": _planar_hybrid_figures,
        "exo3d_fes": _exo3d_figures,
    }[station]
    figures = build(rows, trials)
    load = os.getloadavg() if hasattr(os, "getloadavg") else (0.0, 0.0, 0.0)
    return {
        "station": station,
        "preset": preset,
        "patients": n,
        "trials": trials,
        "test_plan": {**plan, "n": n, "preset": preset, "convergence": CONVERGENCE},
        "workers": workers,
        "wall_s": round(wall, 1),
        "load_average": [round(x, 2) for x in load],
        "metrics": figures,
    }


# --------------------------------------------------------------------------- README tables


def _num(x: Any) -> str:
    if x is None:
        return "-"
    if isinstance(x, str):
        return x
    x = float(x)
    if not math.isfinite(x):
        return str(x)
    return f"{x:.3g}" if abs(x) < 100 else f"{x:.0f}"


def markdown(doc: dict[str, Any]) -> str:
    """The README table of a cohort document: the verdicts first if any disagree."""
    figs = {k: v for k, v in doc["metrics"].items() if "verdict" in v}
    tested = {k: v for k, v in figs.items() if v["verdict"] in ("agree", "disagree")}
    bad = [k for k, v in tested.items() if v["verdict"] == "disagree"]
    lines = []
    if bad:
        lines.append(
            f"**We disagree with the paper on {len(bad)} of {len(tested)} tested figures** "
            f"({', '.join(f'`{b}`' for b in bad)})."
        )
    else:
        lines.append(f"We agree with the paper on all {len(tested)} tested figures.")
    lines += [
        "",
        f"`rehab bench fidelity --station {doc['station']} --cohort {doc['patients']} --json` "
        f"(preset `{doc['preset']}`, {doc['patients']} patients, {doc['trials']} trials, "
        f"{doc['workers']} workers, {doc['wall_s']} s wall, load average "
        f"{', '.join(str(x) for x in doc['load_average'])} at the end):",
        "",
        "| figure | ours, movement: mean (sd) [95 % CI] | ours, whole trial: mean [95 % CI] "
        "| paper | test | difference [95 % CI] | verdict |",
        "|---|---|---|---|---|---|---|",
    ]
    for name, f in figs.items():
        w = f.get("whole_trial", {})
        ours = f"{_num(f.get('value'))} ({_num(f.get('sd'))}) [{_num(f.get('ci_low'))}, "
        ours += f"{_num(f.get('ci_high'))}]"
        whole = (
            f"{_num(w.get('value'))} [{_num(w.get('ci_low'))}, {_num(w.get('ci_high'))}]"
            if "value" in w
            else "-"
        )
        paper = _num(f.get("paper"))
        if any(k.startswith("share_") and k.endswith("ci_low") for k in f):
            paper = f"share {paper} (all subjects)"
        if f.get("paper_sd") is not None:
            paper += f" ({_num(f['paper_sd'])}), n = {_num(f.get('paper_n'))}"
        test = str(f.get("test", "-"))
        if test == "welch":
            test = f"Welch p = {f['p']:.2g}"
        for key in ("share_converged_within_5", "share_below_10mm", "share_below_1_25_cm"):
            if key in f:
                test += f"; our share {_num(f[key])} [{_num(f['share_ci_low'])}, "
                test += f"{_num(f['share_ci_high'])}]"
        if "share_of_patients_agreeing" in f:
            test += f"; patients agreeing {_num(f['share_of_patients_agreeing'])}"
        diff = "-"
        if "difference_ci_low" in f:
            diff = f"{_num(f['difference'])} [{_num(f['difference_ci_low'])}, "
            diff += f"{_num(f['difference_ci_high'])}]"
        elif "difference" in f:
            diff = _num(f["difference"])
        lines.append(
            f"| `{name}` {f.get('unit', '')} | {ours} | {whole} | {paper} | {test} | {diff} "
            f"| {f['verdict']} |"
        )
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """``python -m sim.fidelity.cohort table FILE.json``: the README table of a cohort run."""
    import argparse
    import json

    parser = argparse.ArgumentParser(prog="python -m sim.fidelity.cohort")
    parser.add_argument("command", choices=["table"])
    parser.add_argument("file", help="the JSON of `rehab bench fidelity --cohort N --json`")
    args = parser.parse_args(argv)
    try:
        with open(args.file, encoding="utf-8") as fh:
            doc = json.load(fh)
    except (OSError, ValueError) as exc:
        parser.error(f"cannot read {args.file}: {exc}")
    if "metrics" not in doc or "station" not in doc:
        parser.error(f"{args.file} is not a cohort document (no station / metrics)")
    print(markdown(doc))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

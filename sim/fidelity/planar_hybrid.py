"""Fidelity benchmark of ``planar_hybrid``: paper 001's results beside this simulation.

Repeated trials (``TRIALS`` each, every trial on its own seed):

* robot alone and passive, left-oblique line, fuzzy and PI (Fig. 10): mean and
  sd over trials of each trial's mean path error;
* active against a 10 N resistive load on the three lines (Fig. 11);
* active circle and figure eight, both ways round, 10 N (Fig. 12): the largest
  path error of any trial and the worst tangential force error after 0.5 s;
* the identification of the PI baseline's K_s (a scan of the passive PI error);
* the one-joint force loop's step response with and without the fuzzy tuner
  (Fig. 7(b)), under Gaussian disturbance (Fig. 8); the force loop's stability with
  sampling (Fig. 9, ``stable_sampled``) beside the old continuous describing-function
  check (``stable_continuous_describing_function``, which cannot fail);
* the cost of one hybrid-controller period and the batch real-time factor.
"""

from __future__ import annotations

import statistics
import time
from dataclasses import replace
from typing import Any

import numpy as np

from sim.analysis.force_loop import describing_function, step_metrics, step_response
from sim.control.hybrid import HybridController, HybridGains
from sim.paths import planar_path
from sim.patient import ArmAnthropometrics
from sim.plants.five_bar import FiveBarParams, inverse_kinematics
from sim.protocol import PlanarHybridProtocol
from sim.runner import BatchSink, run_session
from sim.station import TrialResult
from sim.stations.planar_hybrid import PlanarHybridStation

__all__ = ["TRIALS", "run"]

TRIALS = 10


class _Clock:
    def __init__(self) -> None:
        self.sim_s = 0.0
        self.wall_s = 0.0
        self.cpu_s = 0.0
        self.protective_stops = 0


def _trials(
    clock: _Clock, n: int, gains: HybridGains | None = None, **fields: Any
) -> list[TrialResult]:
    """``n`` trials on seeds 0..n-1; a protective stop ends its trial (counted, kept)."""
    protocol = PlanarHybridProtocol(trials=n, **fields)
    station = PlanarHybridStation(protocol, ArmAnthropometrics(), seed=1, gains=gains)
    # a protective stop ends the trial there, scored; the latch is reset for the next
    sink = BatchSink(on_trip="finish")
    out = []
    for k in range(n):
        start = time.perf_counter()
        cpu = time.process_time()
        run_session(station, sink, start=k, stop=k + 1)
        result = sink.results[-1]
        clock.wall_s += time.perf_counter() - start
        clock.cpu_s += time.process_time() - cpu
        clock.sim_s += result.duration_s
        out.append(result)
    clock.protective_stops += sink.protective_stops
    return out


def _mean_sd(values: list[float]) -> tuple[float, float]:
    return statistics.fmean(values), statistics.stdev(values) if len(values) > 1 else 0.0


def _metric(
    value: float, unit: str, *, sd: float | None = None, paper: Any = None, **extra: Any
) -> dict[str, Any]:
    out: dict[str, Any] = {"value": round(float(value), 4), "unit": unit}
    if sd is not None:
        out["sd"] = round(float(sd), 4)
    out["paper"] = paper
    out.update(extra)
    return out


#: K_s values scanned for the identification of the PI baseline's stiffness, N/m.
K_S_SCAN = (175.0, 200.0, 250.0, 320.0, 400.0, 1000.0)


def _k_s_scan(trials: int) -> dict[str, Any]:
    """Passive PI path error against K_s, the fuzzy controller held the same.

    Paper 001 gives no K_s; ``HybridGains.k_s`` is the value identified from its
    passive PI figure (1.014 +- 0.298 cm). The fuzzy input scalings are divided
    by the same factor, so only the PI baseline changes.
    """
    base = HybridGains()
    published, published_sd = 1.014, 0.298
    clock = _Clock()  # kept apart: stops here are part of the scan, not of the bench
    rows = []
    for k_s in K_S_SCAN:
        factor = base.k_s / k_s
        gains = replace(
            base,
            k_s=k_s,
            position_error_scale=base.position_error_scale * factor,
            position_change_scale=base.position_change_scale * factor,
        )
        before = clock.protective_stops
        res = _trials(
            clock, trials, gains, mode="passive", controller="pi", trajectory="left_oblique"
        )
        mean = statistics.fmean(r.metrics["mean_path_error_cm"] for r in res)
        rows.append(
            {
                "k_s_n_per_m": k_s,
                "passive_pi_path_error_cm": round(mean, 4),
                "protective_stops": clock.protective_stops - before,
                "within_paper_sd": abs(mean - published) <= published_sd
                and clock.protective_stops == before,
            }
        )
    return _metric(
        base.k_s,
        "N/m",
        paper=None,
        paper_note=(
            "K_s is not given in paper 001: identified from the passive PI path error "
            f"({published} +- {published_sd} cm); scan: the K_s values, their error, stops"
        ),
        scan=rows,
    )


#: contact stiffnesses (N/m, along the path tangent) of the sampled stability check
STABILITY_K_E = (30.0, 100.0, 300.0, 1000.0, 3000.0)


def _stability() -> dict[str, dict[str, Any]]:
    """Fig. 9: the force loop's stability with sampling, beside the old continuous check.

    ``stable_sampled``: the station's PI force loop (K_P 0.6, K_I 0.06) closed at
    50 Hz through a zero-order hold, linearised at the start of the straight path
    (:mod:`sim.analysis.sampled_stability`), stable when its spectral radius is
    below 1, per contact stiffness of :data:`STABILITY_K_E`; with the ``K_E`` where
    it turns unstable. ``stable_continuous_describing_function``: the continuous-time
    describing-function check (:func:`sim.analysis.force_loop.describing_function`),
    in which ``K_E`` cancels, so it cannot fail; kept, named for what it is.
    """
    from sim.analysis.sampled_stability import (
        analysis_stable,
        stability_boundary,
        station_loop,
        station_spectral_radius,
    )

    loop = station_loop()
    radius = {
        str(k_e): station_spectral_radius(k_e, loop, compensation=False) for k_e in STABILITY_K_E
    }
    sampled = {k: bool(r < 1.0) for k, r in radius.items()}
    df = describing_function()
    continuous = df["stable"]
    assert isinstance(continuous, dict)
    return {
        "stable_sampled": _metric(
            sum(1 for v in sampled.values() if v) / len(sampled),
            "",
            paper=None,
            paper_note="Fig. 9: 'as the contact stiffness (K_E) increased, the range of "
            "stability would be reduced'; value: the share of the K_E grid (N/m) where the "
            "sampled station loop (PI, 50 Hz, ZOH) is stable",
            by_k_e=sampled,
            spectral_radius={k: round(r, 5) for k, r in radius.items()},
            boundary_k_e_n_per_m=round(stability_boundary(analysis_stable, 10.0, 1e4), 1),
        ),
        "stable_continuous_describing_function": _metric(
            sum(1 for v in continuous.values() if v) / len(continuous),
            "",
            paper=1.0,
            paper_note="Fig. 9: stable for 0.01-10 Hz, 0.1-100 N; continuous-time check of "
            "the one-joint model, in which K_E cancels: it cannot fail (kept for comparison, "
            "see stable_sampled)",
            contact_stiffnesses=list(continuous),
        ),
    }


def _controller_tick_us() -> float:
    """Median cost of one ``HybridController.step`` (fuzzy), microseconds."""
    robot = FiveBarParams()
    path = planar_path("circle", "ccw")
    ctrl = HybridController(path, robot, "fuzzy")
    rng = np.random.default_rng(0)
    samples = []
    for k in range(2000):
        p = path.points[(2 * k) % path.points.shape[0]] + 0.002 * rng.standard_normal(2)
        th = inverse_kinematics(p, robot)
        start = time.perf_counter()
        ctrl.step(th, (0.1, -0.1), (float(rng.normal()), -10.0), -10.0)
        samples.append(time.perf_counter() - start)
    return 1e6 * statistics.median(samples)


def run(trials: int = TRIALS) -> dict[str, dict[str, Any]]:
    """Run the benchmark; metrics in the benchmark format of :mod:`sim.fidelity`."""
    if not trials >= 2:
        raise ValueError(f"trials must be >= 2, got {trials!r}")
    clock = _Clock()
    metrics: dict[str, dict[str, Any]] = {}
    paper_line = {
        ("robot_alone", "fuzzy"): (0.148, 0.016),
        ("robot_alone", "pi"): (0.853, 0.096),
        ("passive", "fuzzy"): (0.086, 0.021),
        ("passive", "pi"): (1.014, 0.298),
    }
    for (mode, controller), (paper, paper_sd) in paper_line.items():
        res = _trials(clock, trials, mode=mode, controller=controller, trajectory="left_oblique")
        mean, sd = _mean_sd([r.metrics["mean_path_error_cm"] for r in res])
        extra: dict[str, Any] = {}
        if controller == "pi":
            fuzzy = metrics[f"{mode}_fuzzy_path_error_cm"]["value"]
            extra["ratio_to_fuzzy"] = round(mean / fuzzy, 2) if fuzzy > 0 else None
            extra["paper_ratio"] = round(paper / paper_line[(mode, "fuzzy")][0], 2)
            if mode == "passive":  # HybridGains.k_s is identified from this figure
                extra["calibrated"] = "K_s identified from this figure (HybridGains)"
        metrics[f"{mode}_{controller}_path_error_cm"] = _metric(
            mean,
            "cm",
            sd=sd,
            paper=paper,
            paper_sd=paper_sd,
            trials=len(res),
            incomplete_trials=sum(1 for r in res if r.metrics["completed"] == 0.0),
            **extra,
        )

    paper_active = {"left_oblique": 0.432, "straight": 0.250, "right_oblique": 0.595}
    worst = (-1.0, 0.0, "")
    for line, paper in paper_active.items():
        res = _trials(clock, trials, mode="active", trajectory=line, load_n=10.0)
        mean, sd = _mean_sd([r.metrics["mean_path_error_cm"] for r in res])
        metrics[f"active_10n_{line}_path_error_cm"] = _metric(
            mean, "cm", sd=sd, paper=paper, trials=len(res)
        )
        if mean > worst[0]:
            worst = (mean, sd, line)
    metrics["active_10n_path_error_cm"] = _metric(
        worst[0], "cm", sd=worst[1], paper=max(paper_active.values()), worst_line=worst[2]
    )

    force_err = 0.0
    force_p95: list[float] = []
    for shape in ("circle", "figure_eight"):
        res = []
        for direction in ("cw", "ccw"):
            res += _trials(
                clock, trials, mode="active", trajectory=shape, direction=direction, load_n=10.0
            )
        worst_max = max(r.metrics["max_path_error_cm"] for r in res)
        metrics[f"{shape}_max_path_error_cm"] = _metric(
            worst_max,
            "cm",
            paper=1.25,
            paper_note="paper: below 1.25 cm during the whole trajectory",
            trials=len(res),
            completed=int(sum(r.metrics["completed"] for r in res)),
        )
        force_err = max(force_err, max(r.metrics["max_tangential_force_error_n"] for r in res))
        force_p95 += [r.metrics["p95_tangential_force_error_n"] for r in res]
        metrics[f"{shape}_mean_tangential_force_n"] = _metric(
            statistics.fmean(r.metrics["mean_tangential_force_n"] for r in res),
            "N",
            paper=-10.0,
            paper_note="resistive 10 N load (negative: against the movement)",
        )
    metrics["tangential_force_error_n"] = _metric(
        force_err,
        "N",
        paper=None,
        paper_note="paper: load kept at 10 N (Fig. 12); target here: within 1 N after 0.5 s",
        p95_mean=round(statistics.fmean(force_p95), 3),
    )

    step = {fz: step_metrics(step_response(fuzzy=fz)) for fz in (True, False)}
    for fz, name in ((True, "fuzzy"), (False, "pi")):
        metrics[f"step_rise_time_{name}_s"] = _metric(
            step[fz]["rise_time_s"],
            "s",
            paper=None,
            paper_note="Fig. 7(b): the fuzzy tuner makes the response faster",
        )
        metrics[f"step_overshoot_{name}_pct"] = _metric(
            step[fz]["overshoot_pct"],
            "%",
            paper=None,
            paper_note="Fig. 7(b): the fuzzy tuner reduces the oscillation",
        )
        disturbed = [
            step_metrics(step_response(fuzzy=fz, disturbance_sd_nm=2.0, seed=s, duration_s=30.0))[
                "rms_error_late_n"
            ]
            for s in range(trials)
        ]
        mean, sd = _mean_sd(disturbed)
        metrics[f"step_disturbed_rms_error_{name}_n"] = _metric(
            mean,
            "N",
            sd=sd,
            paper=None,
            paper_note="Fig. 8: the fuzzy logic reduces the error (RMS over 15-30 s, 2 Nm sd)",
        )
    metrics.update(_stability())
    metrics["pi_k_s_identified_n_per_m"] = _k_s_scan(trials)
    metrics["controller_tick_us"] = _metric(
        _controller_tick_us(), "us", paper=None, paper_note="period 20 ms (50 Hz)"
    )
    metrics["trial_realtime_factor"] = _metric(
        clock.sim_s / clock.wall_s,
        "x",
        paper=None,
        sim_s=round(clock.sim_s, 1),
        cpu_factor=round(clock.sim_s / clock.cpu_s, 1),
        protective_stops=clock.protective_stops,
        paper_note="simulated s per wall s (cpu_factor: per CPU s of this process)",
    )
    return metrics

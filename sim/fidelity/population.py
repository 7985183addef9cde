"""Paper 003's tables on population patients: identified models only (docs/MODELS.md).

The stations' own fidelity benchmarks (:mod:`sim.fidelity.exo3d_fes`,
:mod:`sim.fidelity.planar_fes`) keep their fixed participants. Here every
participant is a draw of :mod:`sim.population` (preset ``"unimpaired"``: no
voluntary help, no spasticity, resting tone), whose true muscles have a
logistic recruitment curve and activation dynamics anywhere in 2.7-17.6 rad/s;
each station identifies its controllers' model from that session's own
isometric tests.

- :func:`exo3d`: phase-lead or Newton ILC, front and side reaches (80 % reach,
  10 s movement, 5 s padding, springs 80 %), best trial and mean of the first
  six per joint beside Table 2, with 95 % confidence intervals (t) over the
  participants;
- :func:`planar`: adjoint ILC (K = 0.2) on the four planar tasks, mean and sd of
  the last-trial RMS beside Table 1, and the share of participants whose RMS is
  not monotone over trials 1-5.
"""

from __future__ import annotations

import itertools
import math
import statistics
from typing import Any

import numpy as np
from scipy import stats

from sim.fidelity.exo3d_fes import TABLE_2
from sim.fidelity.planar_fes import CONDITIONS, REST_S, TABLE_1
from sim.population import draw
from sim.protocol import Exo3dFesProtocol, PlanarFesProtocol
from sim.station import run_trial
from sim.stations.exo3d_fes import Exo3dFesStation
from sim.stations.planar_fes import PlanarFesStation

__all__ = ["ci95", "exo3d", "planar"]

PRESET = "unimpaired"


def ci95(values: list[float]) -> dict[str, float]:
    """Mean, sd and the 95 % t confidence interval of the mean."""
    x = np.asarray(values, dtype=np.float64)
    n = x.shape[0]
    mean = float(np.mean(x))
    sd = float(np.std(x, ddof=1)) if n > 1 else 0.0
    half = float(stats.t.ppf(0.975, n - 1) * sd / math.sqrt(n)) if n > 1 else 0.0
    return {"value": mean, "sd": sd, "ci_low": mean - half, "ci_high": mean + half, "n": float(n)}


def _exo3d_series(k: int, task: str, algorithm: str, trials: int) -> dict[str, Any]:
    patient = draw(PRESET, k)
    protocol = Exo3dFesProtocol(
        trials=trials,
        task=task,  # type: ignore[arg-type]
        reach_fraction=0.8,
        movement_s=10.0,
        padding_s=5.0,
        algorithm=algorithm,  # type: ignore[arg-type]
        impairment=1.0,  # what the controller assumes: no voluntary help
        spasticity=0.0,
        elbow_tone_nm_per_rad=1.0,
        support_fraction=0.8,
        rest_s=20.0,
        seed=k,
    )
    station = Exo3dFesStation(
        protocol, patient.arm(), seed=k, context={"virtual_patient": patient.record()}
    )
    b: list[float] = []
    e: list[float] = []
    events: list[str] = []
    for i in range(trials):
        result, ev = run_trial(station, i)
        b.append(result.joint_rms_error["b"])
        e.append(result.joint_rms_error["e"])
        events.extend(x.cause for x in ev)
    return {"b": b, "e": e, "events": events, "id": dict(station.identification_metrics)}


def exo3d(
    participants: int = 30, algorithm: str = "phase_lead", trials: int = 6
) -> dict[str, dict[str, Any]]:
    """Best trial and first-six mean per joint and task over population participants."""
    metrics: dict[str, dict[str, Any]] = {}
    ids: list[dict[str, float]] = []
    events: dict[str, int] = {}
    for task in ("front", "side"):
        runs = [_exo3d_series(k, task, algorithm, trials) for k in range(participants)]
        for r in runs:
            for cause in r["events"]:
                events[cause] = events.get(cause, 0) + 1
        if task == "front":
            ids = [r["id"] for r in runs]
        for joint, key in (("shoulder", "b"), ("elbow", "e")):
            for stat, values in (
                ("best", [min(r[key]) for r in runs]),
                ("first6", [float(np.mean(r[key][:6])) for r in runs]),
            ):
                name = f"{stat}_rms_{joint}_rad_{task}"
                paper_mean, paper_sd = TABLE_2[name]
                metrics[f"{algorithm}_{name}"] = {
                    **ci95(values),
                    "unit": "rad",
                    "paper": paper_mean,
                    "paper_sd": paper_sd,
                }
            metrics[f"{algorithm}_rms_{joint}_rad_{task}_by_trial"] = {
                "value": [float(np.mean([r[key][i] for r in runs])) for i in range(trials)],
                "unit": "rad",
            }
    for name in ids[0] if ids else {}:
        metrics[f"identification_{name}"] = {**ci95([m[name] for m in ids]), "unit": _unit(name)}
    metrics["events"] = {"value": events, "unit": "count"}
    return metrics


def _unit(name: str) -> str:
    """The unit of an identification metric, from its name's suffix (``_failed``: a 0/1 flag)."""
    if name.endswith("_failed") or name == "failed":
        return "1"
    units = (("_percent", "%"), ("_nm_per_rad", "Nm/rad"), ("_rad", "rad"), ("_s", "s"))
    for suffix, unit in units:
        if name.endswith(suffix):
            return unit
    return "1"


def _planar_station(k: int, **fields: Any) -> PlanarFesStation:
    patient = draw(PRESET, k)
    context: dict[str, Any] = {"virtual_patient": patient.record()}
    model = fields.pop("muscle_model", None)
    if model is not None:
        context["muscle_model"] = model
    protocol = PlanarFesProtocol(
        impairment=0.0,
        participation=0.0,
        assist_as_needed=False,
        unassisted_tracking=False,
        rest_s=REST_S,
        seed=k,
        **fields,
    )
    return PlanarFesStation(protocol, patient.arm(), context=context)


def planar(participants: int = 30, trials: int = 10) -> dict[str, dict[str, Any]]:
    """Adjoint ILC on population participants: last-trial RMS beside Table 1."""
    metrics: dict[str, dict[str, Any]] = {}
    fits = []
    for k in range(participants):
        station = _planar_station(k, trials=1, identification="always")
        result = run_trial(station, 0)[0]
        model = station.identified_model
        fits.append((model, result.metrics))
    for speed, angle in CONDITIONS:
        cond = f"{speed}_{angle}"
        runs = []
        for k in range(participants):
            model, _ = fits[k]
            stored = {"params": model["params"], "age_days": 0.0} if model else None
            station = _planar_station(
                k,
                trials=trials,
                tasks=[{"angle_deg": angle, "speed": speed}],
                identification="never",
                ilc_law="adjoint",
                ilc_gain=0.2,
                muscle_model=stored,
            )
            runs.append([run_trial(station, i)[0].rms_error for i in range(trials)])
        paper_mean, paper_sd = TABLE_1[cond]
        last = [r[-1] for r in runs]
        not_monotone = [not all(b < a for a, b in itertools.pairwise(r[:5])) for r in runs]
        metrics[f"adjoint_last_rms_mm_{cond}"] = {
            **ci95(last),
            "unit": "mm",
            "paper": paper_mean,
            "paper_sd": paper_sd,
            "by_trial": [float(np.mean([r[i] for r in runs])) for i in range(trials)],
        }
        metrics[f"adjoint_not_monotone_share_{cond}"] = {
            "value": float(np.mean(not_monotone)),
            "unit": "1",
        }
    for name in ("vaf_percent", "id_irc_error_triceps_percent", "id_lad_error_triceps_percent"):
        values = [m[name] for _, m in fits if name in m]
        if values:
            metrics[f"identification_{name}"] = {
                "value": float(statistics.fmean(values)),
                "sd": float(statistics.stdev(values)) if len(values) > 1 else 0.0,
                "unit": "%",
            }
    return metrics


def main(argv: list[str] | None = None) -> int:
    """``python -m sim.fidelity.population {phase_lead,newton,planar} [N] [TRIALS]``: JSON."""
    import argparse
    import json

    parser = argparse.ArgumentParser(prog="python -m sim.fidelity.population")
    parser.add_argument("run", choices=["phase_lead", "newton", "planar"])
    parser.add_argument("patients", nargs="?", type=int, default=30)
    parser.add_argument("trials", nargs="?", type=int, default=10)
    args = parser.parse_args(argv)
    if args.patients < 2 or args.trials < 6:
        parser.error("need at least 2 patients (for a confidence interval) and 6 trials")
    if args.run == "planar":
        metrics = planar(args.patients, args.trials)
    else:
        metrics = exo3d(args.patients, args.run, args.trials)
    print(json.dumps({"benchmark": f"population.{args.run}", "metrics": metrics}, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

"""Fidelity benchmark of ``exo3d_fes``: paper 003's 3-D results beside this simulation.

Six virtual unimpaired participants (anthropometrics from body heights 1.60-1.90
m and masses 55-90 kg, each with their own true muscles, deltoid axis and
identification errors, seeds 0-5) track two trajectories, out in front and out
to the affected side (80 % of the distance to the identified end point, the
"medium" reach of paper 003's Fig. 21; 10 s movement, 5 s padding: 20 s trials
at 40 Hz), with "no voluntary assistance" on
the stimulated joints (paper 003, Table 2): impairment 1 on b and e (no effort
there), resting elbow tone 1 Nm/rad, no spasticity, springs carrying 80 % of
the arm's weight. Each participant and trajectory runs 10 trials of phase-lead
ILC (the station's defaults) and 10 of Newton-method ILC (``Q = 30 I``,
``R = I``, at most 100 inner iterations), each series from scratch.

Reported: the RMS error (eq. 20) of shoulder (b) and elbow (e) per trial
(mean over participants and trajectories); best trial and mean of the first six
per trajectory beside Table 2 (the paper's figures are for phase-lead; it gives
no table for Newton); the trials each algorithm needs until both joints are
below 0.05 rad (median; ``trials + 1`` when never); the Newton update time for a
20 s trial (linearization + inner solve: CPU time of its single-threaded
process, with the wall time beside it) and the simulation's real-time factor.
"""

from __future__ import annotations

import multiprocessing
import statistics
import time
from typing import Any

import numpy as np

from sim.patient import ArmAnthropometrics
from sim.protocol import Exo3dFesProtocol
from sim.station import run_trial
from sim.stations.exo3d_fes import Exo3dFesStation

__all__ = ["PARTICIPANTS", "TABLE_2", "TRIALS", "run"]

PARTICIPANTS = 6
TRIALS = 10
THRESHOLD_RAD = 0.05
TRAJECTORIES = ("front", "side")
#: Paper 003 Table 2: mean (sd) RMS error, rad, six unimpaired participants.
TABLE_2: dict[str, tuple[float, float]] = {
    "best_rms_shoulder_rad_front": (0.2415, 0.0693),
    "best_rms_shoulder_rad_side": (0.0574, 0.0557),
    "first6_rms_shoulder_rad_front": (0.0949, 0.0906),
    "first6_rms_shoulder_rad_side": (0.1691, 0.1609),
    "best_rms_elbow_rad_front": (0.0721, 0.0700),
    "best_rms_elbow_rad_side": (0.0837, 0.0900),
    "first6_rms_elbow_rad_front": (0.1480, 0.1327),
    "first6_rms_elbow_rad_side": (0.2189, 0.1723),
}


def participant(k: int) -> ArmAnthropometrics:
    """Virtual participant ``k``: Winter's segment fractions of a height and mass."""
    rng = np.random.default_rng([k, 2026])
    height = float(rng.uniform(1.60, 1.90))
    mass = float(rng.uniform(55.0, 90.0))
    return ArmAnthropometrics(
        upper_arm_length_m=0.186 * height,
        forearm_length_m=0.146 * height,
        hand_length_m=0.108 * height,
        mass_kg=mass,
    )


def _series(job: tuple[int, str, str, int]) -> dict[str, Any]:
    k, task, algorithm, trials = job
    protocol = Exo3dFesProtocol(
        trials=trials,
        task=task,  # type: ignore[arg-type]
        reach_fraction=0.8,
        movement_s=10.0,
        padding_s=5.0,
        algorithm=algorithm,  # type: ignore[arg-type]
        impairment=1.0,
        spasticity=0.0,
        elbow_tone_nm_per_rad=1.0,
        support_fraction=0.8,
        rest_s=20.0,
        seed=k,
    )
    station = Exo3dFesStation(protocol, participant(k), seed=k)
    b, e, updates, cpu = [], [], [], []
    sim_s = wall_s = 0.0
    for index in range(trials):
        start = time.perf_counter()
        result = run_trial(station, index)[0]
        # the trial's control periods alone: the ILC update after it is timed apart
        wall_s += time.perf_counter() - start - result.metrics["ilc_update_s"]
        sim_s += result.duration_s
        b.append(result.joint_rms_error["b"])
        e.append(result.joint_rms_error["e"])
        updates.append(result.metrics["ilc_update_s"])
        cpu.append(result.metrics["ilc_update_cpu_s"])
    return {
        "participant": k,
        "task": task,
        "algorithm": algorithm,
        "b": b,
        "e": e,
        "update_s": updates,
        "update_cpu_s": cpu,
        "sim_s": sim_s,
        "wall_s": wall_s,
        "samples": int(station.reference.t.shape[0]),
    }


def _trials_to(series: dict[str, Any], threshold: float) -> int:
    for i, (b, e) in enumerate(zip(series["b"], series["e"], strict=True)):
        if b < threshold and e < threshold:
            return i + 1
    return len(series["b"]) + 1


def _metric(values: list[float], unit: str, paper: float | None = None) -> dict[str, Any]:
    out: dict[str, Any] = {
        "value": float(np.mean(values)),
        "unit": unit,
        "sd": float(np.std(values, ddof=1)) if len(values) > 1 else 0.0,
    }
    if paper is not None:
        out["paper"] = paper
    return out


def run(
    participants: int = PARTICIPANTS, trials: int = TRIALS, processes: int = 2
) -> dict[str, dict[str, Any]]:
    """Run the benchmark; metrics in the benchmark format of :mod:`sim.fidelity`."""
    jobs = [
        (k, task, algorithm, trials)
        for algorithm in ("newton", "phase_lead")
        for task in TRAJECTORIES
        for k in range(participants)
    ]
    if processes > 1:
        ctx = multiprocessing.get_context("spawn")
        with ctx.Pool(processes) as pool:
            results = pool.map(_series, jobs, chunksize=1)
    else:
        results = [_series(job) for job in jobs]

    metrics: dict[str, dict[str, Any]] = {}
    for algorithm in ("newton", "phase_lead"):
        mine = [r for r in results if r["algorithm"] == algorithm]
        reached = [_trials_to(r, THRESHOLD_RAD) for r in mine]
        metrics[f"{algorithm}_trials_to_0_05_rad"] = {
            "value": float(statistics.median(reached)),
            "unit": "trials",
            "sd": float(np.std(reached, ddof=1)),
            "per_series": reached,  # front (participants 0-5), then side; trials + 1 = never
        }
        for joint, key in (("shoulder", "b"), ("elbow", "e")):
            metrics[f"{algorithm}_best_rms_{joint}_rad"] = _metric(
                [min(r[key]) for r in mine], "rad"
            )
            for task in TRAJECTORIES:
                runs = [r for r in mine if r["task"] == task]
                for stat, values in (
                    ("best", [min(r[key]) for r in runs]),
                    ("first6", [float(np.mean(r[key][:6])) for r in runs]),
                ):
                    name = f"{stat}_rms_{joint}_rad_{task}"
                    paper = TABLE_2[name][0] if algorithm == "phase_lead" else None
                    metrics[f"{algorithm}_{name}"] = _metric(values, "rad", paper)
            for i in range(trials):
                metrics[f"{algorithm}_rms_{joint}_rad_trial{i + 1:02d}"] = _metric(
                    [r[key][i] for r in mine], "rad"
                )
    newton = [r for r in results if r["algorithm"] == "newton"]
    # CPU time of the update process (one core; robust to other jobs on the
    # machine), and the wall time it took in this run beside it
    cpu_s = [u for r in newton for u in r["update_cpu_s"]]
    wall = [u for r in newton for u in r["update_s"]]
    metrics["newton_update_s"] = {
        "value": float(np.mean(cpu_s)),
        "unit": "s",
        "sd": float(np.std(cpu_s, ddof=1)),
        "max": float(np.max(cpu_s)),
        "wall_mean_s": float(np.mean(wall)),
        "samples_per_trial": newton[0]["samples"],
    }
    sim_s = sum(r["sim_s"] for r in results)
    wall_s = sum(r["wall_s"] for r in results)
    metrics["trial_realtime_factor"] = {"value": sim_s / wall_s, "unit": "x"}
    return metrics

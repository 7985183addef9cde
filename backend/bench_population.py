"""``rehab bench population``: every station on N population patients, events counted by kind.

Patient ``k`` is :func:`sim.population.draw` of ``chronic_stroke`` for even ``k``
and ``unimpaired`` for odd ``k`` (seed ``k``). Each built-in station runs the
first three trials of its session plan for that patient (short trials: 2 s
movement for exo3d_fes, phase-lead ILC for patients 0, 1, 4, 5, ... and Newton ILC for
2, 3, 6, 7, ...; the fast 20 deg task for planar_fes, the straight path
for planar_hybrid, passive mode). Reported per station: the events of those
trials counted by cause (saturation = ``pulse_width_clipped`` / ``torque_clipped`` /
``torque_saturated``,
safety trips, ``identification_failure``), the number of trials that ended
tripped, the identification error (the recruitment curve's, and every ``id_*_error_*``
metric of the first trial by name), and the exceptions (each one a bug: the
stations are meant to report what they cannot do through events, never raise).
"""

from __future__ import annotations

import statistics
import traceback
from typing import Any

from sim.population import draw
from sim.protocol import Exo3dFesProtocol, PlanarFesProtocol, PlanarHybridProtocol
from sim.station import BaseStation, run_trial
from sim.stations.exo3d_fes import Exo3dFesStation
from sim.stations.planar_fes import PlanarFesStation
from sim.stations.planar_hybrid import PlanarHybridStation

__all__ = ["STATIONS", "patient_record", "run", "run_population"]

STATIONS: tuple[str, ...] = ("exo3d_fes", "planar_fes", "planar_hybrid")
TRIALS = 3


def patient_record(k: int) -> dict[str, Any]:
    """The stored virtual-patient record of bench patient ``k``."""
    preset = "chronic_stroke" if k % 2 == 0 else "unimpaired"
    return draw(preset, k).record()


def _station(kind: str, k: int) -> BaseStation:
    record = patient_record(k)
    patient = draw(record["preset"], record["seed"])
    context = {"virtual_patient": record}
    if kind == "exo3d_fes":
        return Exo3dFesStation(
            Exo3dFesProtocol(
                trials=TRIALS,
                movement_s=2.0,
                padding_s=0.5,
                algorithm="newton" if (k // 2) % 2 else "phase_lead",
                seed=k,
            ),
            patient.arm(),
            k,
            context=context,
        )
    if kind == "planar_fes":
        return PlanarFesStation(
            PlanarFesProtocol(
                trials=TRIALS - 1,
                tasks=[{"angle_deg": 20, "speed": "fast"}],
                identification="always",
                unassisted_tracking=False,
                seed=k,
            ),
            patient.arm(),
            k,
            context=context,
        )
    return PlanarHybridStation(
        PlanarHybridProtocol(trials=TRIALS, mode="passive", trajectory="straight", seed=k),
        patient.arm(),
        k,
        context=context,
    )


def _id_error(metrics: dict[str, float]) -> float | None:
    names = [n for n in metrics if n.startswith("id_irc_error_")]
    return max(metrics[n] for n in names) if names else None


def _id_errors(metrics: dict[str, float]) -> dict[str, float]:
    """Every identification error a station reports (``id_*_error_*``), by name."""
    return {n: v for n, v in metrics.items() if n.startswith("id_") and "_error_" in n}


def run(patients: int) -> dict[str, Any]:
    """Run every station on ``patients`` patients; counts by station and event cause."""
    if patients < 1:
        raise ValueError("patients must be >= 1")
    out: dict[str, Any] = {"patients": patients, "trials_per_patient": TRIALS, "stations": {}}
    for kind in STATIONS:
        events: dict[str, int] = {}
        tripped = 0
        exceptions: list[str] = []
        id_errors: list[float] = []
        by_name: dict[str, list[float]] = {}
        for k in range(patients):
            try:
                station = _station(kind, k)
                for i in range(min(TRIALS, len(station.plan))):
                    result, ev = run_trial(station, i)
                    for e in ev:
                        events[e.cause] = events.get(e.cause, 0) + 1
                    tripped += int(station.supervisor.latched)
                    err = _id_error(result.metrics)
                    if err is not None and i == 0:
                        id_errors.append(err)
                    if i == 0:
                        for name, value in _id_errors(result.metrics).items():
                            by_name.setdefault(name, []).append(value)
            except Exception as exc:  # a bench counts crashes: each one is a bug
                exceptions.append(
                    f"patient {k}: {type(exc).__name__}: {exc} "
                    f"({traceback.extract_tb(exc.__traceback__)[-1].name})"
                )
        out["stations"][kind] = {
            "events": dict(sorted(events.items())),
            "tripped_trials": tripped,
            "exceptions": exceptions,
            "identification_irc_error_percent": {
                "mean": statistics.fmean(id_errors),
                "max": max(id_errors),
            }
            if id_errors
            else None,
            # every station's own identification errors (planar_hybrid: friction and arm)
            "identification_error_percent": {
                name: {"mean": statistics.fmean(v), "max": max(v)}
                for name, v in sorted(by_name.items())
            },
        }
    return out


def run_population(args: Any) -> int:
    """CLI: ``rehab bench population --patients N [--json]``."""
    import json
    import sys

    patients = int(getattr(args, "patients", None) or 20)
    if patients < 1:
        print("rehab bench population: --patients must be >= 1", file=sys.stderr)
        return 2
    result = run(patients)
    if getattr(args, "json", False):
        print(json.dumps({"benchmark": "population", "metrics": result}, indent=2))
    else:
        for kind, row in result["stations"].items():
            events = ", ".join(f"{k} {v}" for k, v in row["events"].items()) or "none"
            print(
                f"{kind:14s} events: {events}; tripped trials {row['tripped_trials']}; "
                f"exceptions {len(row['exceptions'])}"
            )
    crashed = any(row["exceptions"] for row in result["stations"].values())
    return 1 if crashed else 0

"""Newton-method ILC against phase-lead ILC on the 3-D FES station (``exo3d_fes``).

Echoes paper 003's 3-D results (Table 2, eq. 20): the RMS error of shoulder flexion
(b) and elbow (e), the two stimulated joints (anterior deltoid and triceps), trial by
trial, for a participant with no voluntary effort on them reaching out in front.
Newton-method ILC (eqs. 12-19: the identified closed loop linearized along each
trial, norm-optimal ILC on it) brings both joints below 0.05 rad within a few
trials; phase-lead ILC (eq. 9) runs beside it from the same start. Plotted: the RMS
error per trial of each algorithm, and the first and last Newton trials' errors
over time.

Uses the simulation library alone (no server): ``sim.kinds.make_station`` builds the
station, ``sim.runner.run_session`` runs its trials into a ``BatchSink``.

    python examples/exo3d_fes_newton.py --trials 5 --out exo3d_fes_newton.png
"""

from __future__ import annotations

import argparse
from pathlib import Path

from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator

from sim.kinds import make_station
from sim.patient import ArmAnthropometrics
from sim.runner import BatchSink, run_session
from sim.station import TrialResult

ALGORITHMS = {"newton": ("Newton", "tab:blue"), "phase_lead": ("phase-lead", "tab:orange")}
JOINTS = {"b": ("shoulder flexion (b)", "o-"), "e": ("elbow (e)", "s--")}


def parse_args() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=5, help="trials per algorithm")
    parser.add_argument("--movement-s", type=float, default=4.0, help="reaching movement, s")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=Path("exo3d_fes_newton.png"))
    return parser.parse_args()


def run(algorithm: str, args: argparse.Namespace) -> list[TrialResult]:
    """``args.trials`` trials of one ILC algorithm, from scratch."""
    protocol = {
        "trials": args.trials,
        "task": "front",
        "algorithm": algorithm,
        "movement_s": args.movement_s,
        "padding_s": 1.0,
        # no voluntary effort on b and e, little tone, no spasticity, 80 % unweighing
        "impairment": 1.0,
        "elbow_tone_nm_per_rad": 1.0,
        "spasticity": 0.0,
        "support_fraction": 0.8,
        "seed": args.seed,
    }
    station = make_station("exo3d_fes", protocol, ArmAnthropometrics())
    sink = BatchSink()
    run_session(station, sink)
    return sink.results


def main() -> None:
    args = parse_args()
    results = {name: run(name, args) for name in ALGORITHMS}
    for name, trials in results.items():
        for r in trials:
            b, e = r.joint_rms_error["b"], r.joint_rms_error["e"]
            print(f"{name} trial {r.index + 1}: RMS error b {b:.4f} rad, e {e:.4f} rad")

    fig = Figure(figsize=(11, 4), layout="constrained")
    FigureCanvasAgg(fig)
    per_trial, over_time = fig.subplots(1, 2)
    for name, trials in results.items():
        numbers = [r.index + 1 for r in trials]
        title, colour = ALGORITHMS[name]
        for joint, (what, style) in JOINTS.items():
            errors = [r.joint_rms_error[joint] for r in trials]
            per_trial.plot(numbers, errors, style, color=colour, label=f"{title}, {what}")
    per_trial.axhline(0.05, color="0.6", lw=0.8)
    per_trial.set(
        xlabel="trial",
        ylabel="RMS error (eq. 20), rad",
        title="Reach to the front (paper 003, Table 2)",
        ylim=(0, None),
    )
    per_trial.xaxis.set_major_locator(MaxNLocator(integer=True))
    per_trial.legend(fontsize="small")
    newton = results["newton"]
    for k, style in zip(sorted({0, len(newton) - 1}), ("-", ":"), strict=False):
        s = newton[k].samples
        for joint, colour in zip(JOINTS, ("tab:green", "tab:red"), strict=True):
            error = s[f"q_ref_{joint}"] - s[f"q_{joint}"]
            over_time.plot(s["t"], error, style, color=colour, label=f"trial {k + 1}, {joint}")
    over_time.set(xlabel="time, s", ylabel="reference - angle, rad", title="Newton ILC")
    over_time.legend(fontsize="small")
    fig.savefig(args.out, dpi=120)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()

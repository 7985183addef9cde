"""Hybrid fuzzy control against the PI baseline on the five-bar robot (``planar_hybrid``).

Echoes paper 001, Fig. 10: a relaxed subject's hand guided along the left-oblique
line (passive mode), the mean path error of each trial with the hybrid fuzzy
controller and with the conventional PI baseline (the paper's PI: 1.01 +- 0.30 cm;
the fuzzy controller several times less), and one trial's distance from the path
over time for each.

Uses the simulation library alone (no server): ``sim.kinds.make_station`` builds the
station, ``sim.runner.run_session`` runs its trials into a ``BatchSink``.

    python examples/planar_hybrid_paths.py --trials 5 --out planar_hybrid_paths.png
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

CONTROLLERS = {"fuzzy": "hybrid fuzzy", "pi": "PI baseline"}


def parse_args() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=5, help="trials per controller")
    parser.add_argument("--mode", choices=("passive", "robot_alone"), default="passive")
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--out", type=Path, default=Path("planar_hybrid_paths.png"))
    return parser.parse_args()


def run(controller: str, args: argparse.Namespace) -> list[TrialResult]:
    """``args.trials`` trials of one controller on the left-oblique line."""
    protocol = {
        "trials": args.trials,
        "trajectory": "left_oblique",
        "mode": args.mode,
        "controller": controller,
    }
    station = make_station("planar_hybrid", protocol, ArmAnthropometrics(), seed=args.seed)
    sink = BatchSink()
    run_session(station, sink)
    return sink.results


def main() -> None:
    args = parse_args()
    results = {name: run(name, args) for name in CONTROLLERS}
    for name, trials in results.items():
        for r in trials:
            error = r.metrics["mean_path_error_cm"]
            print(f"{name} trial {r.index + 1}: mean path error {error:.3f} cm")

    fig = Figure(figsize=(11, 4), layout="constrained")
    FigureCanvasAgg(fig)
    per_trial, over_time = fig.subplots(1, 2)
    for name, trials in results.items():
        numbers = [r.index + 1 for r in trials]
        errors = [r.metrics["mean_path_error_cm"] for r in trials]
        per_trial.plot(numbers, errors, "o-", label=CONTROLLERS[name])
        first = trials[0].samples
        over_time.plot(first["t"], first["path_error_cm"], label=f"{CONTROLLERS[name]}, trial 1")
    per_trial.set(
        xlabel="trial",
        ylabel="mean path error, cm",
        title=f"Left-oblique line, {args.mode.replace('_', ' ')} (paper 001, Fig. 10)",
        ylim=(0, None),
    )
    per_trial.xaxis.set_major_locator(MaxNLocator(integer=True))
    per_trial.legend()
    over_time.set(xlabel="time, s", ylabel="distance from the path, cm", title="One trial")
    over_time.legend()
    fig.savefig(args.out, dpi=120)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()

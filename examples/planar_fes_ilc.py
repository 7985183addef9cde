"""Iterative learning control of triceps FES on the planar reaching task (``planar_fes``).

Echoes paper 003's planar results (Fig. 11, Table 1): after an isometric test
identifies the triceps, assisted trials track the moving spot on the 20 degree line
and the ILC (adjoint by default) lowers the RMS hand-to-spot error trial by trial,
"convergence within five trials". The virtual subject is unimpaired and does not
follow the spot (as the paper's subjects, who were not shown the trajectory), so the
stimulation does the work. Plotted: the RMS error of each trial, and the first and
last trials' error over time (the 5 s wait, then the movement).

Uses the simulation library alone (no server): ``sim.kinds.make_station`` builds the
station, ``sim.runner.run_session`` runs the session's plan into a ``BatchSink``.

    python examples/planar_fes_ilc.py --trials 6 --out planar_fes_ilc.png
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


def parse_args() -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--trials", type=int, default=6, help="assisted (ILC) trials")
    parser.add_argument(
        "--law", choices=("phase_lead", "adjoint", "norm_optimal"), default="adjoint"
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--out", type=Path, default=Path("planar_fes_ilc.png"))
    return parser.parse_args()


def main() -> None:
    args = parse_args()
    protocol = {
        "trials": args.trials,
        "tasks": [{"angle_deg": 20, "speed": "slow"}],
        "ilc_law": args.law,
        "assist_as_needed": False,  # the plain law, as in the paper
        "identification": "always",  # fit the muscle first; the controllers use only the fit
        "unassisted_tracking": False,
        "impairment": 0.0,
        "participation": 0.0,
        "rest_s": 30.0,
        "seed": args.seed,
    }
    station = make_station("planar_fes", protocol, ArmAnthropometrics())
    sink = BatchSink()
    run_session(station, sink)
    for r in sink.results:
        if r.label == "identification":
            print(f"identification: VAF {r.metrics.get('vaf_percent', float('nan')):.1f} %")
    assisted = [r for r in sink.results if r.label == "assisted"]
    for k, r in enumerate(assisted, start=1):
        pw = r.metrics["peak_pulse_width_us"]
        print(f"trial {k}: RMS error {r.rms_error:.2f} mm, peak pulse width {pw:.0f} us")

    fig = Figure(figsize=(11, 4), layout="constrained")
    FigureCanvasAgg(fig)
    per_trial, over_time = fig.subplots(1, 2)
    numbers = list(range(1, len(assisted) + 1))
    per_trial.plot(numbers, [r.rms_error for r in assisted], "o-")
    per_trial.set(
        xlabel="trial",
        ylabel="RMS error, mm",
        title=f"{args.law.replace('_', '-')} ILC, 20 deg slow (paper 003, Fig. 11)",
        ylim=(0, None),
    )
    per_trial.xaxis.set_major_locator(MaxNLocator(integer=True))
    for k in sorted({1, len(assisted)}):
        s = assisted[k - 1].samples
        over_time.plot(s["t"], s["error_mm"], label=f"trial {k}")
    over_time.axvspan(0.0, 5.0, color="0.9", label="wait")
    over_time.set(xlabel="time, s", ylabel="hand to spot, mm", title="Error over a trial")
    over_time.legend()
    fig.savefig(args.out, dpi=120)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()

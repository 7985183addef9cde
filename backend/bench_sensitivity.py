"""``rehab bench sensitivity --station KIND [--json]``: Morris screening of the headline figures.

Every unpublished parameter of the station (:data:`sim.analysis.sensitivity.PARAMETERS`,
with its stated range) is varied by Morris elementary effects over two seeds;
the output gives each headline figure's range, ``mu*`` rank per parameter and
seed, the rank correlation across the seeds and the parameter the figure is
most sensitive to. A benchmark, not a test: the suite runs a two-trajectory
version (``tests/backend/test_bench_sensitivity.py``).
"""

from __future__ import annotations

import json
import sys
from typing import Any

from sim.analysis.sensitivity import PARAMETERS, run

__all__ = ["DEFAULT_TRAJECTORIES", "run_sensitivity"]

#: Morris trajectories per seed of the benchmark (r (k + 1) station runs per seed).
DEFAULT_TRAJECTORIES = 4


def run_sensitivity(args: Any) -> int:
    """CLI entry: exit 0 with the result, 2 on a missing or unknown station."""
    station = getattr(args, "station", None)
    if station is None or station not in PARAMETERS:
        print(
            "rehab bench sensitivity: --station must be one of "
            f"{', '.join(sorted(PARAMETERS))} (got {station!r})",
            file=sys.stderr,
        )
        return 2
    trajectories = int(getattr(args, "trajectories", None) or DEFAULT_TRAJECTORIES)
    trials = getattr(args, "sensitivity_trials", None)
    result = run(station, trajectories=trajectories, trials=trials)
    if getattr(args, "json", False):
        from backend.bench import machine

        print(
            json.dumps(
                {"benchmark": f"sensitivity.{station}", "machine": machine(), "metrics": result},
                indent=2,
            )
        )
        return 0
    print(f"{result['method']}; {result['evaluations']} evaluations")
    for name, fig in result["figures"].items():
        lo, hi = fig["range"]
        print(
            f"{name:36s} range {lo:9.4g} .. {hi:<9.4g} most sensitive to "
            f"{fig['most_sensitive_to']:28s} rank rho across seeds "
            f"{fig['rank_spearman_across_seeds']:+.2f}"
            + ("" if fig["top_factor_agrees_across_seeds"] else " (top factor differs)")
        )
    return 0

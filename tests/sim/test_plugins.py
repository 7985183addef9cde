"""Station plugins: a module named in ``REHAB_STATION_PLUGINS`` adds its kinds to the registry.

Each test runs a fresh interpreter, because the registry loads its plugins once per
process (when a kind is first looked up), as the API, the worker and every session
process do.
"""

from __future__ import annotations

import ast
import os
import subprocess
import sys
from pathlib import Path

from sim.kinds import PLUGINS_ENV

ROOT = Path(__file__).resolve().parents[2]  # so that ``tests.plugins`` is importable
LIST_KINDS = "from sim.kinds import kinds; print(sorted(kinds()))"


def _python(code: str, plugins: str) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, PLUGINS_ENV: plugins}
    return subprocess.run(
        [sys.executable, "-c", code],
        cwd=ROOT,
        env=env,
        capture_output=True,
        text=True,
        timeout=120,
        check=False,
    )


def test_a_plugin_named_in_the_environment_is_registered_beside_the_built_ins() -> None:
    assert PLUGINS_ENV == "REHAB_STATION_PLUGINS"
    out = _python(LIST_KINDS, "tests.plugins.toy_kind")
    assert out.returncode == 0, out.stderr
    names = ast.literal_eval(out.stdout.strip().splitlines()[-1])
    assert "toy_joint" in names
    assert {"exo3d_fes", "planar_fes", "planar_hybrid"} <= set(names)


def test_a_plugin_kind_builds_and_runs_through_make_station() -> None:
    code = (
        "from sim.kinds import make_station; from sim.patient import ArmAnthropometrics; "
        "from sim.station import run_trial; "
        "station = make_station('toy_joint', {'trials': 1}, ArmAnthropometrics()); "
        "result, _ = run_trial(station, 1); "
        "print(station.planned_trials, result.label, result.block, result.task)"
    )
    out = _python(code, " tests.plugins.toy_kind , ")  # spaces and an empty entry are ignored
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["3", "assisted", "assisted", "reach_1"]


def test_an_unimportable_plugin_is_a_clear_error_naming_the_variable() -> None:
    out = _python(LIST_KINDS, "tests.plugins.toy_kind,tests.plugins.no_such_kind")
    assert out.returncode != 0
    last = out.stderr.strip().splitlines()[-1]
    assert last.startswith("RuntimeError: REHAB_STATION_PLUGINS: cannot import"), out.stderr
    assert "'tests.plugins.no_such_kind'" in last

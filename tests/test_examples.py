"""The scripts in ``examples/`` run on the simulation library alone and draw their figure.

Each runs in a fresh interpreter with ``--trials 2`` in a temporary folder; it must
print the error of every trial, write a PNG, and import nothing of the web
application.
"""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
EXAMPLES = ROOT / "examples"
#: script -> the series it prints a line per trial of (``<series> trial 1: ...``)
SERIES = {
    "planar_hybrid_paths.py": ("fuzzy ", "pi "),
    "planar_fes_ilc.py": ("",),
    "exo3d_fes_newton.py": ("newton ", "phase_lead "),
}
#: run as ``python script ...`` would, then refuse any module of the application
RUNNER = """
import runpy, sys
script = sys.argv[1]
sys.argv = sys.argv[1:]
sys.path.insert(0, str(__import__("pathlib").Path(script).parent))
runpy.run_path(script, run_name="__main__")
app = sorted({m.split(".")[0] for m in sys.modules} & {"backend", "fastapi", "uvicorn"})
assert not app, f"the example imported the application: {app}"
"""
TRIALS = 2


@pytest.mark.parametrize("script", sorted(SERIES))
def test_example_prints_each_trials_error_and_writes_its_figure(
    script: str, tmp_path: Path
) -> None:
    path = EXAMPLES / script
    assert path.is_file()
    source = path.read_text()
    assert source.startswith('"""') and "def main() -> None:" in source
    assert 'if __name__ == "__main__":\n    main()' in source
    # one script writes to its default, the current directory; the others to --out
    default = script == "planar_hybrid_paths.py"
    out = tmp_path / (f"{path.stem}.png" if default else "figure.png")
    args = ["--trials", str(TRIALS)] + ([] if default else ["--out", str(out)])
    proc = subprocess.run(
        [sys.executable, "-c", RUNNER, str(path), *args],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert proc.returncode == 0, proc.stderr
    for series in SERIES[script]:
        printed = re.findall(rf"^{series}trial (\d+): \D*(\d+\.\d+)", proc.stdout, re.MULTILINE)
        assert [int(k) for k, _ in printed] == list(range(1, TRIALS + 1)), proc.stdout
        assert all(float(error) > 0 for _, error in printed), proc.stdout
    assert out.is_file() and out.stat().st_size > 0, proc.stdout
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert f"wrote {out.relative_to(tmp_path) if default else out}" in proc.stdout

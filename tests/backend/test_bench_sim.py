"""`rehab bench sim`: the JSON document's keys and what they are made of (issue 20)."""

from __future__ import annotations

import json

import pytest

from backend import bench_sim
from backend.cli import main
from sim.stations import BUILT_IN, get_kind


def test_bench_sim_reports_every_station_and_the_patient_programme(
    capsys: pytest.CaptureFixture[str],
) -> None:
    assert main(["bench", "sim", "--json", "--programme-sessions", "1"]) == 0
    doc = json.loads(capsys.readouterr().out)
    assert doc["benchmark"] == "sim"
    assert {"cpu", "python"} <= set(doc["machine"])
    metrics = doc["metrics"]
    for kind in BUILT_IN:
        m = metrics[kind]
        ratio = m["trial_overhead_vs_mj_step"]
        # a trial does at least the bare steps it is compared with
        assert ratio["value"] > 1.0 and ratio["target"] == 1.5 and ratio["limit"] == 2.0
        assert m["realtime_factor"]["value"] > 0 and m["realtime_factor"]["unit"] == "x"
        assert m["build_s"]["value"] > 0 and m["build_s"]["first_s"] > 0
        tick = m["tick_us"]
        assert set(tick["split"]) == set(bench_sim.SPLIT)
        assert all(v >= 0 for v in tick["split"].values())
        # physics is at least the bare steps (the same ones, in the instrumented run)
        assert tick["split"]["physics"] > 0 and tick["mj_step_us"] > 0
        planned = get_kind(kind).planned(bench_sim.PROTOCOLS[kind])
        assert m["ticks"] > 0 and m["trials"] == len(planned)
    for kind in ("planar_fes", "exo3d_fes"):
        programme = metrics[kind]["patient_programme_s"]
        assert programme["sessions"] == 1
        assert programme["trials"] == bench_sim.PROGRAMME_TRIALS  # every block counted
        assert programme["target"] == 30.0 and programme["value"] > 0
    assert metrics["patient_programme_s"] == metrics["planar_fes"]["patient_programme_s"]


def test_bench_sim_refuses_an_empty_programme(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["bench", "sim", "--json", "--programme-sessions", "0"]) == 2
    assert "--programme-sessions" in capsys.readouterr().err


def test_the_programme_counts_unassisted_and_identification_trials_in_its_30() -> None:
    out = bench_sim.patient_programme_s("planar_fes", sessions=2, trials=12)
    assert out["trials"] == 24 and out["sessions"] == 2

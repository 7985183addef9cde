"""No crash for any patient: every station on 20 population patients (rehab bench population)."""

from __future__ import annotations

from backend.bench_population import STATIONS, run


def test_twenty_patients_run_every_station_without_an_exception() -> None:
    result = run(20)
    assert set(result["stations"]) == set(STATIONS)
    for kind, row in result["stations"].items():
        assert row["exceptions"] == [], kind
        assert all(isinstance(n, int) and n >= 0 for n in row["events"].values())
    for kind in ("exo3d_fes", "planar_fes"):
        err = result["stations"][kind]["identification_irc_error_percent"]
        assert err is not None and 0.0 < err["mean"] <= err["max"]

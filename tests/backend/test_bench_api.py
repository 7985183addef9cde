"""`rehab bench api`: a protective stop of the live session is placed in its phase."""

from __future__ import annotations

from backend.bench_api import _epoch, phase_of

PHASES = [
    ("sequential reads", 10.0, 12.0),
    ("API round 1", 16.0, 21.0),
    ("bare round 1", 25.0, 30.0),
]


def test_a_moment_falls_in_its_round_or_the_start_up_before_the_next() -> None:
    assert phase_of(11.0, PHASES) == "sequential reads"
    assert phase_of(16.0, PHASES) == "API round 1"
    assert phase_of(27.5, PHASES) == "bare round 1"
    assert phase_of(23.0, PHASES) == "before bare round 1"
    assert phase_of(5.0, PHASES) == "before sequential reads"
    assert phase_of(31.0, PHASES) == "after the reads"


def test_event_times_without_a_zone_are_utc() -> None:
    assert _epoch("1970-01-01T00:01:00") == 60.0
    assert _epoch("1970-01-01T01:01:00+01:00") == 60.0

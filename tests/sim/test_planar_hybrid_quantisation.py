"""planar_hybrid with coarse encoders: the position loop's error change and the speed stops.

Issue 15: population patients' active circle and figure-eight trials ended in speed
protective stops (202 of 540 and 125 of 540 at N = 30). The stops follow the encoder
resolution (2048 counts per revolution: one count is 1.4 mm at the end point): the fuzzy
position controller's error change (EC) was the difference of two successive ``tau_N``
computed from quantised angles, so every count flip kicked the controller's output (0.1-0.5
Nm per joint at rest on the circle); those kicks excite the tangential force loop, whose
fuzzy tuner raises ``K_P`` to 2 ``K_P`` at large force errors, and the oscillation grows
into a speed stop (17 Hz, a three-period cycle). The station now takes EC from the
measured joint speeds (``HybridGains.position_change_from_speed``). The stops are counted
from the station's own safety events.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import replace

import pytest

from sim.control.hybrid import HybridController, HybridGains
from sim.paths import planar_path
from sim.plants.five_bar import FiveBarParams, inverse_kinematics
from sim.population import draw
from sim.protocol import PlanarHybridProtocol
from sim.runner import BatchSink, run_session
from sim.stations.planar_hybrid import PlanarHybridStation

#: unimpaired patients with 2048-count encoders (the coarsest the population draws)
PATIENTS = (2, 3, 6)
TRIALS = 3


def _stop_causes(*, from_speed: bool) -> Counter[str]:
    """Causes of the stops on the fixed cohort: active circle both ways, 10 N resisted."""
    causes: Counter[str] = Counter()
    for k in PATIENTS:
        patient = draw("unimpaired", k)
        assert patient.robot.encoder_counts == 2048
        for direction in ("cw", "ccw"):
            protocol = PlanarHybridProtocol(
                trials=TRIALS, mode="active", trajectory="circle", direction=direction, load_n=10.0
            )
            station = PlanarHybridStation(
                protocol, patient.arm(), seed=k, context={"virtual_patient": patient.record()}
            )
            station.controller.gains = replace(
                station.controller.gains, position_change_from_speed=from_speed
            )
            sink = BatchSink(on_trip="finish")
            run_session(station, sink)
            for events in sink.events:
                stops = [e.cause for e in events if e.cause != "identification_failure"]
                causes[stops[0] if stops else "none"] += 1
    return causes


def test_speed_stops_on_coarse_encoders_come_from_the_differenced_error() -> None:
    """Measured with the default gains: 18 of 18 trials stop on speed before, 3 after."""
    before = _stop_causes(from_speed=False)
    after = _stop_causes(from_speed=True)
    n = len(PATIENTS) * 2 * TRIALS
    assert sum(before.values()) == sum(after.values()) == n
    assert before["speed"] >= n // 2
    assert after["speed"] <= 5
    assert set(after) <= {"none", "speed"}


def test_one_encoder_count_does_not_kick_the_position_controller() -> None:
    """At rest, a count flip changes the fuzzy output only through E, not through EC."""
    robot = FiveBarParams()
    path = planar_path("circle", "cw")
    step = 2.0 * 3.141592653589793 / 2048
    th = inverse_kinematics(path.points[200] + 0.002 * path.normals[200], robot)
    a = (step * round(th[0] / step), step * round(th[1] / step))
    b = (a[0] + step, a[1])
    outputs = {}
    for from_speed in (True, False):
        gains = HybridGains(position_change_from_speed=from_speed)
        flipped = HybridController(path, robot, "fuzzy", gains)
        flipped.reset(200)
        flipped.step(a, (0.0, 0.0), (0.0, 0.0), 0.0, force_loop=False)
        fresh = HybridController(path, robot, "fuzzy", gains)
        fresh.reset(flipped.index)
        after = flipped.step(b, (0.0, 0.0), (0.0, 0.0), 0.0, force_loop=False)
        first = fresh.step(b, (0.0, 0.0), (0.0, 0.0), 0.0, force_loop=False)
        outputs[from_speed] = max(abs(after.tau[k] - first.tau[k]) for k in range(2))
    assert outputs[True] == pytest.approx(0.0, abs=1e-12)
    assert outputs[False] > 0.5  # Nm: the differenced count alone

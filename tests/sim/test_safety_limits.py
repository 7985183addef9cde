"""The safety layer at its edges: each limit exactly at, just above and just below, NaN and
inf, every cause with its event text, the latch (estop, trip, reset, cause), clipping
episodes, limit validation and check_motion's order. Written to kill the mutants of
sim/safety.py (docs/SAFETY.md)."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from sim.safety import (
    ABSOLUTE_MAX_PULSE_WIDTH_US,
    MotionLimits,
    SafetyEvent,
    SafetyLimits,
    SafetySupervisor,
    check_motion,
)

NAN = float("nan")
INF = float("inf")


# --- SafetyLimits -------------------------------------------------------------------------


def test_the_default_limits_are_the_documented_ones() -> None:
    limits = SafetyLimits()
    assert ABSOLUTE_MAX_PULSE_WIDTH_US == 300.0
    assert limits.max_pulse_width_us == 300.0
    assert limits.max_joint_torque_nm == 30.0
    assert limits.max_joint_speed_rad_s == 5.0
    assert limits.pulse_width_limit_us == 300.0


@pytest.mark.parametrize(
    ("configured", "applied"), [(299.0, 299.0), (300.0, 300.0), (301.0, 300.0), (INF, 300.0)]
)
def test_the_applied_pulse_width_ceiling_never_exceeds_300(
    configured: float, applied: float
) -> None:
    assert SafetyLimits(max_pulse_width_us=configured).pulse_width_limit_us == applied


@pytest.mark.parametrize(
    "name", ["max_pulse_width_us", "max_joint_torque_nm", "max_joint_speed_rad_s"]
)
@pytest.mark.parametrize("value", [0.0, -0.5, NAN])
def test_each_safety_limit_refuses_zero_negative_and_nan_with_its_name(
    name: str, value: float
) -> None:
    with pytest.raises(ValueError) as info:
        SafetyLimits(**{name: value})
    assert str(info.value) == f"{name} must be > 0, got {value!r}"


@pytest.mark.parametrize(
    "name", ["max_pulse_width_us", "max_joint_torque_nm", "max_joint_speed_rad_s"]
)
def test_each_safety_limit_accepts_a_small_positive_value(name: str) -> None:
    assert getattr(SafetyLimits(**{name: 0.5}), name) == 0.5


# --- pulse widths -------------------------------------------------------------------------


def test_a_pulse_width_exactly_at_the_limit_passes_without_an_event() -> None:
    sup = SafetySupervisor(SafetyLimits(max_pulse_width_us=180.0))
    assert sup.filter({"pw_us": 180.0}) == ({"pw_us": 180.0}, [])
    assert sup.filter({"pw_us": 179.9}) == ({"pw_us": 179.9}, [])


def test_a_pulse_width_just_above_the_limit_is_clipped_with_the_value_and_the_limit() -> None:
    sup = SafetySupervisor(SafetyLimits(max_pulse_width_us=180.0))
    out, events = sup.filter({"pw_deltoid_us": 180.25}, t=2.5)
    assert out == {"pw_deltoid_us": 180.0}
    assert events == [
        SafetyEvent("pulse_width_clipped", "pw_deltoid_us 180.2 us clipped to 180.0", 2.5)
    ]


def test_the_absolute_ceiling_applies_when_the_patient_maximum_is_above_it() -> None:
    sup = SafetySupervisor(SafetyLimits(max_pulse_width_us=500.0))
    assert sup.filter({"pw_us": 300.0}) == ({"pw_us": 300.0}, [])
    out, events = sup.filter({"pw_us": 300.5})
    assert out == {"pw_us": 300.0}
    assert events == [SafetyEvent("pulse_width_clipped", "pw_us 300.5 us clipped to 300.0", 0.0)]


@pytest.mark.parametrize("value", [-0.5, -40.0, -INF])
def test_a_negative_pulse_width_becomes_zero_without_an_event(value: float) -> None:
    sup = SafetySupervisor(SafetyLimits(max_pulse_width_us=180.0))
    assert sup.filter({"pw_us": value}) == ({"pw_us": 0.0}, [])


def test_a_pulse_width_between_zero_and_one_above_a_small_limit_is_reported() -> None:
    sup = SafetySupervisor(SafetyLimits(max_pulse_width_us=0.5))
    out, events = sup.filter({"pw_us": 0.75})
    assert out == {"pw_us": 0.5}
    assert [(e.cause, e.detail) for e in events] == [
        ("pulse_width_clipped", "pw_us 0.8 us clipped to 0.5")
    ]


@pytest.mark.parametrize(("value", "text"), [(NAN, "nan"), (INF, "inf")])
def test_a_pulse_width_that_is_not_finite_becomes_zero_and_is_reported(
    value: float, text: str
) -> None:
    sup = SafetySupervisor(SafetyLimits(max_pulse_width_us=180.0))
    out, events = sup.filter({"pw_us": value}, t=1.0)
    assert out == {"pw_us": 0.0}
    assert events == [SafetyEvent("pulse_width_clipped", f"pw_us {text} us clipped to 0.0", 1.0)]


# --- torques ------------------------------------------------------------------------------


@pytest.mark.parametrize("value", [5.0, -5.0, 4.9, -4.9, 0.0])
def test_a_torque_at_or_within_the_limit_passes_with_its_sign(value: float) -> None:
    sup = SafetySupervisor(SafetyLimits(max_joint_torque_nm=5.0))
    assert sup.filter({"tau_nm": value}) == ({"tau_nm": value}, [])


@pytest.mark.parametrize(("value", "safe"), [(5.25, 5.0), (-5.25, -5.0), (-90.0, -5.0)])
def test_a_torque_just_beyond_the_limit_is_clipped_keeping_its_sign(
    value: float, safe: float
) -> None:
    sup = SafetySupervisor(SafetyLimits(max_joint_torque_nm=5.0))
    out, events = sup.filter({"tau_nm": value}, t=0.25)
    assert out == {"tau_nm": safe}
    assert events == [
        SafetyEvent("torque_clipped", f"tau_nm {value:.1f} Nm clipped to {safe:.1f}", 0.25)
    ]


@pytest.mark.parametrize(("value", "text"), [(NAN, "nan"), (INF, "inf"), (-INF, "-inf")])
def test_a_torque_that_is_not_finite_becomes_zero_and_is_reported(value: float, text: str) -> None:
    sup = SafetySupervisor(SafetyLimits(max_joint_torque_nm=5.0))
    out, events = sup.filter({"tau_nm": value})
    assert out == {"tau_nm": 0.0}
    assert events == [SafetyEvent("torque_clipped", f"tau_nm {text} Nm clipped to 0.0", 0.0)]


# --- other commands, clipping episodes ----------------------------------------------------


def test_commands_of_other_units_pass_unchanged_beside_clipped_ones() -> None:
    sup = SafetySupervisor(SafetyLimits(max_pulse_width_us=100.0, max_joint_torque_nm=5.0))
    out, events = sup.filter({"gain": 1e6, "pw_us": 150.0, "mode": -3, "tau_nm": -6.0})
    assert out == {"gain": 1e6, "pw_us": 100.0, "mode": -3.0, "tau_nm": -5.0}
    assert isinstance(out["mode"], float)
    assert [e.cause for e in events] == ["pulse_width_clipped", "torque_clipped"]


def test_each_clipping_episode_gives_one_event_per_channel() -> None:
    sup = SafetySupervisor(SafetyLimits(max_pulse_width_us=100.0, max_joint_torque_nm=5.0))
    causes: list[str] = []
    for pw, tau in [(150.0, 1.0), (160.0, 9.0), (170.0, 9.0), (50.0, 9.0), (50.0, 1.0)]:
        causes += [e.cause for e in sup.filter({"pw_us": pw, "tau_nm": tau})[1]]
    assert causes == ["pulse_width_clipped", "torque_clipped"]
    # a new episode on each channel is reported again, once
    for _ in range(3):
        causes += [e.cause for e in sup.filter({"pw_us": 150.0, "tau_nm": -9.0})[1]]
    assert causes == ["pulse_width_clipped", "torque_clipped"] * 2


def test_a_negative_pulse_width_ends_a_clipping_episode() -> None:
    sup = SafetySupervisor(SafetyLimits(max_pulse_width_us=100.0))
    assert len(sup.filter({"pw_us": 150.0})[1]) == 1
    assert sup.filter({"pw_us": -10.0}) == ({"pw_us": 0.0}, [])
    assert len(sup.filter({"pw_us": 150.0})[1]) == 1


# --- joint speed trip ---------------------------------------------------------------------


@pytest.mark.parametrize("speeds", [[5.0], [-5.0], (4.99, -5.0), np.array([5.0, -5.0])])
def test_a_joint_speed_exactly_at_the_limit_does_not_trip(speeds: Any) -> None:
    sup = SafetySupervisor(SafetyLimits(max_joint_speed_rad_s=5.0))
    assert sup.filter({"tau_nm": 1.0}, joint_speeds=speeds) == ({"tau_nm": 1.0}, [])
    assert not sup.latched and sup.cause == ""


def test_a_joint_speed_just_above_the_limit_trips_and_names_the_worst_joint() -> None:
    sup = SafetySupervisor(SafetyLimits(max_joint_speed_rad_s=5.0))
    out, events = sup.filter(
        {"tau_nm": 1.0, "pw_us": 50.0}, t=3.0, joint_speeds=np.array([5.01, -6.5, 6.0])
    )
    assert out == {"tau_nm": 0.0, "pw_us": 0.0}
    assert events == [
        SafetyEvent("speed", "joint speed 6.50 rad/s above 5.00 rad/s: protective stop", 3.0)
    ]
    assert sup.latched and sup.cause == "speed"


@pytest.mark.parametrize("speeds", [[7.0, NAN], (NAN,), np.array([NAN, 9.0])])
def test_a_joint_speed_that_is_not_a_number_trips_and_says_so(speeds: Any) -> None:
    sup = SafetySupervisor(SafetyLimits(max_joint_speed_rad_s=5.0))
    _, events = sup.filter({"tau_nm": 1.0}, joint_speeds=speeds)
    assert events == [
        SafetyEvent("speed", "joint speed nan rad/s above 5.00 rad/s: protective stop", 0.0)
    ]


def test_a_speed_trip_reports_the_configured_limit() -> None:
    sup = SafetySupervisor(SafetyLimits(max_joint_speed_rad_s=2.25))
    _, events = sup.filter({}, joint_speeds=[-INF])
    assert [e.detail for e in events] == ["joint speed inf rad/s above 2.25 rad/s: protective stop"]


def test_over_speed_while_latched_keeps_the_first_cause_and_adds_no_event() -> None:
    sup = SafetySupervisor(SafetyLimits(max_joint_speed_rad_s=5.0))
    sup.estop(t=1.0)
    out, events = sup.filter({"pw_us": 10.0}, t=1.1, joint_speeds=[9.0])
    assert out == {"pw_us": 0.0}
    assert events == [SafetyEvent("estop", "e-stop pressed", 1.0)]
    assert sup.cause == "estop"


# --- latch: estop, trip, reset, cause -----------------------------------------------------


def test_estop_defaults_give_the_event_at_time_zero_with_its_text() -> None:
    sup = SafetySupervisor()
    assert sup.cause == "" and not sup.latched
    sup.estop()
    assert sup.latched and sup.cause == "estop"
    out, events = sup.filter({"pw_us": 100.0, "tau_nm": -3.0, "gain": 2.0})
    assert out == {"pw_us": 0.0, "tau_nm": 0.0, "gain": 0.0}
    assert events == [SafetyEvent("estop", "e-stop pressed", 0.0)]


def test_a_second_estop_while_latched_adds_no_event() -> None:
    sup = SafetySupervisor()
    sup.estop(t=1.0, detail="operator")
    sup.estop(t=2.0, detail="again")
    assert sup.filter({})[1] == [SafetyEvent("estop", "operator", 1.0)]
    assert sup.filter({})[1] == []  # reported once


def test_trip_latches_with_its_cause_detail_and_time() -> None:
    sup = SafetySupervisor()
    sup.trip("workspace", "end point left the workspace", t=4.5)
    assert sup.latched and sup.cause == "workspace"
    sup.trip("force", "too much force", t=5.0)  # already latched: first cause kept
    sup.estop(t=5.5)
    assert sup.cause == "workspace"
    out, events = sup.filter({"pw_us": 100.0})
    assert out == {"pw_us": 0.0}
    assert events == [SafetyEvent("workspace", "end point left the workspace", 4.5)]


def test_trip_defaults_to_time_zero() -> None:
    sup = SafetySupervisor()
    sup.trip("force", "interaction force")
    assert sup.filter({})[1] == [SafetyEvent("force", "interaction force", 0.0)]


def test_reset_clears_the_latch_and_the_cause_and_a_new_estop_is_reported() -> None:
    sup = SafetySupervisor()
    sup.trip("speed", "fast", t=1.0)
    sup.reset()
    assert not sup.latched and sup.cause == ""
    assert sup.filter({"pw_us": 100.0}, t=2.0) == (
        {"pw_us": 100.0},
        [SafetyEvent("speed", "fast", 1.0)],  # the trip itself is still reported
    )
    sup.estop(t=3.0)
    assert sup.cause == "estop"
    assert sup.filter({"pw_us": 100.0})[1] == [SafetyEvent("estop", "e-stop pressed", 3.0)]


def test_reset_forgets_the_clipping_memory() -> None:
    sup = SafetySupervisor(SafetyLimits(max_pulse_width_us=100.0))
    assert len(sup.filter({"pw_us": 150.0})[1]) == 1
    sup.reset()
    _, events = sup.filter({"pw_us": 150.0})
    assert [e.cause for e in events] == ["pulse_width_clipped"]


def test_a_supervisor_without_limits_uses_the_defaults_and_one_with_limits_uses_them() -> None:
    assert SafetySupervisor().limits == SafetyLimits()
    limits = SafetyLimits(max_joint_torque_nm=1.0)
    assert SafetySupervisor(limits).limits is limits


# --- MotionLimits and check_motion --------------------------------------------------------


def test_the_default_motion_limits_are_the_documented_ones() -> None:
    limits = MotionLimits()
    assert limits.workspace_min_m == (-0.5, -1.0)
    assert limits.workspace_max_m == (0.5, -0.2)
    assert limits.max_path_deviation_m == 0.03
    assert limits.max_speed_m_s == 0.5
    assert limits.max_force_n == 80.0


@pytest.mark.parametrize("name", ["max_path_deviation_m", "max_speed_m_s", "max_force_n"])
@pytest.mark.parametrize("value", [0.0, -1.0, NAN])
def test_each_motion_limit_refuses_zero_negative_and_nan_with_its_name(
    name: str, value: float
) -> None:
    with pytest.raises(ValueError) as info:
        MotionLimits(**{name: value})  # type: ignore[arg-type]
    assert str(info.value) == f"{name} must be > 0, got {value!r}"


@pytest.mark.parametrize("name", ["max_path_deviation_m", "max_speed_m_s", "max_force_n"])
def test_each_motion_limit_accepts_a_small_positive_value(name: str) -> None:
    limits = MotionLimits(**{name: 0.5})  # type: ignore[arg-type]
    assert getattr(limits, name) == 0.5


@pytest.mark.parametrize(
    ("lo", "hi"),
    [
        ((0.0, 0.0), (0.0, 1.0)),  # no width
        ((0.0, 0.0), (1.0, 0.0)),  # no height
        ((1.0, 0.0), (0.0, 1.0)),  # x reversed
        ((0.0, 1.0), (1.0, 0.0)),  # y reversed
        ((1.0, 0.0), (0.5, 1.0)),  # x reversed, hi x above lo y
    ],
)
def test_a_workspace_without_area_is_refused(
    lo: tuple[float, float], hi: tuple[float, float]
) -> None:
    with pytest.raises(ValueError) as info:
        MotionLimits(workspace_min_m=lo, workspace_max_m=hi)
    assert str(info.value) == f"workspace_min_m {lo} must lie below workspace_max_m {hi}"


def test_a_small_workspace_is_accepted() -> None:
    limits = MotionLimits(workspace_min_m=(0.0, 0.0), workspace_max_m=(0.01, 0.01))
    assert limits.workspace_max_m == (0.01, 0.01)


LIMITS = MotionLimits(
    workspace_min_m=(-0.5, -1.0),
    workspace_max_m=(0.5, -0.2),
    max_path_deviation_m=0.2,
    max_speed_m_s=0.5,
    max_force_n=80.0,
)
OK = {"position": (0.0, -0.6), "path_deviation_m": 0.0, "speed_m_s": 0.1, "force_n": 10.0}


def check(**changes: object) -> tuple[str, str] | None:
    return check_motion(LIMITS, **{**OK, **changes})  # type: ignore[arg-type]


@pytest.mark.parametrize("position", [(-0.5, -1.0), (0.5, -0.2), (-0.5, -0.2), (0.5, -1.0)])
def test_the_workspace_corners_are_inside(position: tuple[float, float]) -> None:
    assert check(position=position) is None


@pytest.mark.parametrize(
    ("position", "text"),
    [
        ((-0.501, -0.6), "(-0.501, -0.600)"),
        ((0.501, -0.6), "(0.501, -0.600)"),
        ((0.0, -1.001), "(0.000, -1.001)"),
        ((0.0, -0.199), "(0.000, -0.199)"),
        ((NAN, -0.6), "(nan, -0.600)"),
        ((0.0, NAN), "(0.000, nan)"),
    ],
)
def test_an_end_point_just_outside_any_edge_leaves_the_workspace(
    position: tuple[float, float], text: str
) -> None:
    assert check(position=position) == (
        "workspace",
        f"end point {text} m left the workspace: protective stop",
    )


@pytest.mark.parametrize("deviation", [0.2, -0.2, 0.1999])
def test_a_path_deviation_at_the_limit_either_side_passes(deviation: float) -> None:
    assert check(path_deviation_m=deviation) is None


@pytest.mark.parametrize(
    ("deviation", "text"), [(0.25, "25.0"), (-0.25, "25.0"), (0.2001, "20.0"), (NAN, "nan")]
)
def test_a_path_deviation_beyond_the_limit_trips_with_both_in_cm(
    deviation: float, text: str
) -> None:
    assert check(path_deviation_m=deviation) == (
        "path_deviation",
        f"{text} cm from the path, limit 20.0 cm: protective stop",
    )


@pytest.mark.parametrize("speed", [0.5, 0.4999, 0.0])
def test_an_end_point_speed_at_the_limit_passes(speed: float) -> None:
    assert check(speed_m_s=speed) is None


@pytest.mark.parametrize(("speed", "text"), [(0.5001, "0.50"), (1.25, "1.25"), (NAN, "nan")])
def test_an_end_point_speed_above_the_limit_trips(speed: float, text: str) -> None:
    assert check(speed_m_s=speed) == (
        "speed",
        f"end-point speed {text} m/s above 0.50 m/s: protective stop",
    )


@pytest.mark.parametrize("force", [80.0, 79.99, 0.0])
def test_an_interaction_force_at_the_limit_passes(force: float) -> None:
    assert check(force_n=force) is None


@pytest.mark.parametrize(("force", "text"), [(80.01, "80.0"), (95.25, "95.2"), (NAN, "nan")])
def test_an_interaction_force_above_the_limit_trips(force: float, text: str) -> None:
    assert check(force_n=force) == (
        "force",
        f"interaction force {text} N above 80.0 N: protective stop",
    )


def test_check_motion_reports_the_first_limit_in_order() -> None:
    bad = {"position": (2.0, 0.0), "path_deviation_m": 1.0, "speed_m_s": 9.0, "force_n": 900.0}
    order = []
    for name in ("position", "path_deviation_m", "speed_m_s", "force_n"):
        result = check(**bad)
        assert result is not None
        order.append(result[0])
        bad[name] = OK[name]
    assert order == ["workspace", "path_deviation", "speed", "force"]
    assert check(**bad) is None

"""The hot path's causes of cost (issue 20): preallocated samples, lazy telemetry,
the cached LAD impulse response and the banded Newton solve equal to the recursions."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from sim.ilc import NormOptimal
from sim.ilc_newton import EQUALITY_RTOL, NewtonILC
from sim.muscle import HammersteinMuscle
from sim.patient import ArmAnthropometrics
from sim.protocol import Exo3dFesProtocol
from sim.runner import BatchSink, run_session
from sim.samples import SampleBuffer
from sim.station import BaseStation, Tick
from sim.stations import get_kind, make_station
from sim.stations.exo3d_fes import _BE, JOINT_NAMES, Exo3dFesStation

QUICK: dict[str, dict[str, Any]] = {
    "planar_hybrid": {"trials": 2},
    "planar_fes": {"trials": 1, "unassisted_tracking": False, "identification": "never"},
    "exo3d_fes": {"trials": 2, "movement_s": 4.0, "padding_s": 1.0},
}


class _Keep(BatchSink):
    def __init__(self) -> None:
        super().__init__()
        self.ticks: list[Tick] = []

    def on_tick(self, index: int, tick: Tick, tripped: bool) -> None:
        self.ticks.append(tick)


def _station(kind: str) -> BaseStation:
    return make_station(kind, QUICK[kind], ArmAnthropometrics(), 0)


def test_sample_buffer_reuses_its_rows_and_copies_columns_out() -> None:
    buf = SampleBuffer(("t", "x"), rows=4)
    store = buf.data
    buf.row(0, (0.0, 1.0))
    buf.row(1, np.array([0.1, 2.0]))
    cols = buf.columns(2)
    assert list(cols) == ["t", "x"] and cols["x"].tolist() == [1.0, 2.0]
    assert cols["x"].flags.c_contiguous
    buf.start(3)  # fits: the same memory, zeroed
    assert buf.allocations == 1 and np.shares_memory(buf.data, store)
    assert not buf.data.any() and cols["x"].tolist() == [1.0, 2.0]  # the copy stayed
    buf.start(6)  # does not fit: one new allocation
    assert buf.allocations == 2 and buf.data.shape == (6, 2)
    assert buf.column("x").shape == (6,)


@pytest.mark.parametrize("kind", sorted(QUICK))
def test_samples_are_preallocated_once_and_written_in_place(kind: str) -> None:
    station = _station(kind)
    buffer = station._samples  # type: ignore[attr-defined]
    seen: set[int] = set()
    real_row = buffer.row

    def row(i: int, values: object) -> None:
        seen.add(id(buffer.data))
        real_row(i, values)

    buffer.row = row
    sink = _Keep()
    run_session(station, sink)
    # every tick wrote a row into the buffer of its trial: one array per trial, no
    # allocation per tick (a trial of the same length reuses the memory)
    assert len(seen) <= len(sink.results)
    assert buffer.allocations <= 1 + len({r.samples["t"].shape[0] for r in sink.results})
    for result in sink.results:
        assert set(result.samples) == set(station.sample_schema)
        n = result.samples["t"].shape[0]
        assert all(col.shape == (n,) for col in result.samples.values())


@pytest.mark.parametrize("kind", ["planar_hybrid", "exo3d_fes"])
def test_telemetry_frames_are_built_only_when_read(kind: str) -> None:
    station = _station(kind)
    sink = _Keep()
    run_session(station, sink)
    declared = {q.name for q in get_kind(kind).telemetry}
    assert sink.ticks and not any(t.telemetry_built for t in sink.ticks)
    tick = sink.ticks[len(sink.ticks) // 2]
    frame = tick.telemetry  # a subscriber reads it: built now, once
    assert tick.telemetry_built and set(frame) <= declared and frame
    assert tick.telemetry is frame
    assert all(np.isfinite(v) for v in frame.values())


def test_tick_given_telemetry_keeps_it() -> None:
    tick = Tick(0.0, "move", 0.0, {"tau_nm": 0.0}, [], {"angle_rad": 1.0})
    assert tick.telemetry_built and tick.telemetry == {"angle_rad": 1.0}
    assert Tick(0.0, "move", 0.0, {}).telemetry == {}
    lazy = Tick(0.0, "move", 0.0, {}, frame=lambda: {"angle_rad": 1.0})
    assert lazy == tick.__class__(0.0, "move", 0.0, {}, [], {"angle_rad": 1.0})


def test_impulse_response_is_cached_by_its_parameters_and_handed_out_as_a_copy() -> None:
    muscle = HammersteinMuscle(5.0, natural_frequency_rad_s=3.3, delay_s=0.021)
    first = muscle.impulse_response(0.025, 40)
    # what the cache holds is what the LAD gives sample by sample
    probe = HammersteinMuscle(
        1.0, threshold_us=0.0, saturation_us=300.0, natural_frequency_rad_s=3.3, delay_s=0.021
    )
    direct = [probe._step_activation(1.0 if k == 0 else 0.0, 0.025, clip=False) for k in range(40)]
    assert first.tolist() == direct
    first[:] = -1.0  # a caller's copy: the cache is untouched
    again = HammersteinMuscle(9.0, natural_frequency_rad_s=3.3, delay_s=0.021)
    assert again.impulse_response(0.025, 40).tolist() == direct


class _Reference(NormOptimal):
    """The sample-by-sample recursions of :class:`sim.ilc.NormOptimal` (no operator)."""

    MAX_OPERATOR_ENTRIES = 0


def _reference_solve(
    newton: NewtonILC, lin: tuple[np.ndarray, ...], e: np.ndarray
) -> tuple[np.ndarray, int]:
    n = e.shape[0]
    a, b, c, d = lin
    inner = _Reference(a, b, c, d, newton.Q, newton.R, n_samples=n)
    norm0 = float(np.linalg.norm(e))
    dv = np.zeros((n, inner.model.n_inputs))
    residual, iterations, last = e, 0, norm0
    for _ in range(newton.max_inner_iterations):
        if newton._converged(residual, norm0):
            break
        dv = inner.update(dv, residual)
        residual = e - inner.model.simulate(dv)
        iterations += 1
        now = float(np.linalg.norm(residual))
        if last - now < newton.stall_tolerance * norm0:
            break
        last = now
    return dv, iterations


def _assert_equal_steps(newton: NewtonILC, lin: tuple[np.ndarray, ...], e: np.ndarray) -> None:
    step = newton.solve(lin, e)
    dv, iterations = _reference_solve(newton, lin, e)
    assert step.inner_iterations == iterations
    scale = float(np.max(np.abs(dv)))
    assert scale > 0.0
    assert float(np.max(np.abs(step.dv - dv))) <= EQUALITY_RTOL * scale


def test_banded_newton_solve_equals_the_recursions_on_a_random_ltv_model() -> None:
    rng = np.random.default_rng(3)
    n, ns, m, p = 150, 6, 2, 2
    a = 0.9 * np.eye(ns) + 0.05 * rng.standard_normal((n, ns, ns))
    b = rng.standard_normal((n, ns, m))
    c = rng.standard_normal((p, ns))
    d = 0.1 * rng.standard_normal((n, p, m))  # with feedthrough
    e = np.cumsum(rng.standard_normal((n, p)), axis=0) * 0.01
    newton = NewtonILC(Q=30.0, R=1.0, tolerance=1e-6, absolute_tolerance=0.0)
    _assert_equal_steps(newton, (a, b, c, d), e)
    _assert_equal_steps(newton, (a, b, c, np.zeros((p, m))), e)  # D = 0: no feedthrough


def test_banded_newton_solve_equals_the_recursions_on_the_exo_linearization() -> None:
    station = Exo3dFesStation(
        Exo3dFesProtocol(movement_s=4.0, padding_s=1.0, algorithm="newton", trials=1),
        ArmAnthropometrics(),
        0,
    )
    captured: dict[str, object] = {}
    real = station.newton.solve

    def solve(lin: tuple[np.ndarray, ...], e: np.ndarray) -> object:
        captured["lin"], captured["e"] = lin, e
        return real(lin, e)

    station.newton.solve = solve  # type: ignore[method-assign,assignment]
    run_session(station, BatchSink())
    lin, e = captured["lin"], captured["e"]
    assert isinstance(e, np.ndarray) and e.shape[1] == len(_BE) and len(JOINT_NAMES) == 5
    _assert_equal_steps(station.newton, lin, e)  # type: ignore[arg-type]


def test_scalar_inverse_recruitment_is_the_array_version_bit_for_bit() -> None:
    muscle = HammersteinMuscle(5.0, threshold_us=40.0, saturation_us=250.0)
    values = np.concatenate([np.linspace(-0.5, 1.5, 4001), [0.0, -0.0, 1.0, np.nan]])
    array = muscle.inverse_recruitment(values)
    scalar = np.array([muscle.inverse_recruitment_scalar(float(v)) for v in values])
    assert np.array_equal(array, scalar)

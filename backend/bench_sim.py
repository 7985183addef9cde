"""`rehab bench sim`: what a simulated trial costs beside MuJoCo's own stepping.

For each built-in station kind, in one run:

- ``trial_overhead_vs_mj_step``: the wall time of a session's trials (begin, every
  control tick, scoring and learning) over the wall time of the bare
  ``mujoco.mj_step`` calls those ticks make, replayed on the same model from the same
  states (``mj_getState`` / ``mj_setState``, ``mjSTATE_INTEGRATION``) with the same
  ``nstep`` batching;
- ``realtime_factor``: simulated seconds per wall second of those trials;
- ``build_s``: building the station (median of three; ``first_s`` the first, imports
  and caches included);
- ``tick_us``: the per-tick time split into physics (every ``mj_*`` call of a tick),
  controller, safety, logging (the sample rows), telemetry (the sink's ``on_tick``;
  frames are built only when read) and the rest of the station (sensors, the virtual
  patient), from a second, instrumented run of the same session;
  ``telemetry_frame_us`` is what one frame costs when someone reads it.

And ``patient_programme_s``: a virtual patient's 18 sessions of 30 trials (unassisted
ones included) through :func:`sim.runner.run_batch`, one process, for ``planar_fes``
and ``exo3d_fes``.

The timing runs and the instrumented run are separate: the ratio and the real-time
factor never carry the instrumentation's own cost. Both sides of the ratio are the
fastest of :data:`REPEATS` (fresh, identical stations; the bare replay likewise), so a
shared machine's load spikes weigh on neither; ``cpu`` beside the ratio is the same ratio
in this process's CPU time.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from collections.abc import Callable
from typing import Any

import mujoco
import numpy as np

from sim.patient import ArmAnthropometrics
from sim.runner import BatchSink, run_batch, run_session
from sim.station import BaseStation, Tick, run_trial
from sim.stations import BUILT_IN, get_kind, make_station

__all__ = ["PROTOCOLS", "REPEATS", "SPLIT", "overhead", "patient_programme_s", "run_sim"]

#: the session each kind is measured on (a short one; defaults otherwise). planar_fes
#: runs without its identification test, whose least-squares fit is no per-tick cost
#: (``identification_trial_s`` reports it apart)
PROTOCOLS: dict[str, dict[str, Any]] = {
    "planar_hybrid": {"trials": 4},
    "planar_fes": {"trials": 4, "identification": "never"},
    "exo3d_fes": {"trials": 4},
}
#: the per-tick buckets, in report order ("station" is what is left)
SPLIT = ("physics", "controller", "safety", "logging", "telemetry", "station")
#: per kind: station attributes whose methods are the controller (dotted paths)
_CONTROLLERS: dict[str, tuple[str, ...]] = {
    "planar_hybrid": ("controller.step",),
    "planar_fes": ("pd.__call__", "linearizer.pulse_width"),
    "exo3d_fes": (
        "id_deltoid.inverse_recruitment_scalar",
        "id_triceps.inverse_recruitment_scalar",
    ),
}
_PHYSICS = ("mj_step", "mj_forward", "mj_kinematics")
_SPEC = mujoco.mjtState.mjSTATE_INTEGRATION
#: timing runs and bare replays per kind; the fastest of each is reported
REPEATS = 5
PROGRAMME_SESSIONS = 18
PROGRAMME_TRIALS = 30


def _build(kind: str, **protocol: Any) -> BaseStation:
    return make_station(kind, {**PROTOCOLS[kind], **protocol}, ArmAnthropometrics(), 0)


class _Clock:
    """Wall time per bucket, by wrapping callables (instrumented run only)."""

    def __init__(self) -> None:
        self.s: dict[str, float] = dict.fromkeys(SPLIT, 0.0)
        self.active = False

    def wrap(self, fn: Callable[..., Any], bucket: str) -> Callable[..., Any]:
        s = self.s
        clock = time.perf_counter

        def timed(*args: Any, **kwargs: Any) -> Any:
            if not self.active:
                return fn(*args, **kwargs)
            t0 = clock()
            try:
                return fn(*args, **kwargs)
            finally:
                s[bucket] += clock() - t0

        return timed


class _Callable:
    """Stands in for a callable object (a PD controller) so that its calls are timed."""

    def __init__(self, obj: Any, timed: Callable[..., Any]) -> None:
        self._obj = obj
        self._timed = timed

    def __call__(self, *args: Any, **kwargs: Any) -> Any:
        return self._timed(*args, **kwargs)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._obj, name)


def _instrument(kind: str, station: BaseStation, clock: _Clock) -> None:
    for path in _CONTROLLERS.get(kind, ()):
        owner_name, method = path.rsplit(".", 1)
        owner: Any = station
        parent: Any = station
        for part in owner_name.split("."):
            parent, owner = owner, getattr(owner, part, None)
        if owner is None or not hasattr(owner, method):
            continue  # a station without that part (a plugin, an older version)
        if method == "__call__":
            setattr(
                parent, owner_name.split(".")[-1], _Callable(owner, clock.wrap(owner, "controller"))
            )
        else:
            setattr(owner, method, clock.wrap(getattr(owner, method), "controller"))
    sup = station.supervisor
    sup.filter = clock.wrap(sup.filter, "safety")  # type: ignore[method-assign]
    sup.trip = clock.wrap(sup.trip, "safety")  # type: ignore[method-assign]
    module = sys.modules[type(station).__module__]
    if hasattr(module, "check_motion"):
        module.check_motion = clock.wrap(module.check_motion, "safety")  # type: ignore[attr-defined]
    buf = getattr(station, "_samples", None)
    if buf is not None and hasattr(buf, "row"):
        buf.row = clock.wrap(buf.row, "logging")


class _TimingSink(BatchSink):
    """A batch run that also reads each tick's telemetry, timed, when asked to."""

    def __init__(self, clock: _Clock | None = None, read_telemetry: bool = False) -> None:
        super().__init__()
        self.ticks = 0
        self._clock = clock
        self._read = read_telemetry
        self.frame_s = 0.0

    def on_tick(self, index: int, tick: Tick, tripped: bool) -> None:
        self.ticks += 1
        if self._read:
            t0 = time.perf_counter()
            _ = tick.telemetry
            self.frame_s += time.perf_counter() - t0


def overhead(kind: str) -> dict[str, Any]:
    """The figures of one kind (see the module docstring)."""
    builds = []
    for _ in range(3):
        t0 = time.perf_counter()
        station = _build(kind)
        builds.append(time.perf_counter() - t0)

    # 1. the timing runs: nothing wrapped; the fastest of REPEATS (the machine is shared)
    walls, cpus = [], []
    for _ in range(REPEATS):
        station = _build(kind)
        sink = _TimingSink()
        c0, t0 = time.process_time(), time.perf_counter()
        run_session(station, sink)
        walls.append(time.perf_counter() - t0)
        cpus.append(time.process_time() - c0)
    wall, cpu = min(walls), min(cpus)
    sim_s = sum(r.duration_s for r in sink.results)
    ticks = sink.ticks

    # 2. the instrumented run of the same session (same seed: the same states)
    station = _build(kind)
    clock = _Clock()
    _instrument(kind, station, clock)
    model = station.model
    states: list[tuple[np.ndarray, int]] = []
    size = mujoco.mj_stateSize(model, _SPEC)
    real = {name: getattr(mujoco, name) for name in _PHYSICS}

    def recording(name: str) -> Callable[..., Any]:
        fn = real[name]
        timed = clock.wrap(fn, "physics")

        def call(m: Any, d: Any, *args: Any, **kwargs: Any) -> Any:
            if clock.active and name == "mj_step" and m is model:
                state = np.empty(size)
                mujoco.mj_getState(m, d, state, _SPEC)
                states.append((state, int(kwargs.get("nstep", args[0] if args else 1))))
            return timed(m, d, *args, **kwargs)

        return call

    real_tick = station.tick
    real_begin, real_end = station.begin_trial, station.end_trial
    begin_end = [0.0]

    def tick() -> Tick:
        clock.active = True
        try:
            return real_tick()
        finally:
            clock.active = False

    def timed_phase(fn: Callable[..., Any]) -> Callable[..., Any]:
        def call(*args: Any) -> Any:
            t0 = time.perf_counter()
            try:
                return fn(*args)
            finally:
                begin_end[0] += time.perf_counter() - t0

        return call

    station.tick = tick  # type: ignore[method-assign]
    station.begin_trial = timed_phase(real_begin)  # type: ignore[method-assign]
    station.end_trial = timed_phase(real_end)  # type: ignore[method-assign]
    isink = _TimingSink(clock, read_telemetry=True)
    isink.on_tick = clock.wrap(isink.on_tick, "telemetry")  # type: ignore[method-assign]
    for name in _PHYSICS:
        setattr(mujoco, name, recording(name))
    try:
        clock.active = False
        t0 = time.perf_counter()
        run_session(station, isink)
        instrumented_wall = time.perf_counter() - t0
    finally:
        for name, fn in real.items():
            setattr(mujoco, name, fn)

    # 3. the bare steps: the same model, the same states, the same nstep
    scratch = mujoco.MjData(model)
    bares, bare_cpus = [], []
    for _ in range(REPEATS):
        bare = bare_cpu = 0.0
        for state, nstep in states:
            mujoco.mj_setState(model, scratch, state, _SPEC)
            c0, t0 = time.process_time(), time.perf_counter()
            mujoco.mj_step(model, scratch, nstep=nstep)
            bare += time.perf_counter() - t0
            bare_cpu += time.process_time() - c0
        bares.append(bare)
        bare_cpus.append(bare_cpu)
    bare, bare_cpu = min(bares), min(bare_cpus)

    # what the timing run's ticks cost, without the trials' begin and scoring
    tick_wall = max(0.0, wall - begin_end[0] * (wall / instrumented_wall))
    per_tick = tick_wall / ticks
    split = {k: clock.s[k] / ticks for k in SPLIT if k != "station"}
    # the telemetry bucket holds the frame reads too; report them apart
    split["telemetry"] = max(0.0, split["telemetry"] - isink.frame_s / ticks)
    split["station"] = max(0.0, per_tick - sum(split.values()))
    out: dict[str, Any] = {
        "trial_overhead_vs_mj_step": {
            "value": round(wall / bare, 3),
            "unit": "x",
            # the same ratio in CPU time of this process: what the code costs when the
            # shared machine's other jobs preempt it (wall time counts their share)
            "cpu": round(cpu / bare_cpu, 3),
            "target": 1.5,
            "limit": 2.0,
        },
        "realtime_factor": {
            "value": round(sim_s / wall, 1),
            "unit": "x",
            "runs_s": [round(w, 4) for w in walls],
        },
        "build_s": {
            "value": round(statistics.median(builds), 4),
            "unit": "s",
            "first_s": round(builds[0], 4),
        },
        "tick_us": {
            "value": round(per_tick * 1e6, 2),
            "unit": "us",
            "split": {k: round(v * 1e6, 2) for k, v in split.items()},
            "telemetry_frame_us": round(isink.frame_s / ticks * 1e6, 2),
            "mj_step_us": round(bare / len(states) * 1e6, 2) if states else 0.0,
        },
        "trials": len(sink.results),
        "ticks": ticks,
        "timestep_s": float(model.opt.timestep),
        "control_period_s": float(station.control_period_s),
    }
    if kind == "planar_fes":
        out["identification_trial_s"] = _identification_trial_s()
    return out


def _identification_trial_s() -> dict[str, Any]:
    """Wall time of planar_fes's identification trial: 20 s of staircase, then the fit."""
    station = make_station(
        "planar_fes",
        {"trials": 1, "identification": "always", "unassisted_tracking": False},
        ArmAnthropometrics(),
        0,
    )
    t0 = time.perf_counter()
    result = run_trial(station, 0)[0]
    wall = time.perf_counter() - t0
    return {"value": round(wall, 3), "unit": "s", "sim_s": result.duration_s}


def patient_programme_s(
    kind: str, sessions: int = PROGRAMME_SESSIONS, trials: int = PROGRAMME_TRIALS
) -> dict[str, Any]:
    """Wall time of one virtual patient's programme: ``sessions`` x ``trials``, batch.

    Each session is a new station of the same patient (seed 0), carrying its recovery
    and the identified model into the next session as the application does.
    """
    t0 = time.perf_counter()
    context: dict[str, Any] = {}
    n = 0
    kind_ = get_kind(kind)
    for _ in range(sessions):
        # ``trials`` in the plan, every block counted: the assisted ones fill what the
        # unassisted tests (and an identification, when due) leave
        extra = len(kind_.planned({"trials": 1, "unassisted_tracking": True}, context)) - 1
        protocol = {"trials": max(1, trials - extra), "unassisted_tracking": True}
        station = make_station(kind, protocol, ArmAnthropometrics(), 0, context=dict(context))
        n += len(run_batch(station))
        if station.recovery_state is not None:
            context["recovery"] = station.recovery_state
        model = station.identified_model
        if model is not None:  # what the application stores and gives the next session
            stored = {"params": dict(model["params"]), "age_days": 0.0}
            context["muscle_model"] = stored
            context["muscle_models"] = {str(model.get("muscle", "")): stored}
    wall = time.perf_counter() - t0
    return {
        "value": round(wall, 2),
        "unit": "s",
        "sessions": sessions,
        "trials": n,
        "target": 30.0,
    }


def run_sim(args: argparse.Namespace) -> int:
    from backend.bench import machine

    sessions = int(getattr(args, "programme_sessions", PROGRAMME_SESSIONS))
    if sessions < 1:
        print("rehab bench sim: --programme-sessions must be >= 1", file=sys.stderr)
        return 2
    metrics: dict[str, Any] = {}
    for kind in BUILT_IN:
        metrics[kind] = overhead(kind)
    for kind in ("planar_fes", "exo3d_fes"):
        metrics[kind]["patient_programme_s"] = patient_programme_s(kind, sessions)
    metrics["patient_programme_s"] = metrics["planar_fes"]["patient_programme_s"]
    print(json.dumps({"benchmark": "sim", "machine": machine(), "metrics": metrics}, indent=2))
    return 0

"""Sensitivity of the headline figures to every unpublished parameter (Morris screening).

The method is Morris's elementary effects (Morris 1991) with Campolongo's
``mu*`` (mean absolute effect) for ranking: ``r`` random one-at-a-time
trajectories through a ``p``-level grid of the unit hypercube, each moving
every factor once by ``Delta = p / (2 (p - 1))``; the elementary effect of
factor ``i`` on a figure is its change over the step, per unit of the
(scaled) factor. Implemented here in numpy (SALib is on PyPI, but would pull
pandas, multiprocess and dill into the hash-pinned runtime lock for a
procedure this small).

Each factor has a stated range (below, ``PARAMETERS``) mapped linearly or
logarithmically onto [0, 1]. For each headline figure the result gives its
range over every evaluated point, ``mu*``, ``mu`` and ``sigma`` per factor,
their ranks, the factor it is most sensitive to, and, over two seeds, the
Spearman correlation of the two ``mu*`` rankings and whether the top factor
agrees.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, replace
from typing import Any
from unittest import mock

import numpy as np
import numpy.typing as npt

__all__ = [
    "PARAMETERS",
    "Factor",
    "evaluate_exo3d_fes",
    "evaluate_planar_fes",
    "evaluate_planar_hybrid",
    "morris",
    "morris_trajectories",
    "run",
]

FloatArray = npt.NDArray[np.float64]


@dataclass(frozen=True)
class Factor:
    """An unpublished parameter, its stated range and how it is spread over it."""

    name: str
    low: float
    high: float
    log: bool
    note: str

    def value(self, unit: float) -> float:
        """The parameter at ``unit`` in [0, 1]."""
        if self.log:
            return float(math.exp(math.log(self.low) + unit * math.log(self.high / self.low)))
        return float(self.low + unit * (self.high - self.low))


#: The unpublished parameters per station, with their stated ranges.
PARAMETERS: dict[str, tuple[Factor, ...]] = {
    "planar_hybrid": (
        Factor("k_s_pi_n_per_m", 100.0, 4000.0, True, "PI baseline's K_s (paper: none)"),
        Factor("fuzzy_error_scale", 1.2, 4.8, True, "fuzzy E scaling, x0.5-x2 of 2.4"),
        Factor("fuzzy_change_scale", 1.4, 5.6, True, "fuzzy EC scaling, x0.5-x2 of 2.8"),
        Factor("arm_stiffness_nm_per_rad", 0.5, 8.0, True, "subject's passive joint stiffness"),
        Factor("guide_stiffness_n_per_m", 200.0, 800.0, True, "guide spring, x0.5-x2 of 400"),
        Factor("guide_damping_n_s_per_m", 20.0, 80.0, True, "guide damper, x0.5-x2 of 40"),
        Factor("friction_sd", 0.0, 0.3, False, "trial-to-trial friction spread (rel. sd)"),
        Factor("activation_hz", 1.55, 2.8, False, "muscle activation, cat-muscle range"),
        Factor("movement_noise_scale", 0.5, 2.0, True, "active subject's force noise, x"),
        Factor("force_sensor_noise_n", 0.01, 0.2, True, "F/T sensor noise sd"),
        Factor(
            "friction_viscous_time_s", 0.1, 2.0, True, "viscous compensation's low-pass (0.5 s)"
        ),
    ),
    "planar_fes": (
        Factor("robot_shoulder_k_nm_per_rad", 75.0, 300.0, True, "robot shoulder stiffness"),
        Factor("robot_shoulder_b_nm_s_per_rad", 6.0, 24.0, True, "robot shoulder damping"),
        Factor("torque_sensor_noise_nm", 0.01, 0.1, True, "elbow torque sensor noise sd"),
        Factor("id_error_peak_torque", -0.3, 0.3, False, "identified / true peak torque - 1"),
        Factor("id_error_natural_frequency", -0.3, 0.3, False, "identified / true LAD w_n - 1"),
        Factor("pd_kp_nm_per_rad", 5.0, 20.0, True, "PD K_p (paper 003: 10)"),
        Factor("pd_kd_nm_s_per_rad", 1.0, 4.0, True, "PD K_d (paper 003: 2)"),
    ),
    # docs/MODELS.md, "Exoskeleton patient" and the exo3d_fes tables: every value a default
    "exo3d_fes": (
        Factor("deltoid_peak_torque_nm", 5.0, 15.0, True, "anterior deltoid peak, x0.5-x1.5 of 10"),
        Factor("triceps_peak_torque_nm", 3.0, 9.0, True, "triceps peak, x0.5-x1.5 of 6"),
        Factor("axis_tilt_sd_rad", 0.0, 0.16, False, "deltoid axis tilt sd, 0-2x 0.08"),
        Factor("torque_sensor_noise_nm", 0.01, 0.1, True, "arm test's torque sensor noise sd"),
        Factor("support_fraction", 0.6, 1.0, False, "springs' share of the arm's weight (0.8)"),
        Factor("elbow_tone_nm_per_rad", 0.25, 4.0, True, "resting elbow tone (1 in Table 2 runs)"),
        Factor("feedback_kp_nm_per_rad", 5.0, 20.0, True, "PD K_p (planar paper 003: 10)"),
        Factor("feedback_kd_nm_s_per_rad", 1.0, 4.0, True, "PD K_d (planar paper 003: 2)"),
        Factor("ilc_gain", 0.5, 1.5, False, "phase-lead L (3-D: not given; 1.0)"),
        Factor("ilc_lead_samples", 4.0, 16.0, False, "phase lead lambda at 40 Hz (8), rounded"),
        Factor("ilc_cutoff_hz", 0.25, 1.0, True, "zero-phase Q-filter cut-off (0.5 Hz)"),
    ),
}


# -------------------------------------------------------------------- Morris
def morris_trajectories(
    k: int, r: int, *, levels: int = 4, seed: int = 0
) -> tuple[FloatArray, list[list[tuple[int, float]]]]:
    """``r`` Morris trajectories of ``k + 1`` points in [0, 1]^k.

    Returns the points ``(r (k + 1), k)`` and, per trajectory, the ``(factor,
    signed delta)`` of each of its ``k`` steps. Each factor starts on a grid
    level from which its step (up or down, at random) stays in [0, 1].
    """
    if not (k >= 1 and r >= 1 and levels >= 2 and levels % 2 == 0):
        raise ValueError("need k >= 1, r >= 1 and an even number of levels >= 2")
    rng = np.random.default_rng(seed)
    delta = levels / (2.0 * (levels - 1))
    grid = np.arange(levels) / (levels - 1)
    low_half = grid[grid + delta <= 1.0 + 1e-12]
    points = []
    steps: list[list[tuple[int, float]]] = []
    for _ in range(r):
        up = rng.random(k) < 0.5
        x = np.where(up, rng.choice(low_half, k), rng.choice(low_half, k) + delta)
        order = rng.permutation(k)
        traj = [x.copy()]
        moves = []
        for i in order:
            d = delta if up[i] else -delta
            x = x.copy()
            x[i] += d
            traj.append(x)
            moves.append((int(i), float(d)))
        points.extend(traj)
        steps.append(moves)
    return np.clip(np.array(points), 0.0, 1.0), steps


def morris(
    func: Callable[[FloatArray], Mapping[str, float]],
    k: int,
    r: int,
    *,
    levels: int = 4,
    seed: int = 0,
) -> dict[str, Any]:
    """Elementary effects of ``func`` (unit point -> figures) over ``r`` trajectories.

    Returns per figure ``mu``, ``mu_star``, ``sigma`` (lists over factors) and
    the figure's ``min``/``max`` over every point evaluated; ``evaluations``.
    """
    points, steps = morris_trajectories(k, r, levels=levels, seed=seed)
    values = [dict(func(p)) for p in points]
    names = list(values[0])
    effects: dict[str, list[list[float]]] = {n: [[] for _ in range(k)] for n in names}
    for t, moves in enumerate(steps):
        base = t * (k + 1)
        for j, (i, d) in enumerate(moves):
            before, after = values[base + j], values[base + j + 1]
            for n in names:
                effects[n][i].append((after[n] - before[n]) / d)
    out: dict[str, Any] = {"evaluations": len(values), "figures": {}}
    for n in names:
        ee = [np.asarray(e, dtype=np.float64) for e in effects[n]]
        col = np.array([v[n] for v in values], dtype=np.float64)
        out["figures"][n] = {
            "mu": [float(e.mean()) for e in ee],
            "mu_star": [float(np.abs(e).mean()) for e in ee],
            "sigma": [float(e.std(ddof=1)) if e.size > 1 else 0.0 for e in ee],
            "min": float(np.nanmin(col)),
            "max": float(np.nanmax(col)),
        }
    return out


def _ranks(values: Sequence[float]) -> list[int]:
    """Rank 1 = largest."""
    order = np.argsort(-np.asarray(values, dtype=np.float64), kind="stable")
    ranks = np.empty(len(values), dtype=int)
    ranks[order] = np.arange(1, len(values) + 1)
    return [int(v) for v in ranks]


def _spearman(a: Sequence[int], b: Sequence[int]) -> float:
    x, y = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    if x.size < 2 or np.std(x) == 0 or np.std(y) == 0:
        return 1.0
    return float(np.corrcoef(x, y)[0, 1])


# ------------------------------------------------------------ station figures
@contextmanager
def _patched(module: Any, **values: float) -> Iterator[None]:
    with mock.patch.multiple(module, **values):  # type: ignore[call-overload]
        yield


def evaluate_planar_hybrid(values: Mapping[str, float], trials: int = 2) -> dict[str, float]:
    """planar_hybrid's headline figures (paper 001, Fig. 10 and the active lines) at ``values``.

    Robot alone (fuzzy), passive (fuzzy and PI) on the left oblique line and
    active with a 10 N resisting load on the straight line (fuzzy), ``trials``
    each; mean path error in cm and the passive PI / fuzzy ratio.
    """
    import sim.stations.planar_hybrid as ph
    from sim.control.hybrid import HybridGains
    from sim.patient import ArmAnthropometrics
    from sim.protocol import PlanarHybridProtocol
    from sim.runner import BatchSink, run_session

    gains = replace(
        HybridGains(),
        k_s_baseline=values["k_s_pi_n_per_m"],
        position_error_scale=values["fuzzy_error_scale"],
        position_change_scale=values["fuzzy_change_scale"],
        friction_viscous_time_s=values["friction_viscous_time_s"],
    )

    def run_mode(**fields: Any) -> float:
        protocol = PlanarHybridProtocol(trials=trials, **fields)
        station = ph.PlanarHybridStation(protocol, ArmAnthropometrics(), seed=1, gains=gains)
        station.robot_truth = replace(station.robot_truth, friction_sd=values["friction_sd"])
        scale = values["movement_noise_scale"]
        station._noise = ph.MovementNoise(
            (ph.SUBJECT_LATERAL_NOISE_N * scale, ph.SUBJECT_TANGENTIAL_NOISE_N * scale),
            activation_hz=values["activation_hz"],
        )
        if station.with_arm:
            for joint in ("shoulder", "elbow"):
                jid = station.model.joint(joint).id
                station.model.jnt_stiffness[jid] = values["arm_stiffness_nm_per_rad"]
        sink = BatchSink(on_trip="finish")
        with _patched(
            ph,
            GUIDE_STIFFNESS=values["guide_stiffness_n_per_m"],
            GUIDE_DAMPING=values["guide_damping_n_s_per_m"],
            FORCE_SENSOR_NOISE_N=values["force_sensor_noise_n"],
        ):
            run_session(station, sink)
        return float(np.mean([r.metrics["mean_path_error_cm"] for r in sink.results]))

    line = "left_oblique"
    robot = run_mode(mode="robot_alone", controller="fuzzy", trajectory=line)
    passive_fuzzy = run_mode(mode="passive", controller="fuzzy", trajectory=line)
    passive_pi = run_mode(mode="passive", controller="pi", trajectory=line)
    active = run_mode(mode="active", trajectory="straight", load_n=10.0)
    return {
        "robot_alone_fuzzy_path_error_cm": robot,
        "passive_fuzzy_path_error_cm": passive_fuzzy,
        "passive_pi_path_error_cm": passive_pi,
        "passive_pi_over_fuzzy": passive_pi / passive_fuzzy if passive_fuzzy > 0 else math.inf,
        "active_10n_straight_path_error_cm": active,
    }


def evaluate_planar_fes(values: Mapping[str, float], trials: int = 4) -> dict[str, float]:
    """planar_fes's headline figures (paper 003) at ``values``: ``trials`` assisted trials.

    The identified model is the patient's true triceps with the stated
    identification errors on its peak torque and LAD natural frequency (no
    identification trial). Figures: RMS tracking error of the first and the
    last trial (mm) and their ratio.
    """
    import sim.stations.planar_fes as pf
    from sim.patient import ArmAnthropometrics
    from sim.protocol import PlanarFesProtocol
    from sim.runner import BatchSink, run_session

    protocol = PlanarFesProtocol(
        trials=trials,
        unassisted_tracking=False,
        kp=values["pd_kp_nm_per_rad"],
        kd=values["pd_kd_nm_s_per_rad"],
    )
    arm = ArmAnthropometrics()
    truth = dict(pf.PlanarFesStation(protocol, arm, 0).patient.true_params)
    model = dict(truth)
    model["peak_torque_nm"] *= 1.0 + values["id_error_peak_torque"]
    model["natural_frequency_rad_s"] *= 1.0 + values["id_error_natural_frequency"]
    context = {"muscle_model": {"params": model, "age_days": 0.0}}
    station = pf.PlanarFesStation(protocol, arm, 0, context=context)
    sink = BatchSink(on_trip="finish")
    with _patched(
        pf,
        ROBOT_K_U=values["robot_shoulder_k_nm_per_rad"],
        ROBOT_B_U=values["robot_shoulder_b_nm_s_per_rad"],
        TORQUE_SENSOR_NOISE_NM=values["torque_sensor_noise_nm"],
    ):
        run_session(station, sink)
    rms = [float(r.metrics["rms_error_mm"]) for r in sink.results if r.label == "assisted"]
    return {
        "first_trial_rms_mm": rms[0],
        "last_trial_rms_mm": rms[-1],
        "last_over_first": rms[-1] / rms[0] if rms[0] > 0 else math.inf,
    }


def evaluate_exo3d_fes(values: Mapping[str, float], trials: int = 6) -> dict[str, float]:
    """exo3d_fes's headline figures (paper 003, Table 2) at ``values``: ``trials`` trials.

    Participant 0 of the fidelity bench (:func:`sim.fidelity.exo3d_fes.participant`),
    the front trajectory at 80 % reach, 10 s movement with 5 s padding, phase-lead
    ILC, "no voluntary assistance" on b and e (Table 2's conditions; the
    station's own draw of the true muscles around the nominal peaks, not a
    population patient). Figures: eq. (20)'s RMS error of shoulder (b) and elbow
    (e) in the first trial (before any learning) and the best of ``trials``.
    """
    import sim.stations.exo3d_fes as ex
    from sim.fidelity.exo3d_fes import participant
    from sim.protocol import Exo3dFesProtocol
    from sim.station import run_trial

    protocol = Exo3dFesProtocol(
        trials=trials,
        task="front",
        reach_fraction=0.8,
        movement_s=10.0,
        padding_s=5.0,
        algorithm="phase_lead",
        impairment=1.0,
        spasticity=0.0,
        elbow_tone_nm_per_rad=values["elbow_tone_nm_per_rad"],
        support_fraction=values["support_fraction"],
        feedback_kp=values["feedback_kp_nm_per_rad"],
        feedback_kd=values["feedback_kd_nm_s_per_rad"],
        ilc_gain=values["ilc_gain"],
        ilc_lead_samples=round(values["ilc_lead_samples"]),
        rest_s=20.0,
        seed=0,
    )
    b: list[float] = []
    e: list[float] = []
    with _patched(
        ex,
        DELTOID_PEAK_TORQUE_NM=values["deltoid_peak_torque_nm"],
        TRICEPS_PEAK_TORQUE_NM=values["triceps_peak_torque_nm"],
        AXIS_TILT_SD_RAD=values["axis_tilt_sd_rad"],
        TORQUE_SENSOR_NOISE_NM=values["torque_sensor_noise_nm"],
        ILC_CUTOFF_HZ=values["ilc_cutoff_hz"],
    ):
        station = ex.Exo3dFesStation(protocol, participant(0), seed=0)
        for index in range(trials):
            result = run_trial(station, index)[0]
            b.append(float(result.joint_rms_error["b"]))
            e.append(float(result.joint_rms_error["e"]))
    return {
        "first_trial_rms_shoulder_rad": b[0],
        "first_trial_rms_elbow_rad": e[0],
        "best_rms_shoulder_rad": min(b),
        "best_rms_elbow_rad": min(e),
    }


EVALUATORS: dict[str, Callable[..., dict[str, float]]] = {
    "planar_hybrid": evaluate_planar_hybrid,
    "planar_fes": evaluate_planar_fes,
    "exo3d_fes": evaluate_exo3d_fes,
}


def run(
    station: str,
    *,
    trajectories: int = 4,
    seeds: tuple[int, int] = (0, 1),
    trials: int | None = None,
    levels: int = 4,
) -> dict[str, Any]:
    """Morris screening of ``station``'s headline figures over its ``PARAMETERS``, two seeds.

    ``trials`` per evaluation (default: the evaluator's). Returns the factors and
    ranges, and per figure: its range over all points, ``mu*`` / ``mu`` /
    ``sigma`` and rank per factor and seed, the most influential factor per
    seed, the Spearman correlation of the two seeds' rankings and whether
    the top factor agrees.
    """
    if station not in PARAMETERS:
        raise ValueError(f"no sensitivity set for station {station!r}; one of {sorted(PARAMETERS)}")
    if not trajectories >= 2:
        raise ValueError(f"trajectories must be >= 2, got {trajectories!r}")
    factors = PARAMETERS[station]
    evaluate = EVALUATORS[station]
    kwargs = {} if trials is None else {"trials": int(trials)}

    def func(unit: FloatArray) -> dict[str, float]:
        values = {f.name: f.value(float(u)) for f, u in zip(factors, unit, strict=True)}
        return evaluate(values, **kwargs)

    per_seed = [morris(func, len(factors), trajectories, levels=levels, seed=s) for s in seeds]
    names = [f.name for f in factors]
    figures: dict[str, Any] = {}
    for fig in per_seed[0]["figures"]:
        seeds_out = []
        for s, res in zip(seeds, per_seed, strict=True):
            stats = res["figures"][fig]
            ranks = _ranks(stats["mu_star"])
            seeds_out.append(
                {
                    "seed": s,
                    "min": stats["min"],
                    "max": stats["max"],
                    "factors": {
                        n: {
                            "mu_star": stats["mu_star"][i],
                            "mu": stats["mu"][i],
                            "sigma": stats["sigma"][i],
                            "rank": ranks[i],
                        }
                        for i, n in enumerate(names)
                    },
                    "most_sensitive_to": names[ranks.index(1)],
                }
            )
        r0 = [seeds_out[0]["factors"][n]["rank"] for n in names]
        r1 = [seeds_out[1]["factors"][n]["rank"] for n in names]
        figures[fig] = {
            "range": [
                min(s["min"] for s in seeds_out),
                max(s["max"] for s in seeds_out),
            ],
            "most_sensitive_to": seeds_out[0]["most_sensitive_to"],
            "top_factor_agrees_across_seeds": seeds_out[0]["most_sensitive_to"]
            == seeds_out[1]["most_sensitive_to"],
            "rank_spearman_across_seeds": _spearman(r0, r1),
            "seeds": seeds_out,
        }
    return {
        "station": station,
        "method": f"Morris elementary effects, {levels} levels, {trajectories} trajectories "
        f"per seed, ranked by mu* (numpy implementation)",
        "evaluations": sum(res["evaluations"] for res in per_seed),
        "factors": [
            {"name": f.name, "low": f.low, "high": f.high, "log": f.log, "note": f.note}
            for f in factors
        ],
        "figures": figures,
    }

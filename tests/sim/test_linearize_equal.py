"""The Newton update's linearization (issue 20) equals the sample-by-sample one it replaced.

:func:`_reference_linearize` is ``Exo3dClosedLoop.linearize`` as it was before the
speed-up, kept here verbatim as the reference: F_m's central differences in a Python loop
over samples, every sub-step's ``mjd_transitionFD`` chained sample by sample, ``mj_step``
after every sub-step (the last one's state discarded). Every ``A(t)`` and ``B(t)`` of the
new one must equal it within :data:`RTOL` of that sample's largest entry, on the
fidelity bench's issue-sized trial (20 s at 40 Hz, 801 samples). Measured: bit for bit.
:func:`_reference_states_from_trial` is the states' loop as it was; the states that go
into the linearization must equal it bit for bit.
"""

from __future__ import annotations

import dataclasses
import math

import mujoco
import numpy as np
import numpy.typing as npt
import pytest

from sim.fidelity.exo3d_fes import participant
from sim.muscle import ForceLengthVelocity
from sim.protocol import Exo3dFesProtocol
from sim.runner import BatchSink, run_session
from sim.stations import exo3d_loop
from sim.stations.exo3d_fes import Exo3dFesStation
from sim.stations.exo3d_loop import _B, _E, N_STATES, Exo3dClosedLoop

#: Largest gap allowed, relative to the largest entry of each reference ``A(t)``, ``B(t)``.
RTOL = 1e-12


def _reference_linearize(
    loop: Exo3dClosedLoop, xs: npt.ArrayLike, v: npt.ArrayLike
) -> tuple[np.ndarray, np.ndarray]:
    """``Exo3dClosedLoop.linearize`` as it was before issue 20's speed-up (commit bacacd1).

    Sample by sample: F_m's central differences in a Python loop over samples,
    every sub-step's ``mjd_transitionFD`` chained per sample, ``mj_step`` after
    every sub-step.
    """
    x_arr = np.asarray(xs, dtype=np.float64)
    v_arr = np.asarray(v, dtype=np.float64)
    n = x_arr.shape[0]
    nq, nv = loop.nq, loop.nv
    ns = nq + nv
    peak = np.array([m.peak_torque_nm for m in loop.muscles])
    hi = np.array([m.max_activation for m in loop.muscles])
    jb = loop.qidx[[_B, _E]]
    jd = nq + loop.didx[[_B, _E]]
    q, qd = x_arr[:, jb], x_arr[:, jd]
    tau = loop.kp * (v_arr - q) + loop.kd * (loop.qd_ref[:n][:, [_B, _E]] - qd)
    raw = loop._sign * tau / peak
    active = ((raw > 0.0) & (raw < hi)).astype(np.float64)
    w = np.clip(raw, 0.0, hi)
    g = active * loop._sign / peak  # (n, 2)
    dw_dx = np.zeros((n, 2, N_STATES))
    dw_dv = np.zeros((n, 2, 2))
    for k in range(2):
        dw_dx[:, k, jb[k]] = -g[:, k] * loop.kp[k]
        dw_dx[:, k, jd[k]] = -g[:, k] * loop.kd[k]
        dw_dv[:, k, k] = g[:, k] * loop.kp[k]
    dm_dx = np.zeros((2, N_STATES))
    dm_dw = np.zeros(2)
    mean = np.zeros((n, 2))
    for k, lad in enumerate(loop.lad):
        dm_dx[k, 10 + 2 * k : 12 + 2 * k] = lad.c_z
        dm_dx[k, 14 + k] = lad.c_prev
        dm_dw[k] = lad.c_now
        mean[:, k] = (
            x_arr[:, 10 + 2 * k : 12 + 2 * k] @ lad.c_z
            + lad.c_prev * x_arr[:, 14 + k]
            + lad.c_now * w[:, k]
        )
    fm = np.ones((n, 2))
    dfm_dx = np.zeros((n, 2, N_STATES))
    h = 1e-5
    for k, m in enumerate(loop.muscles):
        f = m.force_length_velocity
        if f is None:
            continue
        s = float(loop._sign[k])
        for i in range(n):
            a, r = float(q[i, k]), s * float(qd[i, k])
            fm[i, k] = f(a, r)
            dfm_dx[i, k, jb[k]] = (f(a + h, r) - f(a - h, r)) / (2 * h)
            dfm_dx[i, k, jd[k]] = s * (f(a, r + h) - f(a, r - h)) / (2 * h)
    inside = ((mean > 0.0) & (mean < 1.0)).astype(np.float64)
    mean_c = np.clip(mean, 0.0, 1.0)
    total_dm_dx = dm_dx[None] + dm_dw[None, :, None] * dw_dx
    dctrl_dx = (peak * fm * inside)[:, :, None] * total_dm_dx + (peak * mean_c)[:, :, None] * dfm_dx
    dctrl_dv = (peak * fm * inside * dm_dw)[:, :, None] * dw_dv
    ctrl = np.clip(peak * mean_c * fm, 0.0, None)
    # MuJoCo transition over each period: ds' = As ds + Bs dctrl (ctrl held)
    d = loop.data
    a_s = np.zeros((n, ns, ns))
    b_s = np.zeros((n, ns, 2))
    a_j = np.zeros((ns, ns))
    b_j = np.zeros((ns, loop.model.nu))
    for i in range(n):
        d.qpos[:] = x_arr[i, :nq]
        d.qvel[:] = x_arr[i, nq:ns]
        d.ctrl[loop.fes_ids] = ctrl[i]
        d.ctrl[loop.vol_ids] = loop.drive[i]
        a_tot = np.eye(ns)
        b_tot = np.zeros((ns, 2))
        for _ in range(loop.nsub):
            mujoco.mjd_transitionFD(loop.model, d, 1e-6, False, a_j, b_j, None, None)
            a_tot = a_j @ a_tot
            b_tot = a_j @ b_tot + b_j[:, loop.fes_ids]
            if loop.nsub > 1:
                mujoco.mj_step(loop.model, d)
        a_s[i] = a_tot
        b_s[i] = b_tot
    a_full = np.zeros((n, N_STATES, N_STATES))
    b_full = np.zeros((n, N_STATES, 2))
    a_full[:, :ns, :ns] = a_s
    a_full[:, :ns] += np.einsum("nsk,nkx->nsx", b_s, dctrl_dx)
    b_full[:, :ns] = np.einsum("nsk,nkv->nsv", b_s, dctrl_dv)
    for k, lad in enumerate(loop.lad):
        rows = slice(10 + 2 * k, 12 + 2 * k)
        a_full[:, rows, 10 + 2 * k : 12 + 2 * k] += lad.phi
        a_full[:, rows, 14 + k] += lad.g_prev
        a_full[:, rows] += lad.g_now[None, :, None] * dw_dx[:, k][:, None, :]
        b_full[:, rows] = lad.g_now[None, :, None] * dw_dv[:, k][:, None, :]
    a_full[:, 14:16] = dw_dx
    b_full[:, 14:16] = dw_dv
    return a_full, b_full


def _reference_states_from_trial(
    loop: Exo3dClosedLoop, qpos: npt.ArrayLike, qvel: npt.ArrayLike, activations: npt.ArrayLike
) -> np.ndarray:
    """``Exo3dClosedLoop.states_from_trial`` as it was before issue 20's speed-up."""
    q = np.asarray(qpos, dtype=np.float64)
    qd = np.asarray(qvel, dtype=np.float64)
    w = np.asarray(activations, dtype=np.float64)
    n = q.shape[0]
    xs = np.zeros((n, N_STATES))
    xs[:, loop.qidx] = q
    xs[:, loop.nq + loop.didx] = qd
    z = np.zeros(4)
    wp = np.zeros(2)
    for i in range(n):
        xs[i, 10:14] = z
        xs[i, 14:16] = wp
        for k, lad in enumerate(loop.lad):
            z[2 * k : 2 * k + 2] = (
                lad.phi @ z[2 * k : 2 * k + 2] + lad.g_prev * wp[k] + lad.g_now * w[i, k]
            )
        wp = w[i].copy()
    return xs


def _assert_equal_per_sample(new: np.ndarray, ref: np.ndarray, what: str) -> None:
    assert new.shape == ref.shape, what
    gap = np.abs(new - ref).max(axis=(1, 2))
    scale = np.abs(ref).max(axis=(1, 2))
    bad = np.flatnonzero(gap > RTOL * scale)
    assert bad.size == 0, (what, bad[:5], gap[bad[:5]], scale[bad[:5]])


def _fresh(loop: Exo3dClosedLoop) -> Exo3dClosedLoop:
    """The loop with new MuJoCo data, as the station hands out for every update."""
    loop.data = mujoco.MjData(loop.model)
    return loop


_Trial = tuple[Exo3dClosedLoop, np.ndarray, np.ndarray]
_Recorded = tuple[np.ndarray, np.ndarray, np.ndarray]


@pytest.fixture(scope="module")
def captured() -> tuple[_Trial, _Recorded, np.ndarray]:
    """The fidelity bench's participant 0's first Newton update: what went in and out.

    The loop with the states and references ``linearize`` got, the recorded angles,
    rates and activations ``states_from_trial`` got, and the states it gave.
    """
    protocol = Exo3dFesProtocol(
        trials=1,
        task="front",
        reach_fraction=0.8,
        movement_s=10.0,
        padding_s=5.0,
        algorithm="newton",
        impairment=1.0,
        spasticity=0.0,
        elbow_tone_nm_per_rad=1.0,
        support_fraction=0.8,
        seed=0,
    )
    station = Exo3dFesStation(protocol, participant(0), seed=0)
    trials: list[_Trial] = []
    recorded: list[_Recorded] = []
    states: list[np.ndarray] = []
    real = Exo3dClosedLoop.linearize
    real_states = Exo3dClosedLoop.states_from_trial

    def linearize(
        self: Exo3dClosedLoop, xs: npt.ArrayLike, v: npt.ArrayLike
    ) -> tuple[np.ndarray, np.ndarray]:
        trials.append((self, np.array(xs, dtype=np.float64), np.array(v, dtype=np.float64)))
        return real(self, xs, v)

    def states_from_trial(
        self: Exo3dClosedLoop, q: npt.ArrayLike, qd: npt.ArrayLike, w: npt.ArrayLike
    ) -> np.ndarray:
        recorded.append(tuple(np.array(a, dtype=np.float64) for a in (q, qd, w)))  # type: ignore[arg-type]
        states.append(real_states(self, q, qd, w))
        return states[-1]

    exo3d_loop.Exo3dClosedLoop.linearize = linearize  # type: ignore[method-assign]
    exo3d_loop.Exo3dClosedLoop.states_from_trial = states_from_trial  # type: ignore[method-assign]
    try:
        run_session(station, BatchSink())
    finally:
        exo3d_loop.Exo3dClosedLoop.linearize = real  # type: ignore[method-assign]
        exo3d_loop.Exo3dClosedLoop.states_from_trial = real_states  # type: ignore[method-assign]
    assert len(trials) == len(recorded) == 1
    return trials[0], recorded[0], states[0]


@pytest.fixture(scope="module")
def issue_sized_trial(captured: tuple[_Trial, _Recorded, np.ndarray]) -> _Trial:
    """The loop, states and references of that update's ``linearize``."""
    return captured[0]


def test_states_from_trial_equal_the_sample_by_sample_reference_bit_for_bit(
    captured: tuple[_Trial, _Recorded, np.ndarray],
) -> None:
    (loop, xs, _), (q, qd, w), states = captured
    assert np.array_equal(states, xs)  # what linearize got
    ref = _reference_states_from_trial(loop, q, qd, w)
    assert np.array_equal(states, ref)
    assert np.abs(ref[:, 10:14]).max() > 0.01  # the activation dynamics ran
    rng = np.random.default_rng(5)
    w_random = rng.uniform(0.0, 1.0, w.shape)
    assert np.array_equal(
        loop.states_from_trial(q, qd, w_random),
        _reference_states_from_trial(loop, q, qd, w_random),
    )


def test_linearize_equals_the_sample_by_sample_reference_on_the_issue_sized_trial(
    issue_sized_trial: tuple[Exo3dClosedLoop, np.ndarray, np.ndarray],
) -> None:
    loop, xs, v = issue_sized_trial
    assert xs.shape == (801, N_STATES) and v.shape == (801, 2) and loop.nsub == 2
    assert all(isinstance(m.force_length_velocity, ForceLengthVelocity) for m in loop.muscles)
    a_ref, b_ref = _reference_linearize(_fresh(loop), xs, v)
    a, b = _fresh(loop).linearize(xs, v)
    _assert_equal_per_sample(a, a_ref, "A")
    _assert_equal_per_sample(b, b_ref, "B")
    # the trial exercises what could differ: both muscles driven, F_m's both branches
    assert np.abs(b_ref).max() > 0.01
    rates = np.stack([xs[:, loop.nq + loop.didx[j]] for j in (_B, _E)], axis=1) * loop._sign
    assert (rates > 0).any() and (rates < 0).any()


def test_linearize_keeps_no_state_between_calls(
    issue_sized_trial: tuple[Exo3dClosedLoop, np.ndarray, np.ndarray],
) -> None:
    """Run again on the same MuJoCo data (its warm start and time moved on): the same."""
    loop, xs, v = issue_sized_trial
    a1, b1 = _fresh(loop).linearize(xs, v)
    a2, b2 = loop.linearize(xs, v)
    _assert_equal_per_sample(a2, a1, "A again")
    _assert_equal_per_sample(b2, b1, "B again")


@pytest.mark.parametrize("kind", ["callable", "none"])
def test_other_force_length_velocity_models_equal_the_reference(
    issue_sized_trial: tuple[Exo3dClosedLoop, np.ndarray, np.ndarray], kind: str
) -> None:
    """A plain callable F_m goes sample by sample, no F_m means 1; both as before."""
    loop, xs, v = issue_sized_trial
    n = 120
    other = Exo3dClosedLoop.__new__(Exo3dClosedLoop)
    other.__dict__.update(loop.__dict__)
    if kind == "callable":
        muscles = tuple(
            dataclasses.replace(
                m,
                force_length_velocity=lambda a, r: math.exp(-((a - 1.5) ** 2)) / (1 + 0.1 * r * r),
            )
            for m in loop.muscles
        )
    else:
        muscles = tuple(dataclasses.replace(m, force_length_velocity=None) for m in loop.muscles)
    other.muscles = muscles
    a_ref, b_ref = _reference_linearize(_fresh(other), xs[:n], v[:n])
    a, b = _fresh(other).linearize(xs[:n], v[:n])
    _assert_equal_per_sample(a, a_ref, f"A ({kind})")
    _assert_equal_per_sample(b, b_ref, f"B ({kind})")
    full, _ = _fresh(loop).linearize(xs[:n], v[:n])
    assert np.abs(a - full).max() > 1e-6  # F_m matters: the models really differ


def test_force_length_velocity_array_is_the_scalar_one_bit_for_bit() -> None:
    f = ForceLengthVelocity(optimal_angle_rad=1.45, eccentric_max=1.4)
    rng = np.random.default_rng(3)
    angle = rng.uniform(-1.0, 3.0, 5000)
    rate = rng.uniform(-30.0, 30.0, 5000)  # both branches, and beyond v_max (clipped to 0)
    rate[:4] = [0.0, -0.0, f.max_velocity_rad_s, -1e-300]
    ref = np.array([f(a, r) for a, r in zip(angle.tolist(), rate.tolist(), strict=True)])
    new = f.array(angle, rate)
    assert new.shape == ref.shape
    assert np.array_equal(new, ref)
    assert (new == 0.0).any() and (new > 1.0).any()  # the clip and eccentric enhancement
    grid = f.array(angle[:12].reshape(3, 4), rate[:12].reshape(3, 4))
    assert np.array_equal(grid.ravel(), ref[:12])
    with pytest.raises(ValueError, match="same shape"):
        f.array(angle[:3], rate[:4])


def test_linearize_equals_the_reference_with_the_joint_limits_engaged(
    issue_sized_trial: tuple[Exo3dClosedLoop, np.ndarray, np.ndarray],
) -> None:
    """The step the new one skips would leave the constraint solver's warm start behind.

    With every third state just past each joint's upper limit, MuJoCo's constraint
    solver runs in those periods and starts from whatever warm start the data holds:
    the reference's came from the previous period's last step, the new one's from
    its mid-period step. The results must still be the same.
    """
    loop, xs, v = issue_sized_trial
    n = 150
    model = loop.model
    pushed = xs[:n].copy()
    for j in range(model.njnt):
        adr = model.jnt_qposadr[j]
        lo, hi = model.jnt_range[j]
        pushed[:, adr] = np.clip(pushed[:, adr], lo + 0.01, hi - 0.01)
        pushed[::3, adr] = hi + 0.002
    data = mujoco.MjData(model)
    constrained = 0
    for x in pushed:
        data.qpos[:] = x[: loop.nq]
        data.qvel[:] = x[loop.nq : loop.nq + loop.nv]
        mujoco.mj_forward(model, data)
        constrained += int(data.nefc > 0)
    assert constrained >= n // 3
    a_ref, b_ref = _reference_linearize(_fresh(loop), pushed, v[:n])
    a, b = _fresh(loop).linearize(pushed, v[:n])
    _assert_equal_per_sample(a, a_ref, "A (limits)")
    _assert_equal_per_sample(b, b_ref, "B (limits)")
